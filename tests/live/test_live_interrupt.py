"""Ctrl-C: `mocapkit live`, in its own process, stops cleanly on SIGINT and writes its
-o output whole (atomically: no partial or temporary file is left beside it)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mocapkit.io import read, write
from mocapkit.template import write_template


def _ignoring_sigint() -> None:
    """As a background job of a script (or nohup, a CI runner) starts: SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start(args: list[str], ignored: bool = False) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mocapkit.cli", *args],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=_ignoring_sigint if ignored else None,
    )


@pytest.mark.parametrize("ignored", [False, True], ids=["plain", "started-ignoring-sigint"])
def test_ctrl_c_writes_the_output_atomically(synthetic, tmp_path, ignored):
    """``ignored``: started with SIGINT ignored, it still stops on it (it hung until
    killed: a CI runner's background job)."""
    trial, templates = synthetic
    capture, tpath = tmp_path / "capture.trc", tmp_path / "t.toml"
    write(trial, capture)
    write_template(templates, tpath)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out, rep = out_dir / "live.c3d", out_dir / "live.json"
    out.write_bytes(b"an older file, replaced whole")
    replay = _start(["replay", str(capture), "--port", "0", "--rate", "200", "--loop"])
    live = None
    try:
        port = re.search(r"qtm://127\.0\.0\.1:(\d+)", replay.stderr.readline()).group(1)
        live = _start(
            [
                "live",
                f"qtm://127.0.0.1:{port}",
                "-t",
                str(tpath),
                "-o",
                str(out),
                "--report",
                str(rep),
            ],
            ignored,
        )
        assert "publishing" not in (line := live.stderr.readline()) and "labeling" in line
        time.sleep(2.0)  # frames stream (the replay loops: the stream never ends)
        assert live.poll() is None
        live.send_signal(signal.SIGINT)
        _, err = live.communicate(timeout=60)
    finally:
        for proc in (live, replay):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert live.returncode == 0, err
    assert "stopped by Ctrl-C" in err and "Traceback" not in err
    assert sorted(p.name for p in out_dir.iterdir()) == ["live.c3d", "live.json"]
    report = json.loads(rep.read_text())
    assert report["end"] == "interrupted" and report["frames_labeled"] > 100
    got = read(out)  # a whole C3D
    assert got.n_frames == report["frames_labeled"] + report["frames_dropped"]
    assert got.rate == 200.0
    labeled = ~np.isnan(got.positions[:, : len(templates[0].marker_names), 0])
    assert labeled.mean() > 0.5
