"""The test of the common tracking frame (:meth:`Labeler._push_tracked`): every marker
nearest to its own point. ``mocapkit._core.track_step`` runs it in C++ when the extension
is built; :func:`track_step` here is its NumPy reference, with the same arguments and
results.
"""

from __future__ import annotations

from functools import partial

import numpy as np
from scipy.spatial.distance import cdist

from mocapkit._backend import core


def track_step(gate: float, link_a: np.ndarray, link_b: np.ndarray, mid: np.ndarray,
               half: np.ndarray, step: np.ndarray, pred: np.ndarray, S: np.ndarray,
               points: np.ndarray, prev_len: np.ndarray, best: np.ndarray,
               labels: np.ndarray, z: np.ndarray, d: np.ndarray) -> bool:
    """Whether the nearest points are the frame's assignment, written into the outputs.

    Parameters
    ----------
    gate : float
        Squared Mahalanobis gate of a track's own point.
    link_a, link_b : (L,) ndarray of int64
        The end slots of the links.
    mid, half, step : (L,) ndarray
        A link's length ``d`` must keep ``|d - mid| <= half`` (its range) and
        ``|d - prev_len| <= step`` (a NaN previous length passes).
    pred : (T, 3) ndarray
        Predicted position of every track.
    S : (T,) ndarray
        Innovation variance of every track, per axis.
    points : (N, 3) ndarray
        The frame's points.
    prev_len : (L,) ndarray
        Last measured length of every link (NaN: none).
    best : (T,) ndarray of int64
        Out: the point of each track.
    labels : (N,) ndarray of int64
        Out: the track of each point, -1 for none.
    z : (T, 3) ndarray
        Out: the point of each track, ``points[best]``.
    d : (L,) ndarray
        Out: the link lengths.

    Returns
    -------
    bool
        Every track inside its gate on its nearest point, no two on one point and every
        link in range. When ``False`` the outputs are partly written, not to be used.
    """
    # squared distances: scaling a marker's row by 1/S (Mahalanobis) moves no row
    # minimum, so the gate is applied to the nearest point only, as d^2 < gate S
    d2 = cdist(pred, points, "sqeuclidean")
    near = d2.argmin(axis=1)
    if not (d2[np.arange(len(pred)), near] < gate * S).all():
        return False
    labels.fill(-1)
    labels[near] = np.arange(len(pred))
    if np.count_nonzero(labels >= 0) < near.size:  # two markers on one point
        return False
    best[:] = near
    np.take(points, near, axis=0, out=z)
    vec = z[link_a]
    vec -= z[link_b]
    d[:] = np.sqrt(np.einsum("ld,ld->l", vec, vec))
    # lo <= d <= hi as |d - mid| <= half; a NaN previous length compares False
    return not ((np.abs(d - mid) > half).any() or (np.abs(d - prev_len) > step).any())


def bound_step(gate: float, link_a: np.ndarray, link_b: np.ndarray, mid: np.ndarray,
               half: np.ndarray, step: np.ndarray):
    """:func:`track_step`, or its C++ version when the extension is built, with a
    labeler's constants bound: called with ``pred, S, points, prev_len, best, labels, z,
    d``."""
    ext = core()
    fn = track_step if ext is None else ext.track_step
    # contiguous int64 and float64 once, so that the C++ call converts nothing
    ints = [np.ascontiguousarray(a, dtype=np.int64) for a in (link_a, link_b)]
    reals = [np.ascontiguousarray(a, dtype=np.float64) for a in (mid, half, step)]
    return partial(fn, float(gate), *ints, *reals)
