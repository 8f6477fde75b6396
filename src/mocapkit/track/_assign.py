"""Globally optimal gated assignment of predicted markers to observed points."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist
from scipy.stats import chi2

_FORBIDDEN = 1e12  # cost of a pairing outside the gate (never chosen over "no point")


def gate_threshold(probability: float = 0.9999, dof: int = 3) -> float:
    """Squared Mahalanobis distance that a true measurement stays under with the given
    probability (chi-square quantile)."""
    return float(chi2.ppf(probability, dof))


def mahalanobis2(predicted: np.ndarray, S: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, N) squared Mahalanobis distance ``|z - p|^2 / S`` of every point to every
    predicted marker, ``predicted`` (K, 3) with isotropic innovation variance ``S`` (K,)."""
    return cdist(predicted, points, "sqeuclidean") / S[:, None]


def assign(cost: np.ndarray, gate: float) -> np.ndarray:
    """Assign rows (markers) to columns (points) minimising the total cost.

    Every marker may take "no point" at cost ``gate``; a point left over is a ghost (or an
    unknown marker) at no cost. Pairs costing ``gate`` or more are never made.

    Parameters
    ----------
    cost : (K, N) ndarray
        Squared Mahalanobis distances.
    gate : float

    Returns
    -------
    (K,) ndarray of int64
        Point of each marker, -1 for "no point".
    """
    K, N = cost.shape
    out = np.full(K, -1, dtype=np.int64)
    if K == 0 or N == 0:
        return out
    best = cost.argmin(axis=1)
    ok = cost[np.arange(K), best] < gate
    chosen = best[ok]
    # Each marker taking its own nearest point is optimal when no two want the same one:
    # the sum of row minima bounds every assignment from below.
    if np.bincount(chosen, minlength=N).max(initial=0) <= 1:
        out[ok] = chosen
        return out
    # Conflicts: solve the (K, N + K) problem whose extra columns are "no point".
    full = np.full((K, N + K), _FORBIDDEN)
    full[:, :N] = np.where(cost < gate, cost, _FORBIDDEN)
    full[np.arange(K), N + np.arange(K)] = gate
    rows, cols = linear_sum_assignment(full)
    real = cols < N
    out[rows[real]] = cols[real]
    return out
