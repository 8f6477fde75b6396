"""Two close markers labeled the other way round for a stretch, told by the reference
pose's distances to the markers that move rigidly with both.

A wrist bar's two markers lie 80 mm apart, 94 and 88 mm from the hand's marker. Where
the registration on the static trial took them the other way round, tracking keeps them
so, and every distance the labeling learns comes from the exchanged labels; the link
check (:func:`~mocapkit.track._shape.repair_by_shape`) reads the trial's own lengths
and finds nothing. The reference still tells: over the stretch, the hand's marker stays
at one distance from each point, and those distances are the reference's with the
labels exchanged. On PiG ANTO_M (PiG_Calibration-FlatFoot-Hole -> Motion-FlatFoot-Hole,
bench_label_transfer (a)) the right wrist bar was exchanged for the whole walk: 5.7 % of
the labels wrong. A pair no marker is rigid with but one as far from both (a forefoot's
medial and lateral markers and the heel) is read by which of the two lies nearer to each
of its nearest markers, across a joint as they may be (the ankle's medial and lateral
markers): SprintCalib -> SprintMotion as trajectories had the right forefoot's pair
exchanged over the whole sprint.
"""

from __future__ import annotations

import numpy as np

from mocapkit._geometry import pairwise_distances
from mocapkit.track._shape import _runs
from mocapkit.track._shifted import MATE_MM, NEAR_FACTOR, RIGID_MM, _percentiles

MIN_RUN = 10  # frames of a stretch to read it
PAIR_MM = 150.0  # markers this close in the reference are the pairs looked at
PAIR_NEAREST = 2  # of each marker's nearest
# exchanged when the exchange's misfit (summed over mates, mm) is at most RATIO of the
# labels' own and smaller by GAIN_MM
RATIO, GAIN_MM = 0.4, 8.0
# without rigid mates (a foot's two forefoot markers, equally far from the heel; the
# ankle's markers across the joint): which of the two lies nearer to each of the pair's
# NEAREST neighbours, where the reference says so by NEARER_MM at least, in MOST of the
# frames; exchanged when every such neighbour (TELLING of them at least) says the other
NEAREST, NEARER_MM, MOST, TELLING = 4, 8.0, 0.8, 2


def repair_exchanged_pairs(
    assigned: np.ndarray, points: np.ndarray, reference: np.ndarray, mm: float = 1.0
) -> tuple[np.ndarray, int]:
    """Exchange the labels of two close markers over each stretch in which either is
    labeled and, where both are, their distances to the markers rigid with both fit the
    reference pose clearly better exchanged (:data:`RATIO`, :data:`GAIN_MM`).

    Parameters
    ----------
    assigned : (F, M) ndarray of int64
        Point (row of ``points``) of each marker in each frame, -1 where none.
    points : (N, 3) ndarray
    reference : (M, 3) ndarray
        Reference pose, NaN where none.
    mm : float
        Data units per mm.

    Returns
    -------
    assigned : (F, M) ndarray
        A repaired copy.
    n : int
        Stretches exchanged.
    """
    out = assigned.copy()
    ref_d = pairwise_distances(reference)
    n = 0
    for a, b in close_pairs(ref_d, mm):
        either = (out[:, a] >= 0) | (out[:, b] >= 0)
        for start, stop in _runs(either):
            # judged where both are labeled; exchanged over the whole stretch either is
            # (tracking carried the exchange on while one of the two was hidden)
            both = np.flatnonzero((out[start:stop, a] >= 0) & (out[start:stop, b] >= 0))
            if both.size < MIN_RUN:
                continue
            span = out[start:stop][both]
            if _exchanged(span, points, ref_d, a, b, mm) or _nearer_exchanged(
                span, points, ref_d, a, b, mm
            ):
                rows = slice(start, stop)
                out[rows, a], out[rows, b] = out[rows, b].copy(), out[rows, a].copy()
                n += 1
    return out, n


def close_pairs(ref_d: np.ndarray, mm: float) -> list[tuple[int, int]]:
    """Each marker with its :data:`PAIR_NEAREST` nearest within :data:`PAIR_MM` in the
    reference distances ``ref_d`` (M, M), as sorted pairs, once each."""
    d = np.where(np.isfinite(ref_d), ref_d, np.inf)
    np.fill_diagonal(d, np.inf)
    pairs = set()
    for a in range(len(d)):
        for b in np.argsort(d[a])[:PAIR_NEAREST]:
            if d[a, b] <= PAIR_MM * mm:
                pairs.add((min(a, int(b)), max(a, int(b))))
    return sorted(pairs)


def _exchanged(
    span: np.ndarray, points: np.ndarray, ref_d: np.ndarray, a: int, b: int, mm: float
) -> bool:
    """Whether ``a`` and ``b`` fit the reference clearly better exchanged over ``span``
    (F, M), by their median distances to the markers rigid with both."""
    x = np.where((span >= 0)[..., None], points[np.maximum(span, 0)], np.nan)
    got_a, got_b, mates = _rigid_with_both(x, a, b, mm)
    if mates.size == 0:
        return False
    ra, rb = ref_d[a, mates], ref_d[b, mates]
    known = np.isfinite(ra) & np.isfinite(rb)
    if not known.any():
        return False
    got_a, got_b, ra, rb = got_a[known], got_b[known], ra[known], rb[known]
    own = float(np.sum(np.abs(got_a - ra) + np.abs(got_b - rb)))
    swapped = float(np.sum(np.abs(got_a - rb) + np.abs(got_b - ra)))
    return swapped <= RATIO * own and own - swapped >= GAIN_MM * mm


def _rigid_with_both(
    x: np.ndarray, a: int, b: int, mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median distances of ``a`` and of ``b`` to the markers that keep both distances
    (5th to 95th percentile within :data:`RIGID_MM`, shorter than :data:`MATE_MM`) over
    the frames of ``x`` (F, M, 3), the nearest of them (:data:`NEAR_FACTOR`), and those
    markers."""
    others = np.setdiff1d(np.arange(x.shape[1]), [a, b])
    da = np.linalg.norm(x[:, others] - x[:, a : a + 1], axis=2)
    db = np.linalg.norm(x[:, others] - x[:, b : b + 1], axis=2)
    seen = (np.isfinite(da).mean(axis=0) >= 0.5) & (np.isfinite(db).mean(axis=0) >= 0.5)
    if not seen.any():
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    others, da, db = others[seen], da[:, seen], db[:, seen]
    lo_a, mid_a, hi_a = _percentiles(da, (5.0, 50.0, 95.0))
    lo_b, mid_b, hi_b = _percentiles(db, (5.0, 50.0, 95.0))
    rigid = (hi_a - lo_a <= RIGID_MM * mm) & (hi_b - lo_b <= RIGID_MM * mm)
    rigid &= np.maximum(mid_a, mid_b) <= MATE_MM * mm
    if not rigid.any():
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    nearest = np.minimum(mid_a, mid_b)
    near = rigid & (nearest <= NEAR_FACTOR * nearest[rigid].min())
    return mid_a[near], mid_b[near], others[near]


def _nearer_exchanged(
    span: np.ndarray, points: np.ndarray, ref_d: np.ndarray, a: int, b: int, mm: float
) -> bool:
    """Whether, over ``span`` (F, M), the markers nearest the pair see ``a`` and ``b``
    the other way round from the reference: for each, which of the two is nearer
    (d(a, k) - d(b, k), compared with the reference's, :data:`NEARER_MM`), in
    :data:`MOST` of the frames (:data:`NEAREST`, :data:`TELLING`)."""
    x = np.where((span >= 0)[..., None], points[np.maximum(span, 0)], np.nan)
    pair_ref = np.fmin(ref_d[a], ref_d[b])
    order = [
        k for k in np.argsort(np.where(np.isfinite(pair_ref), pair_ref, np.inf)) if k not in (a, b)
    ]
    told = 0
    for k in order[:NEAREST]:
        ref_diff = ref_d[a, k] - ref_d[b, k]
        if not np.isfinite(ref_diff) or abs(ref_diff) < NEARER_MM * mm:
            continue
        diff = np.linalg.norm(x[:, a] - x[:, k], axis=1) - np.linalg.norm(
            x[:, b] - x[:, k], axis=1
        )
        diff = diff[np.isfinite(diff)]
        if diff.size < MIN_RUN:
            continue
        if np.mean(np.sign(diff) == -np.sign(ref_diff)) < MOST:
            return False  # this one sees them as the reference does, or cannot tell
        told += 1
    return told >= TELLING
