"""A trial that runs out of memory under `mocapkit batch --memory-limit`: Dask's nanny
kills its worker (over 95 % of the limit) on every try, the trial is recorded as failed
with a one-line error that says so, the other trials finish, and the exit code is 1.

The worker memory (RSS, MiB) this relies on, measured on a 2-process LocalCluster: an
idle worker ~138, after labeling and filling a 300- or 400-frame trial ~145; labeling the
60,000-frame trial peaks ~800 (reading it alone takes +240 steady, +320 at peak). With
--memory-limit 350MB the nanny kills at 95 %, ~317 MiB: ~170 above the small trials and
~480 below the big one, which crosses the limit within about a second of every try."""

from __future__ import annotations

import json

import dask
from batch_testutil import gappy_trial

import mocapkit.io as mio
from mocapkit.cli import main

BIG_FRAMES = 60000  # 19 MB of C3D; a C3D's header holds at most 65535 frames


def test_out_of_memory_trial_is_recorded_others_finish(study, capsys):
    raw, out = study / "raw", study / "out"
    big = raw / "big.c3d"
    mio.write(gappy_trial(BIG_FRAMES, 7), big)
    good = [raw / "a.c3d", raw / "s1" / "b.trc"]
    argv = [*good, big, "-o", out, "-t", study / "body.toml", "--workers", 2]
    argv += ["--memory-limit", "350MB", "--method", "spline"]
    assert main(["batch", *map(str, argv)]) == 1
    err = capsys.readouterr().err
    failures = [line for line in err.splitlines() if line.startswith("mocapkit batch:")]
    assert len(failures) == 1 and str(big) in failures[0], err
    assert "2 done" in err and "1 failed" in err
    doc = json.loads((out / "batch.json").read_text())
    recs = {t["input"]: t for t in doc["trials"]}
    lost = recs[str(big)]
    assert lost["status"] == "failed" and lost["output"] == str(out / "big.c3d")
    tries = dask.config.get("distributed.scheduler.allowed-failures") + 1
    assert lost["error"] == (
        f"{big}: out of memory: its worker went over the memory limit and was killed "
        f"({tries} tries)"
    )
    assert not (out / "big.c3d").exists()
    for src, rel in zip(good, ("a.c3d", "s1/b.trc"), strict=True):
        rec = recs[str(src)]
        assert rec["status"] == "done" and rec["error"] is None, rec
        assert rec["label"]["labeled_points"] > 0 and (out / rel).is_file()
    s = doc["summary"]
    assert (s["total"], s["done"], s["failed"], s["pending"]) == (3, 2, 1, 0)
