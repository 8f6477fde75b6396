"""Geometry shared by the layers: the one Kabsch (least-squares rotation) of mocapkit.

- :func:`rigid_align`: the rigid motion (rotation, translation) of one or a batch of
  point pairings, optionally weighted (identify's reference poses, fill's rigid and
  pattern fills, the tests);
- :func:`kabsch_svd`: the rotation (or the best reflection) of a cross-covariance by SVD,
  reflections fixed (the above, template symmetries, CPD's rigid step in track);
- :func:`rigid_fits` / :func:`kabsch_rotations`: batched weighted fits by the Newton
  iteration for the polar factor, with the C++ twin ``mocapkit._core.rigid_fits`` where it
  is built and the NumPy reference :func:`rigid_fits_numpy`; the rows the iteration cannot
  take go to :func:`kabsch_svd`.
"""

from __future__ import annotations

import numpy as np

from mocapkit import _backend


def rigid_fits(P: np.ndarray, Y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, 3) marker positions and (R,) weighted RMS residuals of R weighted Kabsch fits
    of offsets ``P`` (R, S, 3) onto neighbours ``Y`` (R, S, 3), weights ``w`` (R, S)
    summing to 1 per fit: ``mocapkit._core.rigid_fits``, or its reference
    :func:`rigid_fits_numpy` without the extension (and for the fits it leaves to the
    SVD)."""
    core = _backend.core()
    if core is None:
        return rigid_fits_numpy(P, Y, w)
    n = len(P)
    out, res, slow = np.empty((n, 3)), np.empty(n), np.zeros(n, dtype=bool)
    P, Y, w = (np.ascontiguousarray(a, dtype=np.float64) for a in (P, Y, w))
    core.rigid_fits(P, Y, w, POLAR_ITERATIONS, POLAR_TOL, out, res, slow)
    if slow.any():  # near planar or reflected: the SVD with the reflection fix
        out[slow], res[slow] = rigid_fits_numpy(P[slow], Y[slow], w[slow])
    return out, res


def rigid_fits_numpy(P: np.ndarray, Y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy reference of :func:`rigid_fits`."""
    # (batched matmuls, not einsum: 3-6x faster on these small last axes)
    cp = (w[:, None] @ P)[:, 0]  # cp = sum_s w_s p_s
    cy = (w[:, None] @ Y)[:, 0]
    Pc, Yc = P - cp[:, None], Y - cy[:, None]
    # H = sum_s w_s (p_s - cp)(y_s - cy)^T;  R = V diag(1, 1, det(V U^T)) U^T
    R = kabsch_rotations(np.swapaxes(w[..., None] * Pc, 1, 2) @ Yc)
    out = np.einsum("rij,rj->ri", R, -cp) + cy  # k itself sits at p = 0
    e = Pc @ np.swapaxes(R, 1, 2) - Yc  # e^2 = sum_s w_s |R (p_s - cp) - (y_s - cy)|^2
    return out, np.sqrt(np.einsum("rs,rsi,rsi->r", w, e, e))


def kabsch_svd(H: np.ndarray, sign: float | np.ndarray = 1.0) -> np.ndarray:
    """(..., 3, 3) orthogonal ``R`` with ``det R = sign`` maximising ``trace(R H)`` for
    (..., 3, 3) covariances ``H = sum_i p_i y_i^T`` of centred points (Kabsch by SVD:
    ``p -> R p`` maps the ``p`` onto the ``y``).

    Parameters
    ----------
    H : (..., 3, 3) ndarray
        Cross-covariances, source points first.
    sign : float or (...) ndarray, default 1.0
        ``1.0``: the best proper rotation (reflections fixed); ``-1.0``: the best
        reflection (an orthogonal matrix of determinant -1).

    Returns
    -------
    R : (..., 3, 3) ndarray
        ``V diag(1, 1, sign d) U^T`` with ``H = U S V^T`` and ``d = sign(det(V U^T))``
        (1 where that is 0).
    """
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    d = np.sign(np.linalg.det(V @ Ut))
    D = np.zeros(np.shape(H)[:-2] + (3, 3))
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d) * sign
    return V @ D @ Ut


def rigid_align(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation (no reflection, no scaling) with
    ``dst ~ R @ src + t``, batched over leading axes (Kabsch).

    Parameters
    ----------
    src, dst : (..., k, 3) ndarray
        Corresponding points (broadcast against each other); ``k >= 3`` and not collinear
        for a unique answer (otherwise one of the best rotations).
    weights : (..., k) ndarray, optional
        Non-negative weights of the pairs (normalised per fit), minimising
        ``sum_i w_i |R src_i + t - dst_i|^2``; uniform by default.

    Returns
    -------
    R : (..., 3, 3) ndarray
        Proper rotations (det +1), by :func:`kabsch_svd`.
    t : (..., 3) ndarray

    Examples
    --------
    >>> import numpy as np
    >>> src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    >>> turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    >>> R, t = rigid_align(src, src @ turn.T + [10, 0, 0])
    >>> bool(np.allclose(R, turn) and np.allclose(t, [10, 0, 0]))
    True
    """
    src, dst = np.broadcast_arrays(np.asarray(src, float), np.asarray(dst, float))
    if weights is None:
        cs, cd = src.mean(axis=-2), dst.mean(axis=-2)
        Sc = src - cs[..., None, :]
    else:
        w = np.broadcast_to(np.asarray(weights, float), src.shape[:-1])
        w = w / w.sum(axis=-1, keepdims=True)
        cs, cd = (w[..., None, :] @ src)[..., 0, :], (w[..., None, :] @ dst)[..., 0, :]
        Sc = w[..., None] * (src - cs[..., None, :])
    # H = sum_i w_i (s_i - cs)(d_i - cd)^T ;  R = V diag(1, 1, det(V U^T)) U^T
    R = kabsch_svd(np.swapaxes(Sc, -1, -2) @ (dst - cd[..., None, :]))
    return R, cd - (R @ cs[..., None])[..., 0]


_NEXT, _LAST = [1, 2, 0], [2, 0, 1]


def _cofactors(X: np.ndarray) -> np.ndarray:
    """(R, 3, 3) cofactor matrices, ``det(X) X^-T``, of (R, 3, 3) ``X`` (closed form)."""
    # C_ij = X_{i+1, j+1} X_{i+2, j+2} - X_{i+1, j+2} X_{i+2, j+1}  (indices mod 3)
    a, b = X[:, _NEXT], X[:, _LAST]
    return a[:, :, _NEXT] * b[:, :, _LAST] - a[:, :, _LAST] * b[:, :, _NEXT]


POLAR_ITERATIONS, POLAR_TOL = 20, 1e-7  # of the Newton iteration for the polar factor


def kabsch_rotations(
    H: np.ndarray, iterations: int = POLAR_ITERATIONS, tol: float = POLAR_TOL
) -> np.ndarray:
    """(R, 3, 3) rotations ``R`` maximising ``trace(R H)`` for (R, 3, 3) covariances ``H``
    (Kabsch: ``p -> R p`` maps the centred ``p`` of ``H = sum p y^T`` onto the ``y``).

    Where ``det(H)`` is clearly positive, ``R`` is the orthogonal polar factor of
    ``H^T``, found by the scaled Newton iteration (a few closed-form 3 x 3 inverses: about
    3x faster than a batched LAPACK SVD); rows with ``det(H) <= 1e-6 |H|^3`` (near
    planar or reflected, where the polar factor would not be a proper rotation) or not
    converged in ``iterations`` use the SVD with the reflection fix.  The iteration
    stops once no entry moved by ``tol``: convergence is quadratic, so the last iterate
    is then off by about ``tol^2``.
    """
    X = np.swapaxes(H, 1, 2)
    size = np.sqrt(np.einsum("nij,nij->n", X, X))
    cof = _cofactors(X)
    det = np.einsum("nj,nj->n", X[:, 0], cof[:, 0])
    newton = det > 1e-6 * size**3
    R = np.empty_like(X)
    Xg = X[newton] / size[newton, None, None]
    cof, det = cof[newton] / size[newton, None, None] ** 2, det[newton] / size[newton] ** 3
    change = np.zeros(len(Xg))
    for i in range(iterations):
        inv_t = cof / det[:, None, None]  # X^-T
        # X <- (z X + X^-T / z) / 2, z = (|X^-1| / |X|)^(1/2) for the first steps (Higham)
        z = (
            np.sqrt(np.einsum("nij,nij->n", inv_t, inv_t) / np.einsum("nij,nij->n", Xg, Xg)) ** 0.5
            if i < 3
            else np.ones(len(Xg))
        )[:, None, None]
        new = 0.5 * (z * Xg + inv_t / z)
        change = np.abs(new - Xg).max(axis=(1, 2), initial=0.0)
        Xg = new
        if change.max(initial=0.0) < tol:
            break
        cof = _cofactors(Xg)
        det = np.einsum("nj,nj->n", Xg[:, 0], cof[:, 0])
    done = change < tol
    R[newton] = Xg
    slow = ~newton
    slow[np.flatnonzero(newton)[~done]] = True
    if slow.any():
        R[slow] = kabsch_svd(H[slow])
    return R


def pairwise_distances(points: np.ndarray) -> np.ndarray:
    """(M, M) distances between the rows of ``points`` (M, 3); NaN where either row is.

    Examples
    --------
    >>> pairwise_distances(np.array([[0.0, 0, 0], [3, 4, 0]]))[0, 1]
    np.float64(5.0)
    """
    return np.linalg.norm(points[:, None] - points[None], axis=2)  # |p_i - p_j|
