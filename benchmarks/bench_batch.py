"""`mocapkit batch` on 1 and 2 local Dask workers against a plain loop over the same trials.

20 trials (copies of real captures of ../shared/data, each labeled with a template learned
from itself, then filled with ``auto``; synthetic bodies when the folder is absent) run
three ways in one process: a plain loop calling the task function, ``mocapkit.batch.run``
on a LocalCluster of 1 worker, and on one of 2 workers. Workers are warmed (imports, the
first trial) before timing; cluster start-up is reported apart. Prints JSON:

- ``speedup``: 1-worker wall / 2-worker wall (and loop / 2 workers);
- ``overhead_per_trial_s`` and ``overhead_pct``: (1-worker wall - loop wall) / trials, and
  as a share of the loop's work (target <= 5 %);
- ``dispatch_per_trial_s``: 1-worker wall minus the time spent inside the tasks, per
  trial (scheduling, transfers and batch.json writes alone);
- ``cpu_overhead_pct``: the 1-worker run's CPU against the loop's.

Usage: ``python benchmarks/bench_batch.py [--trials 20] [--workers 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

# one thread per process everywhere, as Dask's nannies give their workers: the loop is
# then the same work as a worker's (else BLAS/torch threads fight over the cores)
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF_N18.c3d",
    "btkdata/Input/C3DSamples/c3d.org/sample01/Eb015pr.c3d",
    "btkdata/Input/TRCSamples/Gait.trc",
]


def _study(root: Path, n: int) -> tuple[Path, list[str]]:
    """``n`` trials in one folder per source file, and a manifest giving each folder its
    template (learned from the source)."""
    raw = root / "raw"
    lines = [f'inputs = ["{raw}"]', 'steps = ["label", "fill"]']
    sources = [DATA / r for r in REAL] if all((DATA / r).exists() for r in REAL) else []
    if not sources:
        sources = [_synthetic(root)]
    for k, src in enumerate(sources):
        folder = raw / f"s{k}"
        folder.mkdir(parents=True)
        for i in range(k, n, len(sources)):
            shutil.copy(src, folder / f"trial{i:02d}{src.suffix}")
        lines += [f'[folder."s{k}"]', f'template = ["{src}"]']
    manifest = root / "study.toml"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest, [
        str(s.relative_to(DATA)) if s.is_relative_to(DATA) else s.name for s in sources
    ]


def _synthetic(root: Path) -> Path:
    """A 6000-frame synthetic body with gaps (tests/conftest.py)."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import mocapkit.io as mio
    from conftest import make_body_trial

    trial = make_body_trial(n_frames=6000)
    trial.positions[500:540, 3] = np.nan
    trial.positions[2000:2100, 7] = np.nan
    path = root / "synthetic.c3d"
    mio.write(trial, path)
    return path


def _loop(manifest: Path, out: Path) -> tuple[float, float]:
    """The same tasks called one after another in this process: (wall, CPU)."""
    from mocapkit.batch import plan, process_trial

    t0, c0 = time.perf_counter(), time.process_time()
    tasks = plan(None, out, manifest=manifest, force=True).tasks
    out.mkdir(exist_ok=True)
    for task in tasks:
        assert process_trial(task).status == "done"
    return time.perf_counter() - t0, time.process_time() - c0


def _on_cluster(manifest: Path, out: Path, workers: int, warm) -> dict:
    import distributed

    from mocapkit.batch import local_cluster, run

    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, distributed.Client(cluster) as client:
        start = time.perf_counter() - t0
        client.run(warm)  # imports and a first trial on every worker
        t1 = time.perf_counter()
        res = run(None, out, manifest=manifest, client=client, force=True, progress=False)
        wall = time.perf_counter() - t1
    assert res.exit_code == 0, [t.error for t in res.failed]
    inside = sum(t.seconds for t in res.trials)
    return {
        "workers": workers,
        "wall_s": round(wall, 3),
        "startup_s": round(start, 3),
        "task_s": round(inside, 3),
        "cpu_s": res.summary.cpu_seconds,
    }


def _warm_task(manifest: Path, out: Path):
    from mocapkit.batch import plan

    return plan(None, out, manifest=manifest, force=True).tasks[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from functools import partial

    from mocapkit.batch import process_trial

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        manifest, sources = _study(root, args.trials)
        warm = partial(process_trial, _warm_task(manifest, root / "warm"))
        (root / "warm").mkdir()
        warm()  # this process too
        loop_wall, loop_cpu = _loop(manifest, root / "loop")
        one = _on_cluster(manifest, root / "one", 1, warm)
        many = _on_cluster(manifest, root / "many", args.workers, warm)
    n = args.trials
    overhead = (one["wall_s"] - loop_wall) / n
    print(
        json.dumps(
            {
                "trials": n,
                "sources": sources,
                "steps": "label,fill (auto)",
                "loop": {
                    "wall_s": round(loop_wall, 3),
                    "cpu_s": round(loop_cpu, 3),
                    "per_trial_s": round(loop_wall / n, 3),
                },
                "one_worker": one,
                f"{args.workers}_workers": many,
                "speedup": round(one["wall_s"] / many["wall_s"], 3),
                "speedup_vs_loop": round(loop_wall / many["wall_s"], 3),
                "overhead_per_trial_s": round(overhead, 4),
                "overhead_pct": round(100 * overhead * n / loop_wall, 2),
                "dispatch_per_trial_s": round((one["wall_s"] - one["task_s"]) / n, 4),
                "dispatch_pct": round(100 * (one["wall_s"] - one["task_s"]) / one["task_s"], 2),
                # CPU of the worker process (its event loop and heartbeats included) against the
                # loop's: the overhead a busy shared machine does not blur
                "cpu_overhead_pct": round(100 * (one["cpu_s"] - loop_cpu) / loop_cpu, 2),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
