"""Running a batch on a Dask cluster: a local one by default, or any scheduler."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from mocapkit.batch._inputs import TrialPath, find_trials
from mocapkit.batch._manifest import Manifest, read_manifest
from mocapkit.batch._options import (
    StepOptions,
    check_step_options,
    options_hash,
    parse_steps,
)
from mocapkit.batch._records import (
    BATCH_JSON,
    DONE,
    FAILED,
    SKIPPED,
    BatchResult,
    BatchSummary,
    TrialRecord,
    read_batch_json,
    write_batch_json,
)
from mocapkit.batch._task import TrialTask, process_trial
from mocapkit.errors import MocapkitError

__all__ = ["local_cluster", "open_client", "plan", "run"]

_WRITE_EVERY = 0.5  # s between two writes of batch.json while trials finish


@contextlib.contextmanager
def open_client(
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    memory_limit: str | float | None = "auto",
    dashboard: bool = False,
) -> Iterator:
    """The Dask client to run on: ``client`` as given, one connected to ``scheduler`` (an
    address, or the file ``dask scheduler --scheduler-file`` writes), or
    a :class:`~distributed.LocalCluster` of ``workers`` processes (default: the cores),
    one thread each, on 127.0.0.1, with a dashboard only if asked."""
    if client is not None:
        yield client
        return
    from distributed import Client

    if scheduler:
        kw = {"scheduler_file": scheduler} if os.path.isfile(scheduler) else {"address": scheduler}
        try:
            c = Client(**kw)  # waits distributed.comm.timeouts.connect (30 s)
        except (OSError, TimeoutError) as exc:
            raise MocapkitError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc})"
            ) from None
        with c:
            yield c
        return
    with local_cluster(workers, memory_limit, dashboard) as cluster, Client(cluster) as c:
        yield c


@contextlib.contextmanager
def local_cluster(
    workers: int | None = None, memory_limit: str | float | None = "auto", dashboard: bool = False
) -> Iterator:
    """The :class:`~distributed.LocalCluster` of ``mocapkit batch``: ``workers`` processes
    (default: the cores) of one thread each, all on 127.0.0.1, ``memory_limit`` per worker,
    no dashboard (nor worker profiler) unless asked."""
    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    # without a dashboard nobody reads the workers' statistical profiler (a stack sample
    # every 10 ms of each task); the nannies pass this setting to their workers
    profile = {"distributed.worker.profile.enabled": dashboard}
    with (
        dask.config.set(profile),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            # the scheduler's HTTP server (health, metrics) stays on 127.0.0.1
            # too, on a free port unless the dashboard is asked for
            dashboard_address="127.0.0.1:8787" if dashboard else "127.0.0.1:0",
            scheduler_kwargs={"dashboard": dashboard},
            memory_limit=memory_limit,
            silence_logs=logging.ERROR,
        ) as cluster,
    ):
        yield cluster


@dataclass
class _Plan:
    """The trials of a run with their tasks, before any work."""

    steps: tuple[str, ...]
    out_dir: Path
    trials: list[TrialPath]
    tasks: list[TrialTask]


def _absolute_templates(opts: StepOptions) -> StepOptions:
    label, fill = dict(opts.label), dict(opts.fill)
    if label.get("template"):
        t = label["template"]
        label["template"] = [os.path.abspath(p) for p in ([t] if isinstance(t, str) else t)]
    if fill.get("template"):
        fill["template"] = os.path.abspath(fill["template"])
    return StepOptions(label, fill)


def _check_trial(
    steps, opts: StepOptions, trial: TrialPath, output: Path, inputs: set[Path]
) -> None:
    from mocapkit.fill import check_fill_options

    if "label" in steps and not opts.label.get("template"):
        raise MocapkitError(
            "no template to label with: give -t (or a template in the manifest)", trial.input
        )
    if "fill" in steps:
        check_fill_options(output, opts.fill.get("smoothing"))
    if output.resolve() in inputs:
        raise MocapkitError(
            "the output would overwrite this input; choose another output folder", trial.input
        )


def plan(
    inputs: Sequence | None,
    out_dir,
    steps=None,
    *,
    label: dict | None = None,
    fill: dict | None = None,
    manifest: str | os.PathLike | Manifest | None = None,
    force: bool = False,
) -> _Plan:
    """Check everything and build the tasks; nothing is read but names and templates."""
    if manifest is not None and not isinstance(manifest, Manifest):
        manifest = read_manifest(manifest)
    if steps is None:
        steps = manifest.steps if manifest is not None and manifest.steps else "label,fill"
    steps = parse_steps(steps)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise MocapkitError("the output folder is an existing file", out_dir)
    if not inputs and manifest is not None:
        inputs = manifest.inputs
    trials = find_trials(list(inputs or []), out_dir)
    base = StepOptions(dict(label or {}), dict(fill or {}))
    for s in steps:
        check_step_options(s, base.for_step(s))
    previous = {} if force else read_batch_json(out_dir / BATCH_JSON)
    all_inputs = {t.input for t in trials}
    cache: dict = {}
    tasks = []
    for trial in trials:
        opts = manifest.options_for(trial.rel, over=base) if manifest is not None else base
        opts = _absolute_templates(opts)
        output = trial.output(out_dir).absolute()
        _check_trial(steps, opts, trial, output, all_inputs)
        digest = options_hash(steps, opts, cache)
        prev = previous.get(str(trial.input))
        if prev is not None and not (
            prev.status in (DONE, SKIPPED)
            and prev.output == str(output)
            and prev.options_hash == digest
        ):
            prev = None
        tasks.append(
            TrialTask(
                str(trial.input),
                str(output),
                steps,
                {s: opts.for_step(s) for s in steps},
                digest,
                prev,
            )
        )
    return _Plan(steps, out_dir, trials, tasks)


def _summary(records: list[TrialRecord | None], wall: float, workers: int) -> BatchSummary:
    done = [r for r in records if r is not None]
    count = {s: sum(r.status == s for r in done) for s in (DONE, FAILED, SKIPPED)}
    return BatchSummary(
        total=len(records),
        done=count[DONE],
        failed=count[FAILED],
        skipped=count[SKIPPED],
        pending=len(records) - len(done),
        cpu_seconds=round(sum(r.cpu_seconds for r in done), 3),
        wall_seconds=round(wall, 3),
        workers=workers,
    )


def _result(p: _Plan, records: list, t0: float, workers: int) -> BatchResult:
    return BatchResult(
        [r for r in records if r is not None],
        _summary(records, time.perf_counter() - t0, workers),
        list(p.steps),
    )


def _killed_for_memory(client, exc: BaseException, wait: float = 2.0) -> bool:
    """Whether the last worker that ran the task was killed by its nanny for passing its
    memory limit (the event ``worker-restart-memory`` of that worker; the nanny sends it
    as it kills the worker, so it may reach the scheduler a moment after the death)."""
    worker = getattr(getattr(exc, "last_worker", None), "address", None)
    deadline = time.monotonic() + wait
    while worker is not None:
        try:
            events = client.get_events("worker-restart-memory")
        except (OSError, TimeoutError):
            return False
        if any(isinstance(m, dict) and m.get("worker") == worker for _, m in events):
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return False


def _lost(task: TrialTask, exc: BaseException, client=None) -> TrialRecord:
    """A task whose worker died (more often than Dask retries it) or that Dask refused."""
    name = type(exc).__name__
    if name != "KilledWorker":
        why = f"{name}: {exc}"
    elif client is not None and _killed_for_memory(client, exc):
        tries = exc.allowed_failures + 1
        why = (
            f"out of memory: its worker went over the memory limit and was killed ({tries} tries)"
        )
    else:
        why = "its worker died on every try"
    return TrialRecord(
        task.input,
        task.output,
        FAILED,
        error=f"{task.input}: {why}",
        options_hash=task.options_hash,
    )


def _submit(client, tasks: list[TrialTask]) -> dict:
    """Futures of the tasks (largest input first), keyed back to their index."""
    tag = uuid.uuid4().hex[:8]
    futures = {}
    for i, task in enumerate(tasks):
        try:
            size = os.path.getsize(task.input) >> 10
        except OSError:
            size = 0
        fut = client.submit(
            process_trial, task, key=f"mocapkit-batch-{tag}-{i}", pure=False, priority=size
        )
        futures[fut] = i
    return futures


def _n_workers(client) -> int:
    """Workers of the cluster now (an external one may still be gaining some)."""
    try:
        return len(client.scheduler_info().get("workers", {}))
    except (OSError, TimeoutError):
        return 0


def _collect(client, p: _Plan, progress: bool, t0: float) -> BatchResult:
    from distributed import as_completed
    from tqdm import tqdm

    workers = _n_workers(client)
    records: list[TrialRecord | None] = [None] * len(p.tasks)
    futures = _submit(client, p.tasks)
    last = 0.0
    try:
        with tqdm(
            total=len(p.tasks),
            desc="batch",
            unit="trial",
            file=sys.stderr,
            disable=None if progress else True,
        ) as bar:
            for fut in as_completed(list(futures)):
                i = futures[fut]
                try:
                    records[i] = fut.result()
                except Exception as exc:  # the worker died on every try
                    records[i] = _lost(p.tasks[i], exc, client)
                bar.update()
                if time.perf_counter() - last > _WRITE_EVERY:
                    write_batch_json(_result(p, records, t0, workers), p.out_dir / BATCH_JSON)
                    last = time.perf_counter()
    finally:
        client.cancel([f for f in futures if not f.done()])
        result = _result(p, records, t0, max(workers, _n_workers(client)))
        write_batch_json(result, p.out_dir / BATCH_JSON)
    return result


def run(
    inputs: Sequence[str | os.PathLike] | None,
    out_dir: str | os.PathLike,
    steps: str | Sequence[str] | None = None,
    *,
    label: dict | None = None,
    fill: dict | None = None,
    manifest: str | os.PathLike | Manifest | None = None,
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    memory_limit: str | float | None = "auto",
    dashboard: bool = False,
    force: bool = False,
    progress: bool = True,
) -> BatchResult:
    """Label and fill many trials on a Dask cluster, as ``mocapkit label`` then ``mocapkit
    fill`` would one by one.

    Parameters
    ----------
    inputs : sequence of path or str
        Files, folders (searched recursively for .c3d/.trc) or globs; ``None`` or empty:
        the manifest's.
    out_dir : path
        Created if needed; mirrors the inputs' layout and holds ``batch.json``.
    steps : str or sequence of str, optional
        ``"label,fill"`` (default, or the manifest's), ``"label"`` or ``"fill"``.
    label, fill : dict, optional
        Keyword arguments of :func:`mocapkit.track.label_file` (``template`` a list of
        paths, ``subjects``, ``adapt``...) and :func:`mocapkit.fill.fill_file`
        (``method``, ``max_gap``, ``template``...) for every trial, over the manifest's
        top-level defaults and under its folder and trial sections.
    manifest : path or Manifest, optional
        Per-folder and per-trial options (:func:`read_manifest`).
    client : distributed.Client, optional
        Run on it (it stays open). Else ``scheduler`` (``tcp://host:port`` or a
        scheduler file), else a
        :class:`~distributed.LocalCluster` of ``workers`` processes (default: the
        cores), one thread each, on 127.0.0.1, with ``memory_limit`` per worker.
    dashboard : bool
        Serve the local cluster's dashboard on port 8787.
    force : bool
        Redo trials an earlier run finished (else skipped when their output exists and
        their input and options are unchanged).
    progress : bool
        One progress bar (trials) on stderr.

    Returns
    -------
    BatchResult
        Also written to ``out_dir/batch.json`` as trials finish.

    Raises
    ------
    MocapkitError
        Bad arguments, found before any work.
    """
    t0 = time.perf_counter()
    p = plan(inputs, out_dir, steps, label=label, fill=fill, manifest=manifest, force=force)
    p.out_dir.mkdir(parents=True, exist_ok=True)
    with open_client(client, scheduler, workers, memory_limit, dashboard) as c:
        return _collect(c, p, progress, t0)
