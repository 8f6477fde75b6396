"""Errors of filled samples against ground truth."""

from __future__ import annotations

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.trial import Trial
from mocapkit.units import mm_per_unit


def fill_errors(truth: Trial, estimate: Trial, mask: np.ndarray) -> dict:
    """Errors of ``estimate`` at the ``mask`` samples, in the units the literature uses.

    Parameters
    ----------
    truth, estimate : Trial
        Same shape and units; ``truth`` complete at the mask.
    mask : (F, M) ndarray of bool
        The samples that were hidden and filled.

    Returns
    -------
    dict
        ``rmse_cm``: root mean square of the Euclidean error over the missing markers'
        samples (the seed paper's RMSE, Table 13); ``rmse_coord_cm``: the same over every
        missing coordinate (the figure MocapRecovery and Kucherenko et al. report, equal to
        ``rmse_cm / sqrt(3)``); ``rmse_xyz_cm``: per coordinate axis; ``mean_error_mm`` and
        ``max_error_mm``: Euclidean error per sample; ``per_marker_mm``: mean error of each
        marker; ``n_samples`` scored and ``n_unfilled`` (left missing, not scored).
        When no hidden sample was filled the scores are ``None`` and ``error`` says why
        (else ``error`` is ``None``).
    """
    mask = np.asarray(mask, dtype=bool)
    if truth.positions.shape != estimate.positions.shape or mask.shape != truth.missing.shape:
        raise MocapkitError("truth, estimate and mask must have matching shapes")
    scale = mm_per_unit(truth.units)
    got = estimate.positions[mask] * scale  # (n, 3) in mm
    ref = truth.positions[mask] * scale
    if not np.isfinite(ref).all():
        raise MocapkitError("the ground truth is missing at some hidden samples")
    ok = np.isfinite(got).all(axis=1)
    diff = got[ok] - ref[ok]
    dist = np.linalg.norm(diff, axis=1)
    n = int(ok.sum())
    cols = np.nonzero(mask)[1][ok]
    per_marker = {truth.labels[c]: float(dist[cols == c].mean()) for c in np.unique(cols)}
    # nothing filled (a method that cannot apply): null scores, which JSON can hold
    return {
        "rmse_cm": float(np.sqrt(np.mean(dist**2)) / 10) if n else None,
        "rmse_coord_cm": float(np.sqrt(np.mean(diff**2)) / 10) if n else None,
        "rmse_xyz_cm": (np.sqrt(np.mean(diff**2, axis=0)) / 10).tolist() if n else [None] * 3,
        "mean_error_mm": float(dist.mean()) if n else None,
        "max_error_mm": float(dist.max()) if n else None,
        "error": None if n else "no hidden sample was filled",
        "per_marker_mm": per_marker,
        "n_samples": n,
        "n_unfilled": int((~ok).sum()),
    }
