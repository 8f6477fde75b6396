"""Labels shifted along a limb: a stretch of one marker's labels that belongs to a marker
the labeling left without points.

A static trial can hold a limb in another pose than the motion (an elbow bent where the
walk swings it straight). Registered on it, the forearm's point takes the wrist's label,
the wrist's point none, and tracking keeps that for the whole trial: every distance the
labeling checks is learned from the same wrong labels. The reference pose still tells:
a point moves rigidly with its segment mates in the motion, and its distance to them is
the reference's distance of the marker it really is (a segment keeps its shape in every
pose), not of the one its label names. On Rajagopal static_walk_1 -> motion_capture_walk
(bench_label_transfer (a)) the right forearm was labeled as the wrist for the whole
trial: 2.8 % of the labels wrong.
"""

from __future__ import annotations

import numpy as np

from mocapkit._geometry import pairwise_distances
from mocapkit.track._shape import _runs

MIN_RUN = 20  # frames of a label's stretch to read it
RIGID_MM = 6.0  # a mate's distance spans no more over the stretch (5th to 95th percentile)
MATE_MM = 500.0  # and is no longer: a far marker keeping its distance does so by chance
NEAR_FACTOR = 1.5  # mates within this of the nearest one's distance are read
MIN_MATES = (
    1  # segment mates, at least, that must tell (a forearm has one left: its wrist is lost)
)
FREE = 0.9  # share of the stretch's frames a candidate marker must be unlabeled in
MISFIT_MM, MISFIT_REL = 25.0, 0.1  # a label this far off its mates' distances is wrong
FIT_MM, FIT_REL = 8.0, 0.04  # the marker it really is fits within this
CLEAR = 3.0  # and the next best candidate fits this much worse
DROP = 2.0  # times the misfit: a doubtful label this far off, fitting no marker, is dropped


def _percentiles(d: np.ndarray, qs: tuple[float, ...]) -> list[np.ndarray]:
    """Percentiles ``qs`` of each column of ``d`` (F, C) over its finite values (each
    column has one at least), interpolated as ``np.percentile`` does; a sort, where
    ``np.nanpercentile`` loops over the columns."""
    v = np.sort(d, axis=0)  # NaN last
    n = np.isfinite(v).sum(axis=0)
    col = np.arange(v.shape[1])
    out = []
    for q in qs:
        pos = (n - 1) * q / 100.0
        below = np.floor(pos).astype(np.int64)
        above = np.minimum(below + 1, n - 1)
        frac = pos - below
        out.append(v[below, col] * (1.0 - frac) + v[above, col] * frac)
    return out


def _mates(x: np.ndarray, a: int, mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Markers moving rigidly with marker ``a`` over the frames of ``x`` (F, M, 3) in
    which ``a`` is labeled, the nearest of them (:data:`NEAR_FACTOR`), and the median
    distance to each."""
    d = np.linalg.norm(x - x[:, a : a + 1], axis=2)  # (F, M)
    d[:, a] = np.nan
    cols = np.flatnonzero(np.isfinite(d).mean(axis=0) >= 0.5)
    if cols.size == 0:
        return cols, np.zeros(0)
    lo, mid, hi = _percentiles(d[:, cols], (5.0, 50.0, 95.0))
    rigid = (hi - lo <= RIGID_MM * mm) & (mid <= MATE_MM * mm)
    mates, dist = cols[rigid], mid[rigid]
    # the nearest: a far one can move with it only while the joint between them rests
    near = dist <= NEAR_FACTOR * dist.min() if dist.size else np.zeros(0, dtype=bool)
    return mates[near], dist[near]


def _misfit(ref_d: np.ndarray, got: np.ndarray) -> np.ndarray:
    """Median over mates of |distance seen - reference distance|, per candidate
    (``ref_d`` (C, K) of each candidate to the K mates, ``got`` (K,))."""
    return np.nanmedian(np.abs(ref_d - got[None]), axis=1)


def repair_shifted_labels(
    assigned: np.ndarray,
    points: np.ndarray,
    reference: np.ndarray,
    mm: float = 1.0,
    doubtful: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, int]]:
    """Move each stretch of a marker's labels to the unlabeled marker whose reference
    distances to the stretch's segment mates fit, where its own clearly do not; a
    ``doubtful`` marker's stretch that fits no marker is unlabeled.

    Parameters
    ----------
    assigned : (F, M) ndarray of int64
        Point (row of ``points``) of each marker in each frame, -1 where none.
    points : (N, 3) ndarray
    reference : (M, 3) ndarray
        Reference pose, NaN where none.
    mm : float
        Data units per mm.
    doubtful : (M,) ndarray of bool, optional
        Markers whose labels nothing else confirmed (a relabeling's, of markers the
        labeling before it never found): where their mates' distances contradict the
        reference and fit no other marker, the stretch is unlabeled rather than kept.

    Returns
    -------
    assigned : (F, M) ndarray
        A repaired copy.
    counts : dict
        ``moved`` and ``dropped`` stretches.
    """
    out = assigned.copy()
    ref_d = pairwise_distances(reference)  # (M, M)
    doubtful = np.zeros(out.shape[1], dtype=bool) if doubtful is None else doubtful
    counts = {"moved": 0, "dropped": 0}
    # every move first: a doubtful marker's mates may be the shifted labels themselves
    for drop in (False, True):
        for a in np.flatnonzero(doubtful) if drop else range(out.shape[1]):
            for start, stop in _runs(out[:, a] >= 0):
                if stop - start < MIN_RUN:
                    continue
                done = _repair_run(out, points, ref_d, int(a), start, stop, mm, drop)
                if done:
                    counts[done] += 1
    return out, counts


def _repair_run(
    out: np.ndarray,
    points: np.ndarray,
    ref_d: np.ndarray,
    a: int,
    start: int,
    stop: int,
    mm: float,
    doubtful: bool,
) -> str | None:
    """Move frames [start, stop) of marker ``a``'s labels where they fit another marker,
    or unlabel them where ``a`` is doubtful and they fit none
    (:func:`repair_shifted_labels`): "moved", "dropped" or None."""
    span = out[start:stop]
    x = np.where((span >= 0)[..., None], points[np.maximum(span, 0)], np.nan)
    mates, got = _mates(x, a, mm)
    if len(mates) < MIN_MATES:
        return 0
    own = float(_misfit(ref_d[[a]][:, mates], got)[0])
    if not own > MISFIT_MM * mm + MISFIT_REL * float(np.median(got)):
        return None
    b = _fitting(span, ref_d, mates, got, mm)
    rows = np.arange(start, stop)
    if b is None:
        if not doubtful or own <= DROP * (MISFIT_MM * mm + MISFIT_REL * float(np.median(got))):
            return None
        out[rows, a] = -1
        return "dropped"
    take = out[rows, b] < 0
    out[rows[take], b] = out[rows[take], a]
    out[rows[take], a] = -1
    return "moved"


def _fitting(span: np.ndarray, ref_d: np.ndarray, mates, got, mm: float) -> int | None:
    """The marker unlabeled in (nearly) all frames of ``span`` (F, M) whose reference
    distances to ``mates`` fit the distances seen (``got``), if one clearly does."""
    free = np.flatnonzero((span < 0).mean(axis=0) >= FREE)
    free = free[np.isfinite(ref_d[free][:, mates]).all(axis=1)]
    if free.size == 0:
        return None
    fit = _misfit(ref_d[free][:, mates], got)
    order = np.argsort(fit)
    best = float(fit[order[0]])
    if best > FIT_MM * mm + FIT_REL * float(np.median(got)):
        return None
    if free.size > 1 and fit[order[1]] < CLEAR * max(best, mm):
        return None  # two markers fit alike: nothing says which
    return int(free[order[0]])
