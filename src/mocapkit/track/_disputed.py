"""Labels two runs of the pose labeler dispute, given to the run whose point fits the
reference pose.

The pose labeler runs from two starting frames and keeps the labels both give
(:func:`~mocapkit.track._pose.consensus`). A start where a segment's markers were not
found picks them up later, and may pick them up exchanged: the next pass learns its
partner distances from those labels and keeps the exchange for the whole trial, and the
consensus loses every frame of both markers. On the `mocapkit demo` pair (PiG BELT_C,
static trial -> walk) the start at frame 37 took the right heel and toe exchanged: the
right foot's two markers were never labeled (0 of 264 heel points). The reference pose
tells which run is right: the exchanged heel lies a toe's distance from the ankle.
"""

from __future__ import annotations

import numpy as np

from mocapkit._geometry import pairwise_distances
from mocapkit.trial import PointCloudSequence

# a marker's nearest in the reference (at most NEIGHBOURS, within NEAR_FACTOR of the
# nearest's distance: a static trial's farther ones, the other foot, move apart in motion)
# judge its point
NEIGHBOURS, NEAR_FACTOR = 3, 1.5
# the winner's misfit (median over those neighbours, mm + share of the distance) at most,
# and the loser's at least twice it plus LOSER_MM
FIT_MM, FIT_REL = 5.0, 0.03
LOSER_MM = 10.0
# a marker disputed in fewer frames, or in less than MIN_SHARE of those both runs label
# it in, is left to the consensus: an exchange kept from the start is the failure; a
# brief one is tracking's, and the reference's distances judge it less surely
MIN_FRAMES, MIN_SHARE = 10, 0.5


def settled(
    agreed: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    seq: PointCloudSequence,
    reference: np.ndarray,
    mm: float,
) -> np.ndarray:
    """``agreed`` (F, M: the point index in its frame, -1 where the runs disagree) with
    the labels the two runs ``first`` and ``second`` (F, M) exchange settled.

    A marker whose labels the runs exchange in :data:`MIN_FRAMES` frames or more, and in
    :data:`MIN_SHARE` of those both label it in, is given one run's points where,
    typically (the median over those frames), that run's point fits the reference (M, 3)
    distances to the marker's agreed neighbours and the other run's clearly does not
    (:data:`FIT_MM`, :data:`FIT_REL`, :data:`LOSER_MM`; ``mm`` data units per mm), and
    the marker that run gives the other's point does not prefer the other run; then in
    the frames its point fits. A point already labeled in its frame is not taken twice.

    Parameters
    ----------
    agreed, first, second : (F, M) ndarray of int64
        Point index in its frame (-1 for none): the consensus and the two runs.
    seq : PointCloudSequence
        The points.
    reference : (M, 3) ndarray
        Reference pose, NaN where none.
    mm : float
        Data units per mm.

    Returns
    -------
    (F, M) ndarray of int64
        ``agreed`` with the settled labels added.
    """
    dist = pairwise_distances(reference)
    np.fill_diagonal(dist, np.inf)
    disputed = (agreed < 0) & _exchanged(first, second)
    runs = (first, second)
    judged = {}  # marker -> (frames, per-run misfits, per-run typical misfit, tolerance)
    both = ((first >= 0) & (second >= 0)).sum(axis=0)
    lasting = disputed.sum(axis=0) >= MIN_SHARE * both
    for m in np.flatnonzero(disputed.sum(axis=0) >= MIN_FRAMES):
        near = _neighbours(dist[m])
        if near.size == 0:
            continue
        frames = np.flatnonzero(disputed[:, m])
        misfit = [_misfit(run, m, near, frames, agreed, seq, dist[m, near]) for run in runs]
        tol = (FIT_MM + FIT_REL * float(np.median(dist[m, near]) / mm)) * mm
        judged[m] = (frames, misfit, [_median(x) for x in misfit], tol)
    out = agreed.copy()
    for m, (frames, misfit, typical, tol) in judged.items():
        for won in (0, 1) if lasting[m] else ():
            lost = 1 - won
            if typical[won] > tol or typical[lost] < 2 * typical[won] + LOSER_MM * mm:
                continue
            # the marker the winner gives the loser's point must not prefer the loser: a
            # pair exchanged in both runs' agreed labels fits its own distance either way
            partner = _partner(runs[won], runs[lost], m, frames)
            if partner in judged and judged[partner][2][won] > judged[partner][2][lost]:
                continue
            _take(out, runs[won], m, frames[misfit[won] <= tol])
    return out


def _partner(won: np.ndarray, lost: np.ndarray, m: int, frames: np.ndarray) -> int:
    """The marker ``won`` most often gives the point ``lost`` gives marker ``m``."""
    held = [np.flatnonzero(won[f] == lost[f, m]) for f in frames]
    found = np.concatenate([h[:1] for h in held]) if held else np.zeros(0, dtype=np.int64)
    return int(np.bincount(found).argmax()) if found.size else -1


def _exchanged(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(F, M) True where the runs give marker m different points and each run gives the
    other's point to another of its markers (a permutation of labels, not a ghost or a
    point one run left out)."""
    both = (first >= 0) & (second >= 0) & (first != second)
    out = np.zeros_like(both)
    for f in np.flatnonzero(both.any(axis=1)):
        m = np.flatnonzero(both[f])
        out[f, m] = np.isin(second[f, m], first[f]) & np.isin(first[f, m], second[f])
    return out


def _median(values: np.ndarray) -> float:
    ok = values[np.isfinite(values)]
    return float(np.median(ok)) if ok.size else np.inf


def _neighbours(dist_m: np.ndarray) -> np.ndarray:
    """The nearest markers with a reference position (:data:`NEIGHBOURS`,
    :data:`NEAR_FACTOR`)."""
    finite = np.flatnonzero(np.isfinite(dist_m))
    near = finite[np.argsort(dist_m[finite])[:NEIGHBOURS]]
    return near[dist_m[near] <= NEAR_FACTOR * dist_m[near[:1]].min(initial=np.inf)]


def _misfit(
    run: np.ndarray,
    m: int,
    near: np.ndarray,
    frames: np.ndarray,
    agreed: np.ndarray,
    seq: PointCloudSequence,
    ref_dist: np.ndarray,
) -> np.ndarray:
    """(len(frames),) median over ``near`` of | |p_m - p_k| - ref_mk | for ``run``'s
    point of marker ``m`` against the agreed points of its neighbours; NaN where the run
    has no point for ``m`` or no neighbour is agreed."""
    out = np.full(frames.size, np.nan)
    off = seq.offsets
    here = run[frames, m]
    mates = agreed[frames][:, near]
    for i in np.flatnonzero(here >= 0):
        ok = mates[i] >= 0
        if not ok.any():
            continue
        f = frames[i]
        p = seq.points[off[f] + here[i]]
        q = seq.points[off[f] + mates[i, ok]]
        out[i] = np.median(np.abs(np.linalg.norm(q - p, axis=1) - ref_dist[ok]))
    return out


def _take(out: np.ndarray, run: np.ndarray, m: int, frames: np.ndarray) -> None:
    """Give marker ``m`` ``run``'s point in ``frames`` where no marker holds it yet."""
    for f in frames:
        p = run[f, m]
        if p >= 0 and out[f, m] < 0 and not (out[f] == p).any():
            out[f, m] = p
