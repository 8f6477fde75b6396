"""Finding a marker set in one frame from its reference pose: point-set registration
(Coherent Point Drift, Myronenko & Song 2010) from a few starting orientations, then a
one-to-one assignment of template markers to points.

Used when the template's link ranges come from another body, pose or session (a static
trial, a system template file, another subject): registration needs no link to be in
range, only a pose that the frame's pose can be bent into smoothly.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from mocapkit._geometry import kabsch_svd

OUTLIER_WEIGHT = 0.2  # CPD's w: share of the frame's points taken for ghosts or others
RIGID_ITERATIONS = 40
SCOUT_ITERATIONS = 8  # iterations that rank the starting orientations
KEEP_STARTS = 3  # starting orientations run to the end
CONVERGED = 1e-3  # relative change of CPD's variance that ends the iterations
NONRIGID_ITERATIONS = 40
HEADINGS = 8  # starting turns about each axis (45 degrees apart)
SMOOTH_WIDTH = 0.6  # CPD's beta, as a multiple of the pose's RMS radius
SMOOTHNESS = 2.0  # CPD's lambda


def rotations(headings: int = HEADINGS) -> np.ndarray:
    """(K, 3, 3) starting orientations: ``headings`` turns about each lab axis.

    The reference pose and the frame usually share the lab's vertical, so a turn about it
    is the likely difference; the turns about the other axes cover files whose vertical
    is another axis.
    """
    out = [np.eye(3)]
    for axis in range(3):
        for k in range(1, headings):
            a = 2 * np.pi * k / headings
            c, s = np.cos(a), np.sin(a)
            i, j = [(1, 2), (2, 0), (0, 1)][axis]
            r = np.eye(3)
            r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
            out.append(r)
    return np.array(out)


def up_axis(pose: np.ndarray) -> int:
    """The lab axis along which a pose (M, 3) extends most: a standing body's vertical."""
    ok = np.isfinite(pose).all(axis=1)
    return int(np.argmax(np.ptp(pose[ok], axis=0))) if ok.sum() > 1 else 2


def headings(axis: int, count: int = HEADINGS) -> np.ndarray:
    """(count, 3, 3) turns about one lab axis, evenly spaced."""
    out = []
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    for k in range(count):
        a = 2 * np.pi * k / count
        r = np.eye(3)
        r[i, i], r[i, j], r[j, i], r[j, j] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
        out.append(r)
    return np.array(out)


def consistent(
    idx: np.ndarray,
    points: np.ndarray,
    reference: np.ndarray,
    neighbours: np.ndarray,
    tol_mm: float,
    tol_rel: float,
    need: int = 2,
) -> np.ndarray:
    """(M,) bool: markers whose assigned point keeps its distance to at least ``need`` of
    its assigned reference neighbours (M, K) within ``tol_mm + tol_rel * d``: a marker
    on a segment keeps its distances to the segment's other markers in every pose, a
    wrong assignment almost never keeps two."""
    M = len(idx)
    nb = np.where(neighbours >= 0, neighbours, 0)
    have = (neighbours >= 0) & (idx[nb] >= 0) & (idx >= 0)[:, None]
    p = np.where((idx >= 0)[:, None], points[np.maximum(idx, 0)], np.nan)
    d_now = np.linalg.norm(p[:, None, :] - p[nb], axis=2)
    d_ref = np.linalg.norm(reference[:, None, :] - reference[nb], axis=2)
    ok = have & (np.abs(d_now - d_ref) <= tol_mm + tol_rel * d_ref)
    return (ok.sum(axis=1) >= min(need, neighbours.shape[1])) & (idx >= 0) & (M > 1)


def _posterior(x: np.ndarray, y: np.ndarray, sigma2: float, w: float) -> np.ndarray:
    """(M, N) CPD E-step: probability that point n is template marker m's."""
    d2 = ((y[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
    p = np.exp(-d2 / (2.0 * sigma2))
    M, N = y.shape[0], x.shape[0]
    c = (2.0 * np.pi * sigma2) ** 1.5 * w / (1.0 - w) * M / N
    return p / (p.sum(axis=0, keepdims=True) + c)


def _initial_sigma2(x: np.ndarray, y: np.ndarray) -> float:
    return float(((y[:, None, :] - x[None, :, :]) ** 2).sum() / (3 * len(x) * len(y)))


def rigid_cpd(
    x: np.ndarray,
    y: np.ndarray,
    *,
    iterations: int = RIGID_ITERATIONS,
    w: float = OUTLIER_WEIGHT,
    scale: bool = False,
) -> tuple[np.ndarray, float]:
    """Rigid CPD: ``y`` (M, 3) moved onto the point cloud ``x`` (N, 3), scaled too if
    ``scale`` (a template in the frame's units has the subject's size, or near it).

    Returns the moved ``y`` and the final variance ``sigma2``.
    """
    sigma2 = _initial_sigma2(x, y)
    t = y
    for _ in range(iterations):
        p = _posterior(x, t, sigma2, w)
        n_p = p.sum()
        if n_p < 1e-9:
            break
        mu_x = p.sum(axis=0) @ x / n_p
        mu_y = p.sum(axis=1) @ y / n_p
        xh, yh = x - mu_x, y - mu_y
        a = xh.T @ p.T @ yh  # A = X^T P^T Y (centred)
        r = kabsch_svd(a.T)  # the weighted Kabsch rotation of y onto x (CPD's R = U C V^T)
        yy = (p.sum(axis=1) * (yh**2).sum(axis=1)).sum()
        s = np.trace(a.T @ r) / max(yy, 1e-12) if scale else 1.0
        t = s * yh @ r.T + mu_x
        xx = (p.sum(axis=0) * (xh**2).sum(axis=1)).sum()
        # sigma^2 = (tr(X^T d(P^T 1) X) - 2 s tr(A^T R) + s^2 tr(Y^T d(P1) Y)) / (Np D)
        new = max((xx - 2 * s * np.trace(a.T @ r) + s * s * yy) / (3 * n_p), 1e-10)
        if abs(sigma2 - new) <= CONVERGED * sigma2:
            sigma2 = new
            break
        sigma2 = new
    return t, sigma2


def nonrigid_cpd(
    x: np.ndarray,
    y: np.ndarray,
    sigma2: float,
    *,
    iterations: int = NONRIGID_ITERATIONS,
    w: float = OUTLIER_WEIGHT,
    beta: float | None = None,
    lam: float | None = None,
) -> np.ndarray:
    """Non-rigid CPD: ``y`` (M, 3) bent smoothly onto ``x`` (N, 3), from ``sigma2``."""
    radius = np.sqrt(((y - y.mean(axis=0)) ** 2).sum(axis=1).mean())
    beta = SMOOTH_WIDTH * radius if beta is None else beta
    lam = SMOOTHNESS if lam is None else lam
    g = np.exp(-((y[:, None] - y[None]) ** 2).sum(axis=2) / (2.0 * beta**2))
    t = y
    for _ in range(iterations):
        p = _posterior(x, t, sigma2, w)
        p1 = p.sum(axis=1)
        n_p = p1.sum()
        if n_p < 1e-9:
            break
        # (G + lambda sigma^2 d(P1)^-1) W = d(P1)^-1 P X - Y
        inv = 1.0 / np.maximum(p1, 1e-12)
        lhs = g + lam * sigma2 * np.diag(inv)
        rhs = inv[:, None] * (p @ x) - y
        wts = np.linalg.solve(lhs, rhs)
        t = y + g @ wts
        pt1 = p.sum(axis=0)
        sigma2 = max(
            (
                (pt1 * (x**2).sum(axis=1)).sum()
                - 2 * ((p @ x) * t).sum()
                + (p1 * (t**2).sum(axis=1)).sum()
            )
            / (3 * n_p),
            1e-10,
        )
    return t


def assign_nearest(moved: np.ndarray, points: np.ndarray, gate: float) -> np.ndarray:
    """(M,) point index of each moved template marker, one-to-one, -1 beyond ``gate``."""
    out = np.full(len(moved), -1, dtype=np.int64)
    if len(points) == 0 or len(moved) == 0:
        return out
    d = np.linalg.norm(moved[:, None] - points[None], axis=2)
    cost = np.where(d <= gate, d, gate * 1e3)
    rows, cols = linear_sum_assignment(cost)
    ok = d[rows, cols] <= gate
    out[rows[ok]] = cols[ok]
    return out


def register(
    points: np.ndarray, reference: np.ndarray, gate: float, *, starts: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Find the reference pose's markers among a frame's points.

    Parameters
    ----------
    points : (N, 3) ndarray
        One frame, no NaN.
    reference : (M, 3) ndarray
        The template's markers in some pose (no NaN).
    gate : float
        Largest distance between a bent template marker and the point it takes.
    starts : (K, 3, 3) ndarray, optional
        Starting orientations (default :func:`rotations`).

    Returns
    -------
    indices : (M,) ndarray of int64
        Point of each marker, -1 where none is close enough.
    residual : float
        RMS distance of the assigned markers to their bent positions (inf if none).
    """
    starts = rotations() if starts is None else starts
    # CPD's outlier term compares densities: it wants coordinates of unit size
    ref = reference - reference.mean(axis=0)
    size = max(float(np.sqrt((ref**2).sum(axis=1).mean())), 1e-12)
    centre = points.mean(axis=0)
    x, ref, gate = (points - centre) / size, ref / size, gate / size
    idx, res = _register_unit(x, ref, gate, starts)
    return idx, res * size


def _register_unit(
    points: np.ndarray, ref: np.ndarray, gate: float, starts: np.ndarray
) -> tuple[np.ndarray, float]:
    best = (-1, np.inf, None)
    centre = np.zeros(3)
    # every start briefly, the most promising ones to the end
    trials = []
    for r in starts:
        moved, sigma2 = rigid_cpd(points, ref @ r.T + centre, iterations=SCOUT_ITERATIONS)
        trials.append((sigma2, r))
    trials.sort(key=lambda t: t[0])
    for _, r in trials[:KEEP_STARTS]:
        moved, sigma2 = rigid_cpd(points, ref @ r.T + centre)
        idx = assign_nearest(moved, points, 2 * gate)
        n = int((idx >= 0).sum())
        res = _residual(moved, points, idx)
        if (n, -res) > (best[0], -best[1]):
            best = (n, res, (moved, sigma2))
    if best[2] is None:
        return np.full(len(ref), -1, dtype=np.int64), np.inf
    moved, sigma2 = best[2]
    bent = nonrigid_cpd(points, moved, sigma2)
    idx = assign_nearest(bent, points, gate)
    return idx, _residual(bent, points, idx)


def _residual(moved: np.ndarray, points: np.ndarray, idx: np.ndarray) -> float:
    ok = idx >= 0
    if not ok.any():
        return np.inf
    return float(np.sqrt(((moved[ok] - points[idx[ok]]) ** 2).sum(axis=1).mean()))
