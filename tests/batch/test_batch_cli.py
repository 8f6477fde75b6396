"""`mocapkit batch` on the command line: exit codes 0/1/2, one stderr line per failure,
a local cluster of its own (--workers), an external scheduler (`dask scheduler` and
`dask worker` started here on 127.0.0.1), resume and --force."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from batch_testutil import assert_same_file

from mocapkit.cli import main

FAST = ["--method", "spline"]


def _batch(*args) -> int:
    return main(["batch", *map(str, args)])


def test_local_cluster_exit_codes_and_stderr(study, capsys):
    raw, out = study / "raw", study / "out"
    assert _batch(raw, "-o", out, "-t", study / "body.toml", "--workers", 2, *FAST) == 1
    err = capsys.readouterr().err
    failures = [line for line in err.splitlines() if line.startswith("mocapkit batch:")]
    assert len(failures) == 1 and "broken.c3d" in failures[0]
    assert "2 done" in err and "1 failed" in err
    doc = json.loads((out / "batch.json").read_text())
    assert doc["summary"]["workers"] == 2
    assert sorted(
        p.relative_to(out).as_posix() for p in out.rglob("*.*") if not p.name.endswith(".json")
    ) == ["a.c3d", "s1/b.trc"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["{raw}/nothing.c3d"], "no such file"),
        (["{raw}/*.bvh"], "no .c3d or .trc files match"),
        (["{raw}"], "no template"),  # label needs -t
        (["{raw}", "-t", "{tpl}", "--steps", "label,smooth"], "unknown steps"),
        (["{raw}", "-t", "{tpl}", "--manifest", "{bad}"], "unknown option 'subject'"),
        (["{raw}", "-t", "{tpl}", "--smoothing", "-1"], "--smoothing"),
        (["{raw}", "-t", "{tpl}", "--workers", "0"], "--workers"),
    ],
)
def test_bad_arguments_exit_2_before_any_work(study, capsys, argv, message):
    bad = study / "bad.toml"
    bad.write_text("subject = 2\n")
    argv = [a.format(raw=study / "raw", tpl=study / "body.toml", bad=bad) for a in argv]
    assert _batch(*argv, "-o", study / "out") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (study / "out").exists()


@pytest.fixture
def external_cluster(tmp_path):
    """`dask scheduler` and one `dask worker` as subprocesses on 127.0.0.1; always
    stopped."""
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__LOGGING__DISTRIBUTED": "error"}
    cmd = [sys.executable, "-m", "dask"]
    procs = [
        subprocess.Popen(
            [
                *cmd,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert time.monotonic() < deadline, "dask scheduler did not start in 60 s"
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [
                    *cmd,
                    "worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-dashboard",
                ],
                env=env,
                cwd=tmp_path,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        yield address, sched_file
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


def test_external_scheduler_rerun_skips_force_redoes(study, external_cluster, capsys, tmp_path):
    raw, out, tpl = study / "raw", study / "out", study / "body.toml"
    good = [raw / "a.c3d", raw / "s1" / "b.trc"]
    address, sched_file = external_cluster
    args = [*good, "-o", out, "-t", tpl, "--scheduler", address, *FAST]
    assert _batch(*args) == 0
    doc = json.loads((out / "batch.json").read_text())
    assert [t["status"] for t in doc["trials"]] == ["done", "done"]
    assert doc["summary"]["workers"] == 1
    # the same as the single-file commands
    labeled = tmp_path / "labeled.c3d"
    assert main(["label", str(good[0]), "-t", str(tpl), "-o", str(labeled)]) == 0
    assert main(["fill", str(labeled), "-o", str(tmp_path / "filled.c3d"), *FAST]) == 0
    assert_same_file(out / "a.c3d", tmp_path / "filled.c3d")
    capsys.readouterr()
    assert _batch(*args) == 0
    assert "2 skipped" in capsys.readouterr().err
    doc = json.loads((out / "batch.json").read_text())
    assert [t["status"] for t in doc["trials"]] == ["skipped", "skipped"]
    args[args.index(address)] = sched_file  # the scheduler's file works as well
    assert _batch(*args, "--force", "--report", out / "report.json") == 0
    report = json.loads((out / "report.json").read_text())
    assert [t["status"] for t in report["trials"]] == ["done", "done"]


def test_unreachable_scheduler_exits_2(study, capsys):
    import dask

    # a port nothing listens on; Dask retries the connection for this long
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        assert (
            _batch(
                study / "raw" / "a.c3d",
                "-o",
                study / "out",
                "-t",
                study / "body.toml",
                "--scheduler",
                "tcp://127.0.0.1:9",
            )
            == 2
        )
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


def test_help_lists_the_step_options_of_label_and_fill(capsys):
    with pytest.raises(SystemExit):
        main(["batch", "--help"])
    out = capsys.readouterr().out
    assert all(opt in out for opt in ("--subjects", "--adapt", "--max-gap", "--method"))


def test_manifest_folder_and_trial_overrides(study, client, capsys):
    """Options inherited top -> folder -> trial reach the right trials."""
    from mocapkit.batch import read_manifest

    m = study / "study.toml"
    m.write_text(
        'inputs = ["raw"]\ntemplate = "body.toml"\nmethod = "spline"\n'
        'max-gap = 5\n[folder."s1"]\nmax_gap = 50\nsubjects = 1\n'
        '[trial."s1/b.trc"]\nfill = { method = "linear" }\nrate = 200.0\n'
    )
    man = read_manifest(m)
    a = man.options_for(Path("a.c3d"))
    b = man.options_for(Path("s1/b.trc"))
    assert a.label["template"] == [str(study / "body.toml")]
    assert a.fill == {"method": "spline", "max_gap": 5}
    assert b.fill == {"method": "linear", "max_gap": 50, "rate": 200.0}
    assert b.label["rate"] == 200.0 and b.label["subjects"] == 1
    # the command line's options override the manifest's defaults, not its sections
    assert (
        _batch(
            "--manifest",
            m,
            "-o",
            study / "out",
            "--scheduler",
            client.scheduler.address,
            "--max-gap",
            "7",
        )
        == 1
    )
    capsys.readouterr()
    from mocapkit.batch import read_batch_json

    recs = read_batch_json(study / "out" / "batch.json")
    a_rec = recs[str((study / "raw" / "a.c3d").resolve())]
    assert a_rec.status == "done" and a_rec.fill.gaps_left >= 1  # max-gap 7 < 30
