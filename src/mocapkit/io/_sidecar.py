"""What a text format cannot hold (the processing log, the filled mask) travels in a
JSON file beside it: ``OUT.trc`` gets ``OUT.trc.mocapkit.json``.

The same provenance rides in a C3D's ``MOCAPKIT`` group. Whatever its shape when read
back, damaged provenance loses provenance, never data: it is dropped with one warning.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitWarning
from mocapkit.io._atomic import atomic_path
from mocapkit.trial import Trial

MAX_PROVENANCE_BYTES = 64 * 1024 * 1024  # a sidecar larger than this is not mocapkit's


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.name + ".mocapkit.json")


def filled_runs(filled: np.ndarray) -> list[list[int]]:
    """True samples of a (F, M) mask as ``[marker, start, stop)`` runs, compact enough
    for a header."""
    from mocapkit.gaps import missing_runs

    runs = []
    for m in np.flatnonzero(filled.any(axis=0)):
        for s, n in zip(*missing_runs(filled[:, m]), strict=True):
            runs.append([int(m), int(s), int(s + n)])
    return runs


def runs_mask(runs, shape: tuple[int, int]) -> tuple[np.ndarray, int]:
    """A (F, M) mask from ``[marker, start, stop)`` runs; runs that are not three integers
    inside the trial are skipped and counted."""
    mask = np.zeros(shape, dtype=bool)
    if not isinstance(runs, list):
        return mask, 1
    bad = 0
    for run in runs:
        ok = (
            isinstance(run, list)
            and len(run) == 3
            and all(isinstance(v, int) and not isinstance(v, bool) for v in run)
        )
        if not ok or not (0 <= run[0] < shape[1] and 0 <= run[1] < run[2] <= shape[0]):
            bad += 1
            continue
        mask[run[1] : run[2], run[0]] = True
    return mask, bad


def apply_filled_runs(trial: Trial, runs) -> int:
    """Mark filled runs on ``trial``; return how many runs were malformed and skipped."""
    mask, bad = runs_mask(runs, trial.filled.shape)
    trial.filled |= mask
    return bad


def sigma_runs(trial: Trial) -> list[list]:
    """``Trial.fill_sigma`` where stated, as ``[marker, start, base64]`` runs: the values
    (trial units) as little-endian float16, about 3 significant digits."""
    import base64

    sigma = trial.fill_sigma
    if sigma is None or sigma.shape != trial.filled.shape:
        return []
    runs = []
    for m, s, e in filled_runs(np.isfinite(sigma)):
        values = np.minimum(sigma[s:e, m], np.finfo(np.float16).max).astype("<f2")
        runs.append([m, s, base64.b64encode(values.tobytes()).decode("ascii")])
    return runs


def apply_sigma_runs(trial: Trial, runs) -> int:
    """Set ``trial.fill_sigma`` from :func:`sigma_runs` output (only on filled samples);
    return how many runs were malformed and skipped."""
    import base64
    import binascii

    if not isinstance(runs, list):
        return 1
    if not runs:
        return 0
    shape = trial.filled.shape
    sigma = np.full(shape, np.nan)
    bad = 0
    for run in runs:
        try:
            m, s, text = run
            values = np.frombuffer(base64.b64decode(text, validate=True), dtype="<f2")
            ok = (
                isinstance(m, int)
                and isinstance(s, int)
                and 0 <= m < shape[1]
                and 0 <= s
                and s + values.size <= shape[0]
            )
        except (TypeError, ValueError, binascii.Error):
            ok = False
        if not ok:
            bad += 1
            continue
        sigma[s : s + values.size, m] = values.astype(np.float64)
    sigma[~trial.filled] = np.nan
    trial.fill_sigma = sigma
    return bad


def parse_json(text: str):
    """JSON text as Python values, or ``ValueError`` (too deep, malformed, too large)."""
    if len(text) > MAX_PROVENANCE_BYTES:
        raise ValueError("too large")
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("nested too deep") from None


def apply_provenance(trial: Trial, log, filled, where: str, sigma=None) -> None:
    """Prepend a stored log, mark stored filled runs and their stated sigma; warn once if
    any is damaged."""
    problems = []
    if log is not None:
        if isinstance(log, list):
            kept = [e for e in log if isinstance(e, dict)]
            if len(kept) < len(log):
                problems.append(f"{len(log) - len(kept)} log entries are not records")
            trial.log[:0] = kept
        else:
            problems.append("the log is not a list")
    if filled is not None and apply_filled_runs(trial, filled):
        problems.append("the filled mask is malformed")
    if sigma is not None and apply_sigma_runs(trial, sigma):
        problems.append("the fill sigma is malformed")
    if problems:
        warn_damaged(where, "; ".join(problems))


def warn_damaged(where: str, what: str) -> None:
    warnings.warn(
        f"{where}: damaged mocapkit provenance ({what}); the data is kept, the "
        "damaged part is dropped",
        MocapkitWarning,
        stacklevel=3,
    )


def write_sidecar(trial: Trial, path: Path) -> None:
    from mocapkit.io._atomic import is_stream

    side = sidecar_path(path)
    if (not trial.log and not trial.filled.any()) or is_stream(path):
        return
    with atomic_path(side) as tmp:
        tmp.write_text(
            json.dumps(
                {
                    "log": trial.log,
                    "filled": filled_runs(trial.filled),
                    "sigma": sigma_runs(trial),
                },
                indent=1,
                default=str,
            )
        )


def read_sidecar(trial: Trial, path: Path) -> None:
    side = sidecar_path(path)
    if not side.is_file():
        return
    try:
        data = parse_json(side.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        warn_damaged(str(side), str(exc) or type(exc).__name__)
        return
    if not isinstance(data, dict):
        warn_damaged(str(side), "not a JSON object")
        return
    apply_provenance(
        trial, data.get("log", []), data.get("filled", []), str(side), data.get("sigma")
    )
