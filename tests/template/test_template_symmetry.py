"""Near-symmetries: relabelings the links cannot rule out, and what breaks them."""

from __future__ import annotations

import numpy as np
import pytest

from mocapkit.template import Link, Marker, Template, build_template, find_symmetries


def square(side=100.0, other=100.0, tol=1.0, diagonal=True) -> Template:
    """a-b-c-d around a rectangle, optionally with the diagonal a-c."""
    links = [
        Link("a", "b", side, side),
        Link("b", "c", other, other),
        Link("c", "d", side, side),
        Link("d", "a", other, other),
    ]
    if diagonal:
        d = float(np.hypot(side, other))
        links.append(Link("a", "c", d, d))
    return Template("sq", [Marker(n) for n in "abcd"], links, tolerance=tol)


def test_eight_boards_two_have_near_symmetries(data):
    from mocapkit.template import read_template

    boards = read_template(data("graph-matching-cortex/input/Cotex/8Board_marker_templates.txt"))
    found = {b.name: find_symmetries(b) for b in boards}
    assert sorted(k for k, v in found.items() if v) == ["Board4_1", "Board5_4"]
    (b41,) = found["Board4_1"]
    assert b41.mapping == {
        "Board4_1_1": "Board4_1_2",
        "Board4_1_2": "Board4_1_1",
        "Board4_1_3": "Board4_1_4",
        "Board4_1_4": "Board4_1_3",
    }
    assert 1.0 < b41.mismatch < 3.0  # near, not exact: within the seed's 3 mm tolerance
    (b54,) = found["Board5_4"]
    assert b54.cycles() == [["Board5_4_4", "Board5_4_5"]]
    # with a 1 mm tolerance Board4_1 is no longer ambiguous, Board5_4 (0.18 mm) still is
    assert not find_symmetries(boards[0].with_tolerance(1.0))
    assert find_symmetries(boards[-1].with_tolerance(1.0))


def kite() -> Template:
    """b and c mirror each other about the line a-d; e hangs off a and d."""
    pairs = {"ab": 50, "ac": 50, "bd": 70, "cd": 70, "ad": 100, "ae": 30, "de": 90}
    return Template(
        "kite",
        [Marker(n) for n in "abcde"],
        [Link(k[0], k[1], v, v) for k, v in pairs.items()],
        tolerance=1.0,
    )


def test_rectangle_symmetries_and_their_breakers():
    syms = find_symmetries(square(100, 100, diagonal=False))  # a square: dihedral group
    assert syms and all(len(s.mapping) >= 2 for s in syms)
    (half,) = find_symmetries(square(100, 60))  # rectangle + diagonal a-c: the 180 turn
    assert half.cycles() == [["a", "c"], ["b", "d"]]
    assert half.break_link is None  # b-d maps onto itself: only an extra marker helps
    assert half.break_marker in "abcd"
    (mirror,) = find_symmetries(kite())
    assert mirror.cycles() == [["b", "c"]] and mirror.break_link is not None
    # the suggestion works: measuring that link (its image differs) removes the symmetry
    a, b = mirror.break_link
    fixed = kite()
    fixed.links.append(Link(a, b, 40.0, 40.0))
    fixed.links.append(Link(mirror.mapping.get(a, a), mirror.mapping.get(b, b), 60.0, 60.0))
    assert not find_symmetries(fixed)


def test_lengths_beyond_tolerance_are_not_symmetric():
    assert find_symmetries(square(100, 60, tol=0.0))  # the 180 turn is exact
    skew = square(100, 60)
    skew.links[2] = Link("c", "d", 104.0, 104.0)  # 4 mm off: beyond the 1 mm tolerance
    assert find_symmetries(skew) == []
    assert find_symmetries(skew.with_tolerance(5.0))  # within 5 mm: ambiguous again


def test_independent_symmetries_are_listed_once_each():
    """Two copies of a symmetric triangle pair, joined rigidly: each swap is reported on its
    own, their product is not."""
    m = [Marker(n) for n in ["a1", "b1", "c1", "a2", "b2", "c2"]]
    links = [
        Link("a1", "b1", 50, 50),
        Link("a1", "c1", 50, 50),
        Link("b1", "c1", 80, 80),
        Link("a2", "b2", 50, 50),
        Link("a2", "c2", 50, 50),
        Link("b2", "c2", 90, 90),
        Link("a1", "a2", 300, 300),
    ]
    syms = find_symmetries(Template("two", m, links, tolerance=1.0))
    assert sorted(tuple(sorted(s.mapping)) for s in syms) == [("b1", "c1"), ("b2", "c2")]


def test_reference_pose_picks_a_breaking_link_with_lengths(make_trial):
    trial = make_trial(n_frames=60, n_segments=1, markers_per_segment=4)
    (t,) = build_template(
        trial, links=[("S0M0", "S0M1"), ("S0M1", "S0M2"), ("S0M2", "S0M3"), ("S0M3", "S0M0")]
    )
    ref = np.array([[0, 0, 0], [100, 0, 0], [100, 60, 0], [0, 60, 0.0]])
    t.reference = ref
    for l, (i, j) in zip(t.links, t.link_index, strict=True):
        l.min = l.max = float(np.linalg.norm(ref[i] - ref[j]))
    syms = find_symmetries(t)
    assert syms and all(s.break_lengths for s in syms if s.break_link)
    text = syms[0].describe()
    assert "<->" in text and "extra marker" in text


def test_body_template_from_pig_has_no_left_right_flip(data):
    from mocapkit.io import read

    trial = read(data("btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"))
    (t,) = build_template(trial)
    assert find_symmetries(t) == []  # RBAK is there to break the mirror


def _rigid(points: dict[str, tuple], tol=1.0) -> Template:
    """All pairwise links of a rigid body, with the body as reference pose."""
    names = list(points)
    ref = np.array([points[n] for n in names], dtype=float)
    links = [
        Link(
            names[i],
            names[j],
            float(np.linalg.norm(ref[i] - ref[j])),
            float(np.linalg.norm(ref[i] - ref[j])),
        )
        for i in range(len(names))
        for j in range(i)
    ]
    return Template("body", [Marker(n) for n in names], links, tolerance=tol, reference=ref)


def test_mirror_or_rotation_from_the_reference_pose():
    tent = _rigid(
        {"a": (0, 0, 0), "b": (50, 30, 0), "c": (50, -30, 0), "d": (120, 0, 0), "e": (40, 0, 40)}
    )
    (mirror,) = find_symmetries(tent)  # b <-> c: lengths cannot tell, only handedness can
    assert mirror.cycles() == [["b", "c"]] and mirror.motion == "mirror"
    assert mirror.break_link is None and "mirror check" in mirror.describe()
    flat = _rigid({"a": (0, 0, 0), "b": (100, 0, 0), "c": (100, 60, 0), "d": (0, 60, 0)})
    syms = find_symmetries(flat)  # a flat rectangle: every symmetry is a rigid turn
    assert syms and all(s.motion == "rotation" for s in syms)
    assert find_symmetries(square(100, 60))[0].motion == "unknown"  # no reference pose


def test_a_ring_of_1000_markers_is_searched_without_recursion_limits():
    # 1000 markers in a ring with equal links: every rotation and reflection is a symmetry;
    # the search recurses once per marker, past Python's default limit of 1000 frames
    m = 1000
    names = [f"m{k}" for k in range(m)]
    links = [Link(names[k], names[(k + 1) % m], 100.0, 101.0) for k in range(m)]
    links += [Link(names[k], names[(k + 2) % m], 190.0, 191.0) for k in range(m)]
    with pytest.warns(RuntimeWarning, match="stopped after"):  # 2000 of them: capped
        syms = find_symmetries(Template("ring", [Marker(n) for n in names], links, tolerance=1.0))
    # the smallest relabeling is a reflection through two opposite markers
    assert syms and len(syms[0].mapping) == m - 2
