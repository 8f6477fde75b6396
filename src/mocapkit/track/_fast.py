"""The test of the common tracking frame (:meth:`Labeler._push_tracked`): every marker
nearest to its own point, and of the frame with some markers lost
(:meth:`Labeler._nearest_tracked`). ``mocapkit._core.track_step`` and ``nearest_step`` run
them in C++ when the extension is built; :func:`track_step` and :func:`nearest_step` here
are their NumPy references, with the same arguments and results.
"""

from __future__ import annotations

from functools import partial

import numpy as np
from scipy.spatial.distance import cdist

from mocapkit._backend import core
from mocapkit.track._assign import mahalanobis2


def link_lengths(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(L,) distances between points ``a`` and ``b`` (L,) (point indices; NaN where either
    is -1), summed as the C++ steps sum them (NumPy's einsum order)."""
    if len(points) == 0:
        return np.full(len(a), np.nan)
    # all links at once (a -1 end indexes some point: masked after)
    vec = points[a]
    vec -= points[b]
    d = np.sqrt(np.einsum("ld,ld->l", vec, vec))
    d[(a < 0) | (b < 0)] = np.nan
    return d


def out_of_range(
    d: np.ndarray, mid: np.ndarray, half: np.ndarray, prev_len: np.ndarray, step: np.ndarray
) -> np.ndarray:
    """(L,) bool: lengths ``d`` out of their range (``|d - mid| > half``) or changed by more
    than ``step`` since ``prev_len`` (a NaN length or previous length compares False)."""
    return (np.abs(d - mid) > half) | (np.abs(d - prev_len) > step)


def cap_costs(cost: np.ndarray, S: np.ndarray, cap2: np.ndarray) -> None:
    """Close, in place, the (K, N) Mahalanobis ``cost`` of each row beyond its squared
    reach ``cap2`` (K,) (``+inf``: none): ``c S > reach^2`` is ``|z - p|^2 > reach^2``."""
    cost[cost * S[:, None] > cap2[:, None]] = np.inf


def track_step(
    gate: float,
    link_a: np.ndarray,
    link_b: np.ndarray,
    mid: np.ndarray,
    half: np.ndarray,
    step: np.ndarray,
    pred: np.ndarray,
    S: np.ndarray,
    points: np.ndarray,
    prev_len: np.ndarray,
    best: np.ndarray,
    labels: np.ndarray,
    z: np.ndarray,
    d: np.ndarray,
) -> bool:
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
    d[:] = link_lengths(z, link_a, link_b)
    return not out_of_range(d, mid, half, prev_len, step).any()


def nearest_step(
    gate: float,
    link_a: np.ndarray,
    link_b: np.ndarray,
    mid: np.ndarray,
    half: np.ndarray,
    step: np.ndarray,
    pred: np.ndarray,
    S: np.ndarray,
    act: np.ndarray,
    cap2: np.ndarray,
    points: np.ndarray,
    prev_len: np.ndarray,
    assigned: np.ndarray,
    d: np.ndarray,
    taken: np.ndarray,
) -> bool:
    """Whether the nearest points of the tracked markers ``act`` are their assignment,
    written into the outputs (the lost markers are looked for afterwards).

    Parameters
    ----------
    gate, link_a, link_b, mid, half, step, pred, S, points, prev_len
        As in :func:`track_step` (``pred`` and ``S`` of every slot).
    act : (K,) ndarray of int64
        The tracked markers.
    cap2 : (K,) ndarray
        Squared reach of each (``+inf``: none): a point farther from a coasting marker's
        prediction is not its own (see :meth:`Labeler._cap_coasting`).
    assigned : (T,) ndarray of int64
        Out: the point of every slot, -1 for none (the slots not in ``act``).
    d : (L,) ndarray
        Out: the link lengths, NaN where an end has no point.
    taken : (N,) ndarray of int64
        Scratch.

    Returns
    -------
    bool
        Every marker of ``act`` inside its gate on its nearest point under the Mahalanobis
        cost ``c = d^2 / S`` (infinite where ``c S > cap2``), no two on one point and every
        link with both ends assigned in range. When ``False`` the outputs are partly
        written, not to be used.
    """
    if len(points) < act.size:
        return False
    cost = mahalanobis2(pred[act], S[act], points)
    cap_costs(cost, S[act], cap2)
    near = cost.argmin(axis=1)
    if not (cost[np.arange(act.size), near] < gate).all():
        return False
    if np.bincount(near, minlength=len(points)).max(initial=0) > 1:
        return False
    assigned.fill(-1)
    assigned[act] = near
    d[:] = link_lengths(points, assigned[link_a], assigned[link_b])
    return not out_of_range(d, mid, half, prev_len, step).any()


def bound_step(
    gate: float,
    link_a: np.ndarray,
    link_b: np.ndarray,
    mid: np.ndarray,
    half: np.ndarray,
    step: np.ndarray,
    name: str = "track_step",
):
    """:func:`track_step` (or :func:`nearest_step`, by ``name``), or its C++ version when
    the extension is built, with a labeler's constants bound: called with ``pred, S,
    points, prev_len, best, labels, z, d`` (``pred, S, act, cap2, points, prev_len,
    assigned, d, taken``)."""
    ext = core()
    fn = _REFERENCE[name] if ext is None else getattr(ext, name)
    # contiguous int64 and float64 once, so that the C++ call converts nothing
    ints = [np.ascontiguousarray(a, dtype=np.int64) for a in (link_a, link_b)]
    reals = [np.ascontiguousarray(a, dtype=np.float64) for a in (mid, half, step)]
    return partial(fn, float(gate), *ints, *reals)


_REFERENCE = {"track_step": track_step, "nearest_step": nearest_step}
