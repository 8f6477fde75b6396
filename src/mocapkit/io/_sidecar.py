"""What a text format cannot hold (the processing log, the filled mask) travels in a
JSON file beside it: ``OUT.trc`` gets ``OUT.trc.mocapkit.json``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mocapkit.io._atomic import atomic_path
from mocapkit.trial import Trial


def sidecar_path(path: Path) -> Path:
    return path.with_name(path.name + ".mocapkit.json")


def filled_runs(filled: np.ndarray) -> list[list[int]]:
    """Filled samples as ``[marker, start, stop)`` runs, compact enough for a header."""
    from mocapkit.gaps import missing_runs

    runs = []
    for m in range(filled.shape[1]):
        for s, n in zip(*missing_runs(filled[:, m]), strict=True):
            runs.append([m, int(s), int(s + n)])
    return runs


def apply_filled_runs(trial: Trial, runs) -> None:
    for m, start, stop in runs:
        if 0 <= m < trial.n_markers:
            trial.filled[start:stop, m] = True


def write_sidecar(trial: Trial, path: Path) -> None:
    side = sidecar_path(path)
    if not trial.log and not trial.filled.any():
        return
    with atomic_path(side) as tmp:
        tmp.write_text(json.dumps({"log": trial.log, "filled": filled_runs(trial.filled)},
                                  indent=1))


def read_sidecar(trial: Trial, path: Path) -> None:
    side = sidecar_path(path)
    if not side.exists():
        return
    try:
        data = json.loads(side.read_text())
    except (OSError, ValueError):
        return  # a damaged sidecar loses provenance, not data
    trial.log[:0] = list(data.get("log", []))
    apply_filled_runs(trial, data.get("filled", []))
