"""Batch processing: label and fill whole studies on a Dask cluster, local by default.

>>> from mocapkit.batch import run
>>> result = run(["raw"], "clean", label={"template": ["adult.toml"]})  # doctest: +SKIP

Each trial is one Dask task that reads its own file on a worker and runs
:func:`mocapkit.track.label_file` then :func:`mocapkit.fill.fill_file`, the functions
``mocapkit label`` and ``mocapkit fill`` call, so each output equals the single-file
commands'. ``OUTDIR/batch.json`` records every trial as it finishes; a rerun skips trials
whose output exists and whose input and options are unchanged.
"""

from mocapkit.batch._engine import local_cluster, open_client, plan, run
from mocapkit.batch._inputs import FOLDER_SUFFIXES, TrialPath, find_trials
from mocapkit.batch._manifest import Manifest, read_manifest
from mocapkit.batch._options import STEPS, StepOptions, parse_steps
from mocapkit.batch._records import (
    BATCH_JSON,
    BatchResult,
    BatchSummary,
    FillFigures,
    LabelFigures,
    TrialRecord,
    read_batch_json,
    write_batch_json,
)
from mocapkit.batch._task import TrialTask, process_trial

__all__ = [
    "BATCH_JSON",
    "FOLDER_SUFFIXES",
    "STEPS",
    "BatchResult",
    "BatchSummary",
    "FillFigures",
    "LabelFigures",
    "Manifest",
    "StepOptions",
    "TrialPath",
    "TrialRecord",
    "TrialTask",
    "find_trials",
    "local_cluster",
    "open_client",
    "parse_steps",
    "plan",
    "process_trial",
    "read_batch_json",
    "read_manifest",
    "run",
    "write_batch_json",
]
