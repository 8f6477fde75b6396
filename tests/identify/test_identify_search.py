"""Behaviour of single-frame identification: partial matches, support, joint assignment,
budget, anchors, candidates and bad input (both engines)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import ALL_PAIRS, place, rigid_template, two_hands
from mocapkit._backend import core
from mocapkit.errors import MocapkitError
from mocapkit.identify import Matcher, identify
from mocapkit.template import Link, Marker, Template

ENGINES = [False, True] if core() is not None else [False]


def _links_template(name, pos, pairs, tolerance=2.0) -> Template:
    names = [f"{name}{k}" for k in range(len(pos))]
    links = [
        Link(
            names[a],
            names[b],
            float(np.linalg.norm(pos[a] - pos[b])),
            float(np.linalg.norm(pos[a] - pos[b])),
        )
        for a, b in pairs
    ]
    return Template(name, [Marker(s) for s in names], links, tolerance=tolerance)


def _key(res):
    return (
        [
            (m.template, m.instance, m.indices.tolist(), m.n_found, m.residual, sorted(m.flags))
            for m in res.instances
        ],
        res.unassigned.tolist(),
        sorted(res.flags),
        res.nodes,
    )


def _both(matcher: Matcher, pts, **kw):
    """Run every engine, check they agree exactly, return the result."""
    results = [matcher.identify(pts, use_core=c, **kw) for c in ENGINES]
    for r in results[1:]:
        assert _key(r) == _key(results[0])
    return results[0]


BOARD = np.array([[0, 0, 0], [100, 0, 0], [130, 70, 0], [20, 90, 0]], dtype=float)


def test_seed_board_without_reference_and_partial():
    tpl = _links_template("B", BOARD, ALL_PAIRS)
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.uniform(500, 900, (5, 3)), BOARD + 1000.0])
    res = _both(Matcher([tpl]), pts)
    assert [m.indices.tolist() for m in res.instances] == [[5, 6, 7, 8]]
    assert res.instances[0].flags == set()
    assert res.unassigned.tolist() == [0, 1, 2, 3, 4]
    # one marker occluded: still identified, flagged partial
    res = _both(Matcher([tpl]), np.delete(pts, 7, axis=0))
    assert [m.indices.tolist() for m in res.instances] == [[5, 6, -1, 7]]
    assert "partial" in res.instances[0].flags
    # two occluded exceeds the default of one missing marker for 4-marker sets
    assert _both(Matcher([tpl]), np.delete(pts, [6, 7], axis=0)).instances == []


def test_marker_never_labeled_from_a_single_link():
    # triangle 0-1-2 plus a pendant marker 3 linked to 2 only
    pos = np.array([[0, 0, 0], [80, 0, 0], [30, 60, 0], [30, 140, 10]], dtype=float)
    tpl = _links_template("T", pos, [(0, 1), (0, 2), (1, 2), (2, 3)])
    res = _both(Matcher([tpl]), pos)
    assert res.instances[0].indices.tolist() == [0, 1, 2, -1]
    assert res.unassigned.tolist() == [3]
    relaxed = _both(Matcher([tpl], min_support=1), pos)
    assert relaxed.instances[0].indices.tolist() == [0, 1, 2, 3]


def test_joint_assignment_does_not_let_a_listed_first_template_steal():
    # B is A plus a fifth marker: on A's points alone, B would match 4 of 5 markers
    pos_b = np.concatenate([BOARD, [[60, 40, 80]]])
    b = _links_template("B", pos_b, [*ALL_PAIRS, (0, 4), (1, 4), (2, 4), (3, 4)])
    a = _links_template("A", BOARD, ALL_PAIRS)
    rng = np.random.default_rng(4)
    pts = BOARD @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T
    res = _both(Matcher([b, a]), pts)
    assert [(m.template, m.indices.tolist()) for m in res.instances] == [(1, [0, 1, 2, 3])]
    # with B really present too, both are found on their own points
    both = np.concatenate([pts, pos_b + 500.0])
    res = _both(Matcher([b, a]), both)
    assert [(m.template, m.indices.tolist()) for m in res.instances] == [
        (0, [4, 5, 6, 7, 8]),
        (1, [0, 1, 2, 3]),
    ]


def test_best_residual_wins_and_ties_are_deterministic():
    tpl = rigid_template(5, seed=2, tolerance=4.0)
    rng = np.random.default_rng(0)
    x = place(tpl, rng, noise=0.0)
    ghost = x[2] + np.array([2.5, 0.0, 0.0])  # within tolerance, but worse than the truth
    pts = np.concatenate([[ghost], x])
    res = _both(Matcher([tpl], ambiguity=None), pts)
    assert res.instances[0].indices.tolist() == [1, 2, 3, 4, 5]
    assert res.unassigned.tolist() == [0]
    assert "ambiguous" not in res.instances[0].flags
    # a square: four equally good rotations; the first in search order wins, every time
    square = np.array([[0, 0, 0], [50, 0, 0], [50, 50, 0], [0, 50, 0]], dtype=float)
    sq = _links_template("S", square, ALL_PAIRS)
    first = _both(Matcher([sq]), square[::-1].copy())
    for _ in range(3):
        assert _key(_both(Matcher([sq]), square[::-1].copy())) == _key(first)


def test_two_instances_and_ghosts():
    tpl = rigid_template(6, seed=5)
    rng = np.random.default_rng(9)
    x1, x2 = place(tpl, rng), place(tpl, rng, offset=(0, 900, 0))
    ghosts = rng.uniform(-300, 300, (10, 3)) + [0, 450, 0]
    pts = np.concatenate([ghosts, x2, x1])
    res = _both(Matcher([tpl], instances=3), pts)
    got = sorted(m.indices.tolist() for m in res.instances)
    assert got == [list(range(10, 16)), list(range(16, 22))]
    assert [m.instance for m in res.instances] == [0, 1]
    assert res.unassigned.tolist() == list(range(10))


@pytest.mark.parametrize("core", ENGINES)
def test_adversarial_lattice_stops_at_the_budget(core):
    g = np.arange(7) * 50.0
    lattice = np.stack(np.meshgrid(g, g, g[:5], indexing="ij"), axis=-1).reshape(-1, 3)
    pos = np.array(
        [[0, 0, 0], [50, 0, 0], [50, 50, 0], [0, 50, 50], [100, 50, 50], [100, 100, 0]],
        dtype=float,
    )
    tpl = _links_template("L", pos, [(a, b) for a in range(6) for b in range(a + 1, 6)], 0.5)
    budget = 3000 if not core else 50_000
    t0 = time.perf_counter()
    res = Matcher([tpl], instances=20).identify(lattice, budget=budget, use_core=core)
    assert time.perf_counter() - t0 < 30  # bounded; a hang would never return
    assert "budget_exhausted" in res.flags and res.nodes == budget
    for m in res.instances:  # whatever was found is still a consistent match
        d = np.linalg.norm(lattice[m.indices[:, None]] - lattice[m.indices[None]], axis=2)
        ref = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        assert np.abs(d - ref).max() <= 0.5 + 1e-9


def test_budget_parity_on_the_lattice():
    if core() is None:
        pytest.skip("C++ core not built")
    g = np.arange(5) * 40.0
    lattice = np.stack(np.meshgrid(g, g, g[:3], indexing="ij"), axis=-1).reshape(-1, 3)
    pos = np.array([[0, 0, 0], [40, 0, 0], [40, 40, 0], [0, 40, 40]], dtype=float)
    tpl = _links_template("L", pos, ALL_PAIRS, 0.5)
    _both(Matcher([tpl], instances=5), lattice, budget=4000)


def test_anchors_complete_a_chosen_instance():
    tpl = rigid_template(6, seed=7)
    rng = np.random.default_rng(2)
    x1, x2 = place(tpl, rng), place(tpl, rng, offset=(700, 0, 0))
    pts = np.concatenate([x1, x2])
    anchor = np.full(6, -1)
    anchor[[0, 3]] = [6, 9]
    res = _both(Matcher([tpl], instances=2), pts, anchors=[(0, anchor)])
    first = res.instances[0]
    assert first.indices.tolist() == list(range(6, 12)) and "anchored" in first.flags
    assert res.instances[1].indices.tolist() == list(range(6))
    with pytest.raises(MocapkitError, match="needs 6 indices"):
        identify(pts, [tpl], anchors=[(0, [1, 2])])
    with pytest.raises(MocapkitError, match="out of range"):
        identify(pts, [tpl], anchors=[(0, [99, -1, -1, -1, -1, -1])])
    with pytest.raises(MocapkitError, match="template 3"):
        identify(pts, [tpl], anchors=[(3, anchor)])
    nan_pts = pts.copy()
    nan_pts[6] = np.nan
    with pytest.raises(MocapkitError, match="NaN"):
        identify(nan_pts, [tpl], anchors=[(0, anchor)])


def test_candidates_mask_and_nan_rows():
    tpl = rigid_template(5, seed=3)
    rng = np.random.default_rng(5)
    x1, x2 = place(tpl, rng), place(tpl, rng, offset=(0, 0, 600))
    pts = np.concatenate([x1, [[np.nan] * 3], x2])
    allowed = np.ones(len(pts), dtype=bool)
    allowed[:5] = False
    res = _both(Matcher([tpl], instances=2), pts, candidates=allowed)
    assert [m.indices.tolist() for m in res.instances] == [list(range(6, 11))]
    assert res.unassigned.tolist() == [0, 1, 2, 3, 4]  # the NaN row is not a point
    with pytest.raises(MocapkitError, match="bool array"):
        identify(pts, [tpl], candidates=np.ones(3, dtype=bool))


def test_bad_arguments():
    tpl = rigid_template(4, seed=1)
    with pytest.raises(MocapkitError, match=r"shape \(N, 3\)"):
        identify(np.zeros((4, 2)), [tpl])
    with pytest.raises(MocapkitError, match="at least one template"):
        identify(np.zeros((4, 3)), [])
    with pytest.raises(MocapkitError, match="budget"):
        identify(np.zeros((4, 3)), [tpl], budget=0)
    with pytest.raises(MocapkitError, match="one value per template"):
        Matcher([tpl], instances=[1, 2])
    with pytest.raises(MocapkitError, match="relax"):
        Matcher([tpl], relax=0.5)
    assert identify(np.empty((0, 3)), [tpl]).instances == []


def test_relaxed_second_pass_only_takes_leftover_points():
    tpl = _links_template("B", BOARD, ALL_PAIRS, tolerance=2.0)
    bent = BOARD.copy()
    bent[2] += [3.0, 0.0, 0.0]  # two markers 3 mm off: beyond 2 mm, within 4 mm
    bent[3] += [0.0, -3.0, 0.0]
    pts = np.concatenate([BOARD, bent + 400.0])
    strict = _both(Matcher([tpl], instances=2, relax=None), pts)
    assert [m.indices.tolist() for m in strict.instances] == [[0, 1, 2, 3]]
    res = _both(Matcher([tpl], instances=2), pts)  # tolerance x2 on what is left
    assert res.instances[0].indices.tolist() == [0, 1, 2, 3]
    second = res.instances[1]
    assert "relaxed" in second.flags and "relaxed" not in res.instances[0].flags
    assert second.n_found >= 3 and set(second.indices[second.indices >= 0]) <= {4, 5, 6, 7}


def test_sequence_matches_frame_by_frame():
    from mocapkit.trial import PointCloudSequence

    tpl = rigid_template(5, seed=8)
    rng = np.random.default_rng(6)
    frames = [
        np.concatenate([place(tpl, rng), rng.uniform(-500, 500, (k % 4, 3))]) for k in range(12)
    ]
    seq = PointCloudSequence.from_frames(frames)
    matcher = Matcher([tpl])
    for engine in ENGINES:
        out = matcher.identify_sequence(seq, use_core=engine)
        assert out.seconds.shape == (12,) and (out.seconds >= 0).all()
        for f, res in enumerate(out.frames):
            assert _key(res) == _key(matcher.identify(seq.frame(f), use_core=False))


def test_ambiguous_markers_are_left_unlabeled_not_guessed():
    tpl = rigid_template(5, seed=2, tolerance=4.0)
    rng = np.random.default_rng(0)
    x = place(tpl, rng, noise=0.0)
    # a ghost 2.5 mm from marker 2 fits its links about as well as the truth: unlabeled
    near = np.concatenate([[x[2] + np.array([2.5, 0.0, 0.0])], x])
    res = _both(Matcher([tpl]), near)
    m = res.instances[0]
    assert m.indices.tolist() == [1, 2, -1, 4, 5] and m.n_found == 4
    assert {"ambiguous", "partial"} <= m.flags
    assert res.unassigned.tolist() == [0, 3]
    # a ghost far outside the noise (15 mm) does not make it ambiguous
    far = np.concatenate([[x[2] + np.array([0.0, 0.0, 60.0])], x])
    res = _both(Matcher([tpl]), far)
    assert res.instances[0].indices.tolist() == [1, 2, 3, 4, 5]
    assert "ambiguous" not in res.instances[0].flags
    # two markers whose links cannot tell them apart (mirror images across the plane of
    # the others): both unlabeled, the rest kept; without the check one is guessed
    pos = np.array([[0, 0, 0], [100, 0, 0], [30, 80, 0], [40, 30, 60], [40, 30, -60]], dtype=float)
    sym = _links_template(
        "Y", pos, [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3), (0, 4), (1, 4), (2, 4)]
    )
    res = _both(Matcher([sym]), pos)
    assert res.instances[0].indices.tolist() == [0, 1, 2, -1, -1]
    assert "ambiguous" in res.instances[0].flags
    guess = _both(Matcher([sym], ambiguity=None), pos).instances[0]
    assert sorted(guess.indices.tolist()[3:]) == [3, 4] and "ambiguous" not in guess.flags


def test_two_pairs_swapped_together_are_ambiguous():
    # a head: four markers symmetric left/right of the plane x = 0 holding three more
    pos = np.array(
        [
            [-50, 80, 0],
            [50, 80, 0],
            [-45, -60, 0],
            [45, -60, 0],
            [0, -150, -100],
            [0, 0, 80],
            [0, 100, -60],
        ],
        dtype=float,
    )
    pairs = [*ALL_PAIRS, *[(k, m) for k in range(4) for m in (4, 5)], (4, 5), (4, 6), (5, 6)]
    tpl = _links_template("H", pos, pairs)
    rng = np.random.default_rng(2)
    pts = pos @ np.linalg.qr(rng.normal(size=(3, 3)))[0].T
    res = _both(Matcher([tpl]), pts)
    assert res.instances[0].indices.tolist() == [-1, -1, -1, -1, 4, 5, 6]
    assert "ambiguous" in res.instances[0].flags
    assert res.unassigned.tolist() == [0, 1, 2, 3]
    # one pair moved off the symmetry: nothing is ambiguous any more
    pos2 = pos.copy()
    pos2[1] = [60, 95, 0]
    res = _both(Matcher([_links_template("H", pos2, pairs)]), pos2)
    assert res.instances[0].indices.tolist() == list(range(7))


def test_markers_shifted_along_a_chain_with_one_hidden_are_ambiguous():
    # wrist W1, W2 and finger F in a row, 50 mm apart, over a triangle E1-E3; F is hidden.
    # W2 also fits W1's point and F fits W2's point (their ranges to the triangle span
    # both), so "W2, F" explains the two points as well as "W1, W2": no single swap, move
    # or reading-as-hidden shows it, only the two points relabeled together.
    tri = np.array([[0, 0, 0], [100, 0, 0], [30, 80, 0]], dtype=float)
    w1, w2, f = np.array([[50, 40, 150], [50, 40, 200], [50, 40, 250]], dtype=float)
    names = ["E1", "E2", "E3", "W1", "W2", "F"]
    links = [
        Link(
            names[a],
            names[b],
            float(np.linalg.norm(tri[a] - tri[b])),
            float(np.linalg.norm(tri[a] - tri[b])),
        )
        for a, b in [(0, 1), (0, 2), (1, 2)]
    ]
    for name, spots in (("W1", [w1]), ("W2", [w1, w2]), ("F", [w2, f])):
        for k in range(3):
            d = [float(np.linalg.norm(tri[k] - x)) for x in spots]
            links.append(Link(f"E{k + 1}", name, min(d) - 3.0, max(d) + 3.0))
    links += [Link("W1", "W2", 50, 50), Link("W2", "F", 50, 50), Link("W1", "F", 100, 100)]
    tpl = Template("Arm", [Marker(s) for s in names], links, tolerance=2.0)
    pts = np.concatenate([tri, [w1, w2]])
    res = _both(Matcher([tpl], relax=None), pts)
    m = res.instances[0]
    assert m.indices.tolist() == [0, 1, 2, -1, -1, -1] and "ambiguous" in m.flags
    guess = _both(Matcher([tpl], relax=None, ambiguity=None), pts).instances[0]
    assert guess.n_found == 5 and "ambiguous" not in guess.flags


def test_hands_traded_with_the_wrists_hidden_are_ambiguous():
    # Without the wrists each hand fits every link to the trunk in the other's place: no
    # swap of two markers, double swap or relabeling of three shows it, only the six
    # hand markers relabeled together (a group swap).
    tpl, pos = two_hands()
    rng = np.random.default_rng(3)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    order = rng.permutation(10)  # the wrists (10, 11) hidden
    pts = pos[order] @ rot.T
    res = _both(Matcher([tpl]), pts)
    m = res.instances[0]
    where = {int(p): k for k, p in enumerate(order)}
    assert m.indices.tolist()[:4] == [where[c] for c in range(4)]
    assert m.indices.tolist()[4:] == [-1] * 8 and "ambiguous" in m.flags
    guess = _both(Matcher([tpl], ambiguity=None), pts).instances[0]
    assert guess.n_found == 10 and "ambiguous" not in guess.flags
    # a wrist seen breaks the symmetry: everything labeled, and right
    for seen in ([10], [10, 11]):
        order = rng.permutation(10 + len(seen))
        keep = np.concatenate([np.arange(10), seen])[order]
        res = _both(Matcher([tpl]), pos[keep] @ rot.T)
        m = res.instances[0]
        assert "ambiguous" not in m.flags
        assert [int(keep[p]) if p >= 0 else -1 for p in m.indices] == list(range(10)) + [
            k if k in seen else -1 for k in (10, 11)
        ]
