"""The work of one trial, run on a Dask worker: it reads its own file, runs the steps as
the single-file commands do, writes the output atomically and returns a small record."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

from mocapkit.batch._options import STEPS, sha256_file
from mocapkit.batch._records import (
    DONE,
    FAILED,
    SKIPPED,
    FillFigures,
    LabelFigures,
    TrialRecord,
)
from mocapkit.errors import MocapkitError

__all__ = ["TrialTask", "process_trial"]

_FIGURES = {"label": LabelFigures, "fill": FillFigures}


@dataclass(frozen=True)
class TrialTask:
    """What a worker needs for one trial: paths and options, never the data.

    Attributes
    ----------
    input, output : str
        Absolute paths; the output's folder is created if needed.
    steps : tuple of str
        In the order they run.
    options : dict of str to dict
        Keyword arguments of each step's function.
    options_hash : str
    previous : TrialRecord, optional
        The earlier run's record when it may be skipped (same output and options): the
        trial is skipped if the output exists and the input's hash is unchanged.
    """

    input: str
    output: str
    steps: tuple[str, ...]
    options: dict
    options_hash: str
    previous: TrialRecord | None = None


def _worker_address() -> str | None:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return None


def _one_line(exc: BaseException, path: str) -> str:
    """The error as one line naming the file."""
    if isinstance(exc, MemoryError):
        msg = "out of memory"
    elif isinstance(exc, MocapkitError):
        msg = str(exc)
    elif isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        msg = f"{where}{exc.strerror or exc}"
    else:
        msg = f"{type(exc).__name__}: {exc}"
    msg = " ".join(msg.split())
    return msg if path in msg else f"{path}: {msg}"


def _run_steps(task: TrialTask, tmpdir: Path) -> dict:
    """Run the steps, each on the previous one's file, as the commands would in turn."""
    figures = {}
    src = task.input
    for k, step in enumerate(task.steps):
        last = k == len(task.steps) - 1
        dst = task.output if last else str(tmpdir / f"{step}{Path(task.output).suffix.lower()}")
        report = STEPS[step](src, dst, progress=False, **task.options.get(step, {}))
        figures[step] = _FIGURES[step].from_report(report)
        src = dst
    return figures


def process_trial(task: TrialTask) -> TrialRecord:
    """Run one trial; any error becomes a failed record (the batch goes on).

    Returns
    -------
    TrialRecord
    """
    t0, c0 = time.perf_counter(), time.process_time()
    rec = TrialRecord(
        input=task.input,
        output=task.output,
        status=FAILED,
        worker=_worker_address(),
        options_hash=task.options_hash,
    )
    try:
        rec.input_hash = sha256_file(task.input)
        prev = task.previous
        if prev is not None and prev.input_hash == rec.input_hash and os.path.isfile(task.output):
            return replace(
                prev,
                status=SKIPPED,
                error=None,
                worker=rec.worker,
                seconds=time.perf_counter() - t0,
                cpu_seconds=time.process_time() - c0,
            )
        Path(task.output).parent.mkdir(parents=True, exist_ok=True)
        tmpdir = Path(tempfile.mkdtemp(prefix="mocapkit-batch-"))
        try:
            figures = _run_steps(task, tmpdir)
        finally:
            shutil.rmtree(tmpdir, ignore_errors=True)
        rec.status, rec.label, rec.fill = DONE, figures.get("label"), figures.get("fill")
    except Exception as exc:  # a bad trial (out of memory too) is recorded, others go on
        rec.error = _one_line(exc, task.input)
    rec.seconds = time.perf_counter() - t0
    rec.cpu_seconds = time.process_time() - c0
    return rec
