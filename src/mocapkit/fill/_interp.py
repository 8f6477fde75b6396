"""Interpolating fills of one trajectory: linear, cubic spline, Woltring quintic spline.

Each takes one marker's ``(n, 3)`` series (NaN where missing) and the rows to estimate,
and uses only the observed rows.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import LinAlgError, eigh, solveh_banded

from mocapkit.errors import MocapkitError


def _observed(x: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.isfinite(x).all(axis=1))


def linear_fill(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Straight lines between the observed samples on either side.

    Parameters
    ----------
    x : (n, 3) ndarray
        One trajectory, NaN where missing; at least 2 observed rows.
    rows : (k,) ndarray of int
        Rows to estimate.

    Returns
    -------
    (k, 3) ndarray
    """
    t = _observed(x)
    if t.size < 2:
        raise MocapkitError("linear fill needs 2 observed samples")
    return np.stack([np.interp(rows, t, x[t, c]) for c in range(3)], axis=1)


def spline_fill(x: np.ndarray, rows: np.ndarray, reach: int | None = 40) -> np.ndarray:
    """Not-a-knot cubic spline through the observed samples (C2, as Vicon/QTM do).

    Parameters and return as :func:`linear_fill`, and

    reach : int, optional
        Use only the observed samples within this many rows of a requested row (``None``:
        all). A cubic spline's dependence on a sample decays by a factor 2 - sqrt(3) per
        knot, so 40 knots on each side give the global spline to rounding error at a
        fraction of the cost on long trials.
    """
    t = _observed(x)
    if reach is not None and t.size > 4 * reach:
        near = np.zeros(len(x) + 1, dtype=np.int64)
        np.add.at(near, np.clip(rows - reach, 0, len(x)), 1)
        np.add.at(near, np.clip(rows + reach + 1, 0, len(x)), -1)
        keep = np.cumsum(near)[: len(x)] > 0
        t = t[keep[t]]
    if t.size < 2:
        raise MocapkitError("spline fill needs 2 observed samples")
    if t.size < 4:  # too few for not-a-knot: a lower-order curve through them
        return linear_fill(x, rows)
    return CubicSpline(t, x[t], axis=0)(rows)


# -- Woltring quintic smoothing spline -----------------------------------------------------
# On the frame grid, minimising  sum_i w_i |y_i - z_i|^2 + lam * sum |D3 z|^2  (D3 the third
# difference) is the discrete form of the quintic smoothing spline that minimises the
# integral of the squared third derivative (Woltring 1986, GCVSPL with m = 3): inside a gap
# (w = 0) the minimiser satisfies D6 z = 0, a quintic.
_D3 = np.array([-1.0, 3.0, -3.0, 1.0])


def _penalty_banded(n: int) -> np.ndarray:
    """(4, n) upper banded storage of D3' D3 (solveh_banded layout, u = 3)."""
    ab = np.zeros((4, n))
    rows = n - 3  # number of third differences
    for i in range(4):
        for j in range(i, 4):
            # K[r + i, r + j] += c_i c_j for every difference r; stored at ab[3 - (j - i), r + j]
            ab[3 - (j - i), j : j + rows] += _D3[i] * _D3[j]
    return ab


def _penalty_dense(n: int) -> np.ndarray:
    d = np.zeros((n - 3, n))
    for i in range(4):
        d[np.arange(n - 3), np.arange(n - 3) + i] = _D3[i]
    return d.T @ d


def woltring_gcv(x: np.ndarray, max_rows: int = 120) -> float:
    """Smoothing ``lam`` minimising generalised cross-validation on an observed stretch.

    Uses the longest fully observed run of ``x`` (at most ``max_rows`` rows from its
    middle). With the eigenvectors ``U`` and eigenvalues ``s`` of ``D3' D3`` the hat matrix
    is ``U diag(1 / (1 + lam s)) U'``, so every candidate costs O(n):
    ``GCV = n RSS / (n - tr H)^2``.

    Returns
    -------
    float
        The chosen ``lam``; 1e-6 (interpolation) when no run of 16 rows exists.
    """
    ok = np.isfinite(x).all(axis=1)
    from mocapkit.gaps import missing_runs

    starts, lengths = missing_runs(ok)
    if lengths.size == 0 or lengths.max() < 16:
        return 1e-6
    k = int(np.argmax(lengths))
    n = min(int(lengths[k]), max_rows)
    a = int(starts[k]) + (int(lengths[k]) - n) // 2
    y = x[a : a + n]
    y = y - y.mean(axis=0)
    s, u = eigh(_penalty_dense(n))
    s = np.clip(s, 0.0, None)
    proj = u.T @ y  # (n, 3)
    best, best_lam = np.inf, 1e-6
    for lam in np.logspace(-4, 10, 57):
        h = 1.0 / (1.0 + lam * s)
        rss = np.sum(((1.0 - h)[:, None] * proj) ** 2)
        dof = n - h.sum()
        if dof <= 1e-9:
            continue
        gcv = n * rss / dof**2
        if gcv < best:
            best, best_lam = gcv, lam
    return float(best_lam)


def woltring_fill(x: np.ndarray, rows: np.ndarray, smoothing: float | None = None) -> np.ndarray:
    """Quintic smoothing spline through the observed samples (Woltring's GCVSPL, m = 3).

    Parameters
    ----------
    x : (n, 3) ndarray
        One trajectory, NaN where missing; at least 6 rows with 2 observed.
    rows : (k,) ndarray of int
    smoothing : float, optional
        The penalty ``lam`` (in frame units); ``None`` chooses it by GCV.

    Returns
    -------
    (k, 3) ndarray
    """
    if smoothing is not None and not (np.isfinite(smoothing) and smoothing > 0):
        raise MocapkitError(f"smoothing must be a finite number > 0, got {smoothing}")
    rows = np.asarray(rows, dtype=np.int64)
    t = _observed(x)
    if t.size < 4 or x.shape[0] < 6:  # fewer than 4 samples leave the quadratics undetermined
        return spline_fill(x, rows)
    lam = woltring_gcv(x) if smoothing is None else float(smoothing)
    # Solve only from the first to the last row that matters: a long unobserved lead or tail
    # adds nothing to the fill but makes the system numerically singular (Cholesky fails).
    a = int(min(t[0], rows.min(initial=t[0])))
    b = int(max(t[-1], rows.max(initial=t[-1]))) + 1
    y, ok = x[a:b], np.isfinite(x[a:b]).all(axis=1)
    # (W + lam D3'D3) z = W y, banded symmetric positive definite once 3 rows are observed
    ab = lam * _penalty_banded(b - a)
    ab[3] += ok  # positive definite: D3 vanishes only on quadratics, fixed by >= 3 samples
    rhs = np.where(ok[:, None], y, 0.0)
    try:
        z = solveh_banded(ab, rhs, check_finite=False)[rows - a]
    except LinAlgError:  # ill-conditioned (huge lam or far extrapolation): the C2 spline
        return spline_fill(x, rows)
    return z if np.isfinite(z).all() else spline_fill(x, rows)
