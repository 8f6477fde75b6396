"""What a batch records: one :class:`TrialRecord` per trial, a :class:`BatchSummary`, and
``batch.json`` (strict JSON) that holds them."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from mocapkit._json import to_json

__all__ = [
    "BatchResult",
    "BatchSummary",
    "FillFigures",
    "LabelFigures",
    "TrialRecord",
    "read_batch_json",
    "write_batch_json",
]

DONE, FAILED, SKIPPED = "done", "failed", "skipped"
BATCH_JSON = "batch.json"


@dataclass
class LabelFigures:
    """What the labeling step of a trial found (from :func:`mocapkit.track.label_file`)."""

    frames: int
    points: int
    labeled_points: int
    rf: float | None
    swaps_repaired: int
    seconds: float

    @classmethod
    def from_report(cls, report: dict) -> LabelFigures:
        return cls(**{f.name: report.get(f.name) for f in fields(cls)})


@dataclass
class FillFigures:
    """What the filling step of a trial did (from :func:`mocapkit.fill.fill_file`)."""

    gaps: int
    gaps_filled: int
    gaps_left: int
    samples_filled: int
    seconds: float

    @classmethod
    def from_report(cls, report: dict) -> FillFigures:
        return cls(
            gaps=report["n_gaps"],
            gaps_filled=report["gaps_filled"],
            gaps_left=report["gaps_left"],
            samples_filled=report["samples_filled"],
            seconds=report["seconds"],
        )


@dataclass
class TrialRecord:
    """One trial of a batch.

    Attributes
    ----------
    input, output : str
        Absolute paths.
    status : {"done", "failed", "skipped"}
    error : str or None
        The one-line message of a failed trial, naming its file.
    seconds, cpu_seconds : float
        Wall and CPU time of the task on its worker.
    worker : str or None
        Address of the Dask worker that ran it.
    input_hash, options_hash : str or None
        SHA-256 of the input file and of the steps' options (templates' contents
        included): a rerun skips a trial whose output exists and whose hashes match.
    label, fill : LabelFigures or FillFigures, optional
        Each step's figures.
    """

    input: str
    output: str
    status: str
    error: str | None = None
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    worker: str | None = None
    input_hash: str | None = None
    options_hash: str | None = None
    label: LabelFigures | None = None
    fill: FillFigures | None = None

    @classmethod
    def from_dict(cls, d: dict) -> TrialRecord:
        known = {f.name for f in fields(cls)}
        rec = cls(**{k: v for k, v in d.items() if k in known})
        if isinstance(rec.label, dict):
            rec.label = LabelFigures(**rec.label)
        if isinstance(rec.fill, dict):
            rec.fill = FillFigures(**rec.fill)
        return rec


@dataclass
class BatchSummary:
    """Counts and times of a batch run (``pending``: not finished yet)."""

    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    pending: int = 0
    cpu_seconds: float = 0.0
    wall_seconds: float = 0.0
    workers: int = 0


@dataclass
class BatchResult:
    """What :func:`mocapkit.batch.run` returns: the trials, in input order, and a summary."""

    trials: list[TrialRecord]
    summary: BatchSummary
    steps: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0 when every trial is done or skipped, 1 when some failed."""
        return 1 if any(t.status == FAILED for t in self.trials) else 0

    @property
    def failed(self) -> list[TrialRecord]:
        return [t for t in self.trials if t.status == FAILED]

    def to_dict(self) -> dict:
        return {
            "steps": list(self.steps),
            "trials": [asdict(t) for t in self.trials],
            "summary": asdict(self.summary),
        }


def write_batch_json(result: BatchResult, path: str | os.PathLike) -> None:
    """Write ``result`` as strict JSON, atomically."""
    from mocapkit.io import atomic_path

    text = to_json(result.to_dict())
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def read_batch_json(path: str | os.PathLike) -> dict[str, TrialRecord]:
    """Records of an earlier run by input path; empty when there is none or it is unreadable
    (then nothing is skipped)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        return {t["input"]: TrialRecord.from_dict(t) for t in data["trials"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}
