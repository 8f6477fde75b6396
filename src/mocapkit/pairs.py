"""Sorted pairwise distances of one frame and candidate pairs per length interval.

This is the first step of template graph matching (seed paper, Algorithm 1, steps 1–2):
all point pairs ("real-time edges") sorted by length, then, for each template link
``[lo, hi]``, the pairs whose length falls inside it, found by binary search.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mocapkit._backend import core


class SortedPairs(NamedTuple):
    dist: np.ndarray  # (P,) float64, ascending
    i: np.ndarray  # (P,) int32, first point, i < j
    j: np.ndarray  # (P,) int32


class CandidatePairs(NamedTuple):
    pairs: SortedPairs
    offsets: np.ndarray  # (K + 1,) int64; interval k owns index[offsets[k]:offsets[k+1]]
    index: np.ndarray  # (C,) int64 rows of ``pairs``

    def of(self, k: int) -> np.ndarray:
        """Rows of :attr:`pairs` that fall in interval ``k``."""
        return self.index[self.offsets[k] : self.offsets[k + 1]]


def _as_points(points) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


def _as_intervals(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    lo = np.ascontiguousarray(lo, dtype=np.float64).reshape(-1)
    hi = np.ascontiguousarray(hi, dtype=np.float64).reshape(-1)
    if lo.shape != hi.shape:
        raise ValueError(f"lo and hi must have the same length, got {lo.size} and {hi.size}")
    return lo, hi


def sorted_pairs_reference(points: np.ndarray) -> SortedPairs:
    """NumPy reference of :func:`sorted_pairs`."""
    pts = _as_points(points)
    valid = np.flatnonzero(np.isfinite(pts).all(axis=1)).astype(np.int32)
    a, b = np.triu_indices(valid.size, k=1)
    i, j = valid[a], valid[b]
    diff = pts[i] - pts[j]
    # Written out so the summation order matches the C++ core bit for bit.
    dist = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1] + diff[:, 2] * diff[:, 2])
    order = np.argsort(dist, kind="stable")
    return SortedPairs(dist[order], i[order], j[order])


def candidate_pairs_reference(points: np.ndarray, lo, hi) -> CandidatePairs:
    """NumPy reference of :func:`candidate_pairs`."""
    lo, hi = _as_intervals(lo, hi)
    pairs = sorted_pairs_reference(points)
    start = np.searchsorted(pairs.dist, lo, side="left")
    stop = np.maximum(np.searchsorted(pairs.dist, hi, side="right"), start)
    offsets = np.concatenate([[0], np.cumsum(stop - start)]).astype(np.int64)
    index = np.concatenate(
        [np.arange(s, e, dtype=np.int64) for s, e in zip(start, stop, strict=True)]
        or [np.empty(0, np.int64)]
    )
    return CandidatePairs(pairs, offsets, index)


def sorted_pairs(points: np.ndarray) -> SortedPairs:
    """All pairs of one frame's points sorted by length.

    Parameters
    ----------
    points : (N, 3) array_like
        One frame. Rows with a NaN or infinite coordinate take part in no pair.

    Returns
    -------
    SortedPairs
        ``dist``, ``i``, ``j`` of the ``M (M - 1) / 2`` pairs of the ``M`` finite points,
        ascending by length, ties in ``(i, j)`` order.
    """
    pts = _as_points(points)
    ext = core()
    if ext is None:
        return sorted_pairs_reference(pts)
    return SortedPairs(*ext.sorted_pairs(pts))


def candidate_pairs(points: np.ndarray, lo, hi) -> CandidatePairs:
    """Pairs of one frame whose length lies in each interval ``[lo[k], hi[k]]``.

    Parameters
    ----------
    points : (N, 3) array_like
        One frame.
    lo, hi : (K,) array_like
        Inclusive bounds, one interval per template link.

    Returns
    -------
    CandidatePairs
        The sorted pairs and, per interval, the rows of them inside it.
    """
    pts = _as_points(points)
    lo, hi = _as_intervals(lo, hi)
    ext = core()
    if ext is None:
        return candidate_pairs_reference(pts, lo, hi)
    dist, i, j, offsets, index = ext.candidate_pairs(pts, lo, hi)
    return CandidatePairs(SortedPairs(dist, i, j), offsets, index)
