"""Placing a missing marker by fitting the network's predicted neighbourhood onto the
observed one (beyond the seed; used by :class:`~mocapkit.fill.lstm._features.Featurizer`
for models whose config asks for it)."""

from __future__ import annotations

import numpy as np

from mocapkit import _backend
from mocapkit._geometry import (  # noqa: F401  (re-exported: the shared fits)
    POLAR_ITERATIONS,
    POLAR_TOL,
    kabsch_rotations,
    rigid_fits,
    rigid_fits_numpy,
)
from mocapkit.fill.lstm._skeleton import BoneTree


def gap_runs(flags: np.ndarray) -> np.ndarray:
    """(R, 2) ``[start, stop)`` of the runs of True in (N,) ``flags``."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)], axis=1)


def neighbourhood(tree: BoneTree, k: int, radius: int) -> list[tuple[int, int, bool]]:
    """Markers within ``radius`` bones of ``k``, outward from it: ``(marker, reached
    from, down)``, ``down`` when the marker is a child of the one it is reached from
    (walked once per tree, marker and radius: do not modify the list)."""
    key = (int(k), int(radius))
    if key not in tree._walks:
        tree._walks[key] = _walk(tree, k, radius)
    return tree._walks[key]


def _walk(tree: BoneTree, k: int, radius: int) -> list[tuple[int, int, bool]]:
    seen, frontier, out = {k}, [k], []
    for _ in range(radius):
        nxt = []
        for j in frontier:
            steps = [(c, True) for c in tree.children(j)]
            if tree.parent[j] >= 0:
                steps.append((int(tree.parent[j]), False))
            for n, down in steps:
                if n not in seen:
                    seen.add(n)
                    nxt.append(n)
                    out.append((n, j, down))
        frontier = nxt
    return out


def distance_spread(k: int, near: list[int], Y: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(S,) standard deviation (mm) of the distance from ``k`` to each of ``near`` over
    the frames both are seen (inf where under 2): how rigidly they move together
    (``mocapkit._core.distance_spread``, or its reference :func:`distance_spread_numpy`)."""
    core = _backend.core()
    if core is None:
        return distance_spread_numpy(k, near, Y, observed)
    sd = np.empty(len(near))
    core.distance_spread(
        np.ascontiguousarray(Y, dtype=np.float64),
        np.ascontiguousarray(observed, dtype=bool),
        int(k),
        np.asarray(near, dtype=np.int64),
        _spread_step(len(Y)),
        sd,
    )
    return sd


def _spread_step(n: int) -> int:
    # over at most ~1000 evenly spread frames: a statistic, not worth a long trial's time
    return max(1, n // 1000)


def distance_spread_numpy(
    k: int, near: list[int], Y: np.ndarray, observed: np.ndarray
) -> np.ndarray:
    """The NumPy reference of :func:`distance_spread`."""
    every = slice(None, None, _spread_step(len(Y)))
    both = observed[every][:, near] & observed[every][:, [k]]
    diff = np.where(both[..., None], Y[every][:, near] - Y[every][:, [k]], 0.0)
    dist = np.sqrt(np.einsum("nsi,nsi->ns", diff, diff))
    count = both.sum(axis=0)
    mean = dist.sum(axis=0) / np.maximum(count, 1)
    sd = np.sqrt(np.maximum((dist**2).sum(axis=0) / np.maximum(count, 1) - mean**2, 0))
    sd[count < 2] = np.inf  # a neighbour never seen with k weighs 0
    return sd


def predicted_pose(
    k: int, F1: np.ndarray, lengths: np.ndarray, tree: BoneTree, near: list[int], rows: np.ndarray
) -> np.ndarray:
    """(R, S, 3) offsets from ``k`` of the markers ``near`` at frames ``rows``: the
    (N, M, 3) unit bone directions ``F1`` at ``lengths``, chained outward from ``k``."""
    F1r = F1[rows]
    P = {k: np.zeros((len(rows), 3))}
    todo = set(near) - {k}
    for j, via, down in neighbourhood(tree, k, tree.n_markers):
        if not todo:
            break
        # bone j hangs from its parent; parent = child - bone
        P[j] = P[via] + F1r[:, j] * lengths[j] if down else P[via] - F1r[:, via] * lengths[via]
        todo.discard(j)
    return np.stack([P[j] for j in near], axis=1)


def neighbourhood_fit(
    k: int,
    F1: np.ndarray,
    lengths: np.ndarray,
    Y: np.ndarray,
    observed: np.ndarray,
    tree: BoneTree,
    near: list[int],
    floor: float | np.ndarray = 10.0,
    rows: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
    pose: np.ndarray | None = None,
    residual: bool = False,
    spread: np.ndarray | None = None,
):
    """(R, 3) marker ``k`` at frames ``rows`` (all when omitted) placed by fitting the
    predicted neighbourhood to the observed one, NaN where fewer than 3 neighbours are
    seen (and ``allowed``, an (R, S) mask over the neighbours ``near``, when given).

    The predicted local pose (the network's bone directions at the subject's lengths,
    chained outward from ``k`` to the markers ``near``, e.g. its :func:`neighbourhood`)
    is moved rigidly onto the neighbours seen in each frame (weighted Kabsch,
    :func:`rigid_fits`) and carries ``k`` with it.  A neighbour weighs
    ``1 / (sd^2 + floor^2)``, ``sd`` the spread (mm) of its observed distance to ``k``:
    markers on ``k``'s own segment, whose predicted offsets the fit can trust, count most.
    Beyond the seed: on the CMU test parts it cuts the error of 100-250-frame gaps by a
    third to a half against placing ``k`` from its parent and children alone.

    ``floor`` may be an (R,) array, one per row.  ``pose``, an (R, S, 3) array of the
    neighbours' offsets from ``k`` (NaN: not used), replaces the :func:`predicted_pose`
    (e.g. with the observed one at a gap's edge).  With ``residual`` also returns the
    (R,) weighted RMS distance (mm) of the fitted neighbours from the observed ones: how
    well the pose explains the frame.
    """
    rows = np.arange(len(Y)) if rows is None else np.asarray(rows)
    out = np.full((len(rows), 3), np.nan)
    if len(near) < 3:
        return out
    sd = distance_spread(k, near, Y, observed) if spread is None else spread
    seen = observed[rows[:, None], near] & (True if allowed is None else allowed)
    floor = np.maximum(np.broadcast_to(floor, rows.shape), 1e-6)[:, None]
    w = seen / (sd**2 + floor**2)  # (R, S)
    Pn = predicted_pose(k, F1, lengths, tree, near, rows) if pose is None else pose
    w = np.where(np.isfinite(Pn).all(axis=2), w, 0.0)
    ok = ((w > 0).sum(axis=1) >= 3) & (pose is not None or np.isfinite(Pn).all(axis=(1, 2)))
    res = np.full(len(rows), np.inf)
    if ok.any():
        Pn, w = np.nan_to_num(Pn[ok]), w[ok]
        Yn = np.nan_to_num(Y[rows[ok][:, None], near])
        out[ok], res[ok] = rigid_fits(Pn, Yn, w / w.sum(axis=1, keepdims=True))
    return (out, res) if residual else out


def onto_bones(
    x: np.ndarray, ends: list[tuple[np.ndarray, float]], iterations: int, tol: float = 1e-4
) -> np.ndarray:
    """:func:`onto_bones_numpy` by ``mocapkit._core.onto_bones`` where it is built."""
    core = _backend.core()
    if core is None or not ends or iterations < 1:
        return onto_bones_numpy(x, ends, iterations, tol)
    out = np.array(x, dtype=np.float64, order="C")
    A = np.ascontiguousarray(np.stack([a for a, _ in ends]), dtype=np.float64)
    core.onto_bones(
        out,
        A,
        np.array([length for _, length in ends], dtype=np.float64),
        int(iterations),
        float(tol),
    )
    return out


def onto_bones_numpy(
    x: np.ndarray, ends: list[tuple[np.ndarray, float]], iterations: int, tol: float = 1e-4
) -> np.ndarray:
    """(N, 3) positions moved towards distance ``L`` from each end ``(a, L)`` (an (N, 3)
    position, NaN in frames it is unknown): each round averages the projections
    ``a + L (x - a) / |x - a|`` of ``x`` onto the spheres of the ends seen in the frame
    (alternating projections), at most ``iterations`` rounds, fewer once no point moves
    by ``tol`` (the unit of ``x``); a frame with no end seen is kept."""
    if not ends or iterations < 1:
        return x
    A = np.stack([a for a, _ in ends])  # (E, N, 3)
    L = np.array([length for _, length in ends])[:, None, None]
    go = np.isfinite(x).all(axis=1) & np.isfinite(A).all(axis=2).any(axis=0)
    A, xs = A[:, go], x[go]
    seen = np.isfinite(A).all(axis=2)  # (E, n)
    A = np.where(seen[..., None], A, 0.0)
    w = seen / seen.sum(axis=0)  # an end's share of the mean (0 where unseen)
    wL = w * L[..., 0]
    for _ in range(iterations):
        v = xs - A
        r = np.maximum(np.sqrt(np.einsum("eni,eni->en", v, v)), 1e-12)  # (v = 0: no step)
        # step = mean over seen ends of  v (L / r - 1)  (onto each sphere)
        step = np.einsum("en,eni->ni", wL / r - w, v)
        xs = xs + step
        if np.abs(step).max(initial=0.0) < tol:  # converged (one end: at once)
            break
    out = x.copy()
    out[go] = xs
    return out
