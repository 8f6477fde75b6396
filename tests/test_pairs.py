"""Parity of the C++ candidate-pair kernel with its NumPy reference."""

import numpy as np
import pytest

from _marks import needs_core
from mocapkit import _backend
from mocapkit.io import read_pointcloud
from mocapkit.pairs import (
    candidate_pairs,
    candidate_pairs_reference,
    sorted_pairs,
    sorted_pairs_reference,
)


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@needs_core
@pytest.mark.parametrize("n", [0, 1, 2, 3, 37, 200])
def test_sorted_pairs_parity_random(n):
    rng = np.random.default_rng(n)
    pts = rng.normal(scale=300, size=(n, 3))
    if n > 5:
        pts[rng.choice(n, 3, replace=False)] = np.nan
    assert _same(sorted_pairs(pts), sorted_pairs_reference(pts))


@needs_core
def test_sorted_pairs_ties_are_ordered():
    lattice = np.stack(np.meshgrid(*[np.arange(4.0)] * 3), -1).reshape(-1, 3) * 10
    got = sorted_pairs(lattice)
    assert _same(got, sorted_pairs_reference(lattice))
    # equal lengths come in (i, j) order
    same = got.dist == got.dist[0]
    key = got.i[same].astype(np.int64) * 1000 + got.j[same]
    assert (np.diff(key) > 0).all()


@needs_core
def test_candidate_pairs_parity_random():
    rng = np.random.default_rng(1)
    pts = rng.normal(scale=200, size=(60, 3))
    lo = rng.uniform(0, 400, 50)
    hi = lo + rng.uniform(-5, 40, 50)  # some empty (hi < lo) intervals
    got, ref = candidate_pairs(pts, lo, hi), candidate_pairs_reference(pts, lo, hi)
    assert _same(got.pairs, ref.pairs)
    assert np.array_equal(got.offsets, ref.offsets)
    assert np.array_equal(got.index, ref.index)


def test_candidate_pairs_are_inside_their_interval():
    rng = np.random.default_rng(2)
    pts = rng.normal(scale=100, size=(30, 3))
    lo, hi = np.array([10.0, 50.0, 120.0]), np.array([40.0, 50.0, 200.0])
    c = candidate_pairs(pts, lo, hi)
    for k in range(3):
        d = c.pairs.dist[c.of(k)]
        assert ((d >= lo[k]) & (d <= hi[k])).all()
        inside = (c.pairs.dist >= lo[k]) & (c.pairs.dist <= hi[k])
        assert inside.sum() == d.size


def test_fallback_matches_core(monkeypatch):
    rng = np.random.default_rng(3)
    pts = rng.normal(scale=100, size=(25, 3))
    with_core = sorted_pairs(pts)
    with _backend.backend("python"):
        assert _backend.core() is None
        assert _same(sorted_pairs(pts), with_core)
    assert (_backend.core() is None) == (not _backend.has_core())


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        sorted_pairs(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="same length"):
        candidate_pairs(np.zeros((4, 3)), [1.0, 2.0], [3.0])


@needs_core
def test_parity_on_8board_frames(data):
    seq = read_pointcloud(data("graph-matching-cortex/input/Cotex/8Board1.txt"))
    from mocapkit.template import read_seed_links

    templates = read_seed_links(
        data("graph-matching-cortex/input/Cotex/8Board_marker_templates.txt")
    )
    lo = np.concatenate([t.link_bounds()[0] for t in templates])
    hi = np.concatenate([t.link_bounds()[1] for t in templates])
    for f in range(0, seq.n_frames, 25):
        pts = seq.frame(f)
        got, ref = candidate_pairs(pts, lo, hi), candidate_pairs_reference(pts, lo, hi)
        assert _same(got.pairs, ref.pairs)
        assert np.array_equal(got.index, ref.index)
        assert np.array_equal(got.offsets, ref.offsets)
