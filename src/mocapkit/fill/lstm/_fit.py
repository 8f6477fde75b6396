"""Placing a missing marker by fitting the network's predicted neighbourhood onto the
observed one (beyond the seed; used by :class:`~mocapkit.fill.lstm._features.Featurizer`
for models whose config asks for it)."""

from __future__ import annotations

import numpy as np

from mocapkit.fill.lstm._skeleton import BoneTree


def gap_runs(flags: np.ndarray) -> np.ndarray:
    """(R, 2) ``[start, stop)`` of the runs of True in (N,) ``flags``."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)], axis=1)


def neighbourhood(tree: BoneTree, k: int, radius: int) -> list[tuple[int, int, bool]]:
    """Markers within ``radius`` bones of ``k``, outward from it: ``(marker, reached
    from, down)``, ``down`` when the marker is a child of the one it is reached from."""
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


def neighbourhood_fit(k: int, F1: np.ndarray, lengths: np.ndarray, Y: np.ndarray,
                    observed: np.ndarray, tree: BoneTree, radius: int,
                    floor: float = 10.0, rows: np.ndarray | None = None,
                    allowed: np.ndarray | None = None) -> np.ndarray:
    """(R, 3) marker ``k`` at frames ``rows`` (all when omitted) placed by fitting the
    predicted neighbourhood to the observed one, NaN where fewer than 3 neighbours are
    seen (and ``allowed``, an (R, S) mask over the neighbours of
    :func:`neighbourhood`, when given).

    The predicted local pose (the network's bone directions at the subject's lengths,
    chained outward from ``k`` over ``radius`` bones) is moved rigidly onto the neighbours
    seen in each frame (weighted Kabsch) and carries ``k`` with it.  A neighbour weighs
    ``1 / (sd^2 + floor^2)``, ``sd`` the spread (mm) of its observed distance to ``k``:
    markers on ``k``'s own segment, whose predicted offsets the fit can trust, count most.
    Beyond the seed: on the CMU test parts it cuts the error of 100-250-frame gaps by a
    third to a half against placing ``k`` from its parent and children alone.
    """
    reach = neighbourhood(tree, k, radius)
    rows = np.arange(len(Y)) if rows is None else np.asarray(rows)
    out = np.full((len(rows), 3), np.nan)
    if len(reach) < 3:
        return out
    near = [j for j, _, _ in reach]
    # weights: how rigidly each neighbour moved with k where both were seen (over the
    # trial, at most ~2000 evenly spread frames: a statistic, not worth a long trial's time)
    every = slice(None, None, max(1, len(Y) // 2000))
    both = observed[every][:, near] & observed[every][:, [k]]
    diff = np.where(both[..., None], Y[every][:, near] - Y[every][:, [k]], 0.0)
    dist = np.sqrt(np.einsum("nsi,nsi->ns", diff, diff))
    count = both.sum(axis=0)
    mean = dist.sum(axis=0) / np.maximum(count, 1)
    sd = np.sqrt(np.maximum((dist ** 2).sum(axis=0) / np.maximum(count, 1) - mean ** 2, 0))
    sd[count < 2] = np.inf   # a neighbour never seen with k weighs 0
    seen = observed[rows][:, near] & (True if allowed is None else allowed)
    w = seen / (sd ** 2 + max(floor, 1e-6) ** 2)                         # (R, S)
    F1r = F1[rows]
    P = {k: np.zeros((len(rows), 3))}
    for j, via, down in reach:  # bone j hangs from its parent; parent = child - bone
        P[j] = P[via] + F1r[:, j] * lengths[j] if down else P[via] - F1r[:, via] * lengths[via]
    Pn = np.stack([P[j] for j in near], axis=1)             # (R, S, 3)
    ok = ((w > 0).sum(axis=1) >= 3) & np.isfinite(Pn).all(axis=(1, 2))
    if not ok.any():
        return out
    Pk, Pn, Yn, w = P[k][ok], Pn[ok], np.nan_to_num(Y[rows[ok]][:, near]), w[ok]
    cnt = w.sum(axis=1)[:, None]
    cp = (w[..., None] * Pn).sum(axis=1) / cnt
    cy = (w[..., None] * Yn).sum(axis=1) / cnt
    # H = sum_s w_s (p_s - cp)(y_s - cy)^T;  R = V diag(1, 1, det(V U^T)) U^T
    H = np.swapaxes(w[..., None] * (Pn - cp[:, None]), 1, 2) @ (Yn - cy[:, None])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    D = np.zeros((len(H), 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.sign(np.linalg.det(V @ Ut))
    R = V @ D @ Ut
    out[ok] = (R @ (Pk - cp)[..., None])[..., 0] + cy
    return out


def onto_bones(x: np.ndarray, ends: list[tuple[np.ndarray, float]],
                iterations: int, tol: float = 1e-4) -> np.ndarray:
    """(N, 3) positions moved towards distance ``L`` from each end ``(a, L)`` (an (N, 3)
    position, NaN in frames it is unknown): each round averages the projections
    ``a + L (x - a) / |x - a|`` of ``x`` onto the spheres of the ends seen in the frame
    (alternating projections), at most ``iterations`` rounds, fewer once no point moves
    by ``tol`` (the unit of ``x``); a frame with no end seen is kept."""
    if not ends or iterations < 1:
        return x
    A = np.stack([a for a, _ in ends])                       # (E, N, 3)
    L = np.array([length for _, length in ends])[:, None, None]
    go = np.isfinite(x).all(axis=1) & np.isfinite(A).all(axis=2).any(axis=0)
    A, xs = A[:, go], x[go]
    seen = np.isfinite(A).all(axis=2, keepdims=True)        # (E, n, 1)
    A = np.where(seen, A, 0.0)
    count = seen.sum(axis=0)
    for _ in range(iterations):
        v = xs - A
        r = np.sqrt(np.einsum("eni,eni->en", v, v))[..., None]
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where(seen & (r > 0), v * (L / r - 1.0), 0.0)  # onto each sphere
        step = step.sum(axis=0) / count       # to the mean of the ends' projections
        xs = xs + step
        if np.abs(step).max(initial=0.0) < tol:  # converged (one end: at once)
            break
    out = x.copy()
    out[go] = xs
    return out
