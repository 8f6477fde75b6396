"""benchmarks/bench_label_transfer.py runs and prints the JSON it promises (one tiny case,
60 frames), so that the script cannot rot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _data import DATA
from mocapkit.evaluate.labeling import corrupt
from mocapkit.template import build_template

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_label_transfer.py"
STATIC = "btkdata/Input/C3DSamples/PiG/PiG_Calibration3_FF.c3d"  # of the shared data folder
MOTION = "btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF.c3d"

CASE_KEYS = {
    "case",
    "protocol",
    "template_source",
    "target",
    "mode",
    "frames",
    "markers",
    "right",
    "wrong",
    "labeled_points",
    "seconds",
    "fps",
    "peak_rss_mb",
    "error",
    "template_only_markers",
    "target_only_markers",
    "stage",
}
SUMMARY_KEYS = {"target", "runs", "scored", "failed", "failed_cases", "meets_target"}


def test_one_tiny_case_prints_strict_json(data):
    data(STATIC)  # skips without them, fails if they changed
    data(MOTION)
    if DATA != ROOT.parent / "shared" / "data":
        pytest.skip(f"the script reads ../shared/data only, not {DATA}")
    proc = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--protocol",
            "a",
            "--cases",
            "PiG_Calibration3_FF",
            "--max-frames",
            "60",
            "--extras",
            "",
            "--timeout",
            "300",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout, parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    assert out["benchmark"] == "label_transfer"
    assert out["git"]["commit"]
    assert out["settings"]["max_frames"] == 60
    assert out["settings"]["label_options"] == {}
    rows = out["cases"]
    assert [r["mode"] for r in rows] == ["shuffle", "fragment"]
    for r in rows:
        assert CASE_KEYS <= set(r), CASE_KEYS - set(r)
        assert r["protocol"] == "a"
        assert r["peak_rss_mb"] > 0
        if r["error"] is None:  # the labeler may fail: that is a figure, not a test error
            assert r["frames"] == 60 and r["markers"] >= 3
            assert 0.0 <= r["right"] <= 1.0 and 0.0 <= r["wrong"] <= 1.0
            assert r["fps"] > 0
            # the figures equal what the written output holds (C3D written, read back,
            # scored by position)
            assert r["file"]["right_rate"] == pytest.approx(r["right"], abs=1e-9)
            assert r["file"]["wrong_rate"] == pytest.approx(r["wrong"], abs=1e-9)
        else:
            assert isinstance(r["error"], str) and "\n" not in r["error"]
    assert SUMMARY_KEYS <= set(out["summary"]["a"])
    assert out["summary"]["a"]["runs"] == 2


def test_fragment_range_keeps_fragments_in_range_and_defaults_unchanged():
    from mocapkit.trial import Trial

    rng = np.random.default_rng(0)
    t = np.arange(400)[:, None, None] / 100.0
    base = rng.uniform(-300, 300, size=(1, 24, 3))
    w = rng.uniform(0.5, 3.0, size=(1, 24, 3))
    phase = rng.uniform(0, 6, size=(1, 24, 3))
    pos = base + 50.0 * np.sin(w * t + phase)  # every marker moves on its own
    trial = Trial(pos, [f"M{k}" for k in range(24)], rate=100.0, units="mm")
    tpl = build_template(trial)
    a = corrupt(trial, tpl, mode="fragment", seed=3)
    b = corrupt(trial, tpl, mode="fragment", seed=3, fragment_range=None)
    assert np.array_equal(a.truth, b.truth)  # the default path is unchanged
    assert np.array_equal(np.isnan(a.data.positions), np.isnan(b.data.positions))
    c = corrupt(trial, tpl, mode="fragment", seed=3, fragment_range=(20, 200))
    observed = ~c.data.missing
    owner = np.full(observed.shape, -2)
    owner[observed] = c.truth
    lengths, ghosts = [], 0
    for ch in range(observed.shape[1]):
        col = np.concatenate([[0], observed[:, ch].astype(np.int8), [0]])
        edges = np.flatnonzero(np.diff(col))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            if owner[s, ch] >= 0:
                if e < len(observed):  # the last frame may cut one short
                    lengths.append(e - s)
            else:
                ghosts += 1
    assert lengths and min(lengths) >= 20 and max(lengths) <= 200
    assert ghosts >= 50
    hidden = 24 - (c.truth >= 0).sum() / 400
    assert 2.0 < hidden < 9.0  # about 5 markers hidden per frame
