"""Bone-length projection: pull a filled marker back to the lengths of its links."""

from __future__ import annotations

import numpy as np

_ITERATIONS = 20


def learned_links(
    mean: np.ndarray, std: np.ndarray, m: int, k: int = 4, n_std: float = 1.0
) -> list[tuple[int, float, float]]:
    """The ``k`` most rigid partners of marker ``m``: ``(other, lo, hi)`` with the length
    interval ``mean +- n_std * std`` measured on the trial."""
    order = [
        int(j)
        for j in np.argsort(np.where(np.isfinite(std[m]), std[m], np.inf))
        if j != m and np.isfinite(std[m, j])
    ]
    return [(j, mean[m, j] - n_std * std[m, j], mean[m, j] + n_std * std[m, j]) for j in order[:k]]


def project_bones(est: np.ndarray, partners: np.ndarray, bounds) -> np.ndarray:
    """Move estimated positions so their distances to partners fall in their intervals.

    Averaged projections: each iteration moves every point by the mean, over its known
    links, of the radial corrections ``(clip(|d|, lo, hi) - |d|) d / |d|`` that would put
    it back on each violated link's interval. The moves are gentle (a link pulls with
    weight 1/K), so ill-conditioned link sets (partners nearly in line) do not throw the
    point far, and the iteration converges to a point satisfying all links when one
    exists nearby.

    Parameters
    ----------
    est : (L, 3) ndarray
        Filled positions of one marker.
    partners : (L, K, 3) ndarray
        Positions of the linked markers at the same frames (NaN where unknown).
    bounds : list of (lo, hi), or pair of (L, K) ndarray
        Accepted length of each link, fixed or per frame.

    Returns
    -------
    (L, 3) ndarray
    """
    x = np.array(est, dtype=np.float64)
    if isinstance(bounds, tuple) and len(bounds) == 2 and np.ndim(bounds[0]) == 2:
        lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    else:
        lo = np.array([b[0] for b in bounds], dtype=np.float64)
        hi = np.array([b[1] for b in bounds], dtype=np.float64)
    known = np.isfinite(partners).all(axis=2)  # (L, K)
    p = np.where(known[..., None], partners, 0.0)
    n = np.maximum(known.sum(axis=1), 1)[:, None]
    scale = float(np.median(hi)) if np.isfinite(hi).all() and np.size(hi) else 1.0
    for _ in range(_ITERATIONS):
        d = x[:, None, :] - p  # (L, K, 3)
        length = np.sqrt(np.einsum("lkc,lkc->lk", d, d))
        gain = np.where(
            known & (length > 1e-12),
            (np.clip(length, lo, hi) - length) / np.maximum(length, 1e-12),
            0.0,
        )
        step = np.einsum("lk,lkc->lc", gain, d) / n
        x += step
        # stop once no point moves by more than 1e-4 of the typical link length
        if np.abs(step).max(initial=0.0) < 1e-4 * abs(scale):
            break
    return x
