"""Fills that follow other markers: pattern (donor) fill and rigid-body fill."""

from __future__ import annotations

import numpy as np

from mocapkit._geometry import rigid_align as kabsch  # the one Kabsch; fill's public name


def _blend(s: int, e: int) -> np.ndarray:
    """(e - s,) weight of the after-gap end: 0 at the last frame before, 1 at the first after."""
    return (np.arange(s, e) - (s - 1)) / float(e - (s - 1))


def _reference_rows(ok: np.ndarray, s: int, e: int, n_ref: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n_ref`` usable rows just before ``s`` and just after ``e - 1``."""
    before = np.flatnonzero(ok[max(s - n_ref, 0) : s]) + max(s - n_ref, 0)
    after = np.flatnonzero(ok[e : e + n_ref]) + e
    return before, after


def rigid_fill(
    x: np.ndarray, m: int, s: int, e: int, donors: list[int], n_ref: int = 5
) -> np.ndarray | None:
    """Rigid-body fill: the missing marker keeps its place relative to >= 3 donors.

    The donors' least-squares rigid motion (:func:`kabsch`) from a reference frame carries
    the marker's local position, averaged over ``n_ref`` frames on each side of the gap;
    the local position moves linearly from its before-gap to its after-gap value, so that
    the fill meets both ends (skin markers are not perfectly rigid).

    Parameters
    ----------
    x : (n, M, 3) ndarray
        Positions, NaN where missing.
    m, s, e : int
        Marker and gap rows ``s .. e - 1``; rows ``s - 1`` and ``e`` must be observed.
    donors : list of int
        Markers observed through the gap and at both ends.

    Returns
    -------
    (e - s, 3) ndarray, or None when fewer than 3 donors are usable.
    """
    if len(donors) < 3:
        return None
    d = x[:, donors]  # (n, k, 3)
    ok = np.isfinite(d).all(axis=(1, 2)) & np.isfinite(x[:, m]).all(axis=1)
    before, after = _reference_rows(ok, s, e, n_ref)
    if before.size == 0 or after.size == 0 or not np.isfinite(d[s:e]).all():
        return None
    shape = d[before[-1]]  # the donor configuration all transforms start from
    local = []
    for rows in (before, after):
        r, t = kabsch(shape, d[rows])
        # p = R^T (x - t), the marker in the reference configuration's coordinates
        local.append(np.einsum("fji,fj->fi", r, x[rows, m] - t).mean(axis=0))
    a = _blend(s, e)[:, None]
    p = (1.0 - a) * local[0] + a * local[1]
    r, t = kabsch(shape, d[s:e])
    return np.einsum("fij,fj->fi", r, p) + t


def pattern_fill(
    x: np.ndarray, m: int, s: int, e: int, donors: list[int], weights: np.ndarray | None = None
) -> np.ndarray | None:
    """Pattern fill: follow the donors' motion, ``F = V(F) - V(D) + D`` generalised.

    Each donor ``d`` gives ``x_d(t) + (1 - a) o_before + a o_after``, its offsets to the
    marker at the frames before and after the gap blended linearly (Vicon's pattern fill
    keeps only the first offset and so jumps at the far end); donors are averaged with
    ``weights``.

    Returns
    -------
    (e - s, 3) ndarray, or None when no donor is usable.
    """
    if not donors:
        return None
    d = x[:, donors]
    if not (np.isfinite(d[s - 1 : e + 1]).all() and np.isfinite(x[[s - 1, e], m]).all()):
        return None
    w = np.ones(len(donors)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    o0 = x[s - 1, m] - d[s - 1]  # (k, 3)
    o1 = x[e, m] - d[e]
    a = _blend(s, e)[:, None, None]
    est = d[s:e] + (1.0 - a) * o0 + a * o1  # (L, k, 3)
    return np.einsum("lkc,k->lc", est, w)
