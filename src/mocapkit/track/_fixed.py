"""Markers fixed in the lab: a starting block's, a force plate's, a calibration object's.

A static trial holds them where the motion does: the lab's frame is the same in every
trial of a session. The subject's markers are registered to the motion by the body's
pose, which carries the fixed ones elsewhere, and their labels then go to whatever point
is there. A marker whose static position holds a point in nearly every frame of the
motion is such a marker: it is labeled there, and nowhere else. On SprintCalib ->
SprintMotion (bench_label_transfer (a)), the four starting-block markers were labeled on
the runner's points.
"""

from __future__ import annotations

import numpy as np

FIXED_MM = 10.0  # a point this near the marker's static position is that marker
FIXED_SHARE = 0.8  # of the frames that must hold one, for the marker to be fixed


def _nearest(points: np.ndarray, offsets: np.ndarray, at: np.ndarray) -> tuple:
    """(F,) nearest point of each frame to ``at`` (3,) and its distance (inf if none)."""
    d = np.linalg.norm(points - at, axis=1)
    F = len(offsets) - 1
    best = np.full(F, -1, dtype=np.int64)
    dist = np.full(F, np.inf)
    counts = np.diff(offsets)
    has = counts > 0
    if not has.any():
        return best, dist
    lo = offsets[:-1][has]
    mins = np.minimum.reduceat(d, lo)
    dist[has] = mins
    # the first point of each frame at the minimum
    frame_of = np.repeat(np.arange(F), counts)
    hit = np.flatnonzero(d == dist[frame_of])
    first = np.unique(frame_of[hit], return_index=True)
    best[first[0]] = hit[first[1]]
    return best, dist


def fixed_markers(
    points: np.ndarray, offsets: np.ndarray, reference: np.ndarray, mm: float = 1.0
) -> dict[int, np.ndarray]:
    """The markers fixed in the lab, each with (F,) its point in every frame (-1 where
    none is at its reference position).

    Parameters
    ----------
    points : (N, 3) ndarray
        Every frame's points, frame after frame.
    offsets : (F + 1,) ndarray of int64
        Where each frame's points start in ``points``.
    reference : (M, 3) ndarray
        Reference pose in the lab's frame (a static trial of the session), NaN where none.
    mm : float
        Data units per mm.
    """
    out = {}
    for m in np.flatnonzero(np.isfinite(reference).all(axis=1)):
        best, dist = _nearest(points, offsets, reference[m])
        near = dist <= FIXED_MM * mm
        if near.mean() >= FIXED_SHARE:
            out[int(m)] = np.where(near, best, -1)
    return out


def label_fixed_markers(assigned: np.ndarray, fixed: dict[int, np.ndarray]) -> np.ndarray:
    """A copy of ``assigned`` (F, M: the point of each marker in each frame, -1 where
    none) with each lab-fixed marker of :func:`fixed_markers` on its point, and nowhere
    else."""
    out = assigned.copy()
    for m, at in fixed.items():
        frames = np.flatnonzero(at >= 0)
        rows, cols = np.nonzero(out[frames] == at[frames, None])  # the point's other label
        out[frames[rows], cols] = -1
        out[:, m] = at
    return out
