"""`mocapkit report`: coverage and gaps against an independent count on real files, link
statistics, suspected swaps, fill methods, strict JSON, batch folders."""

from __future__ import annotations

import json
import subprocess
import sys

import ezc3d
import numpy as np
import pytest

import mocapkit.io
from mocapkit.template import build_template
from mocapkit.trial import is_unlabeled, split_subject
from mocapkit.view import trial_links
from mocapkit.view._quality import quality_report

C3D_FILES = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF_N18.c3d",
    "mocaprecovery/data/03_rolling.c3d",
    "btkdata/Input/C3DSamples/c3d.org/sample01/Eb015pr.c3d",
]
TRC_FILE = "btkdata/Input/TRCSamples/Gait.trc"
TENNIS = "kineticstoolkit/data/kinematics_tennis_serve.c3d"


def _runs(missing: list[bool]) -> list[tuple[int, int]]:
    """Runs of True, by walking the list."""
    out, start = [], None
    for f, m in enumerate(missing + [False]):
        if m and start is None:
            start = f
        elif not m and start is not None:
            out.append((start, f - start))
            start = None
    return out


def _count_c3d(path) -> dict[str, tuple[float, list]]:
    """Coverage and gaps per labeled marker straight from ezc3d: a sample is missing when
    its residual is negative, a coordinate is NaN, or it sits exactly at (0, 0, 0)."""
    c = ezc3d.c3d(str(path))
    pts = c["data"]["points"]
    res = c["data"]["meta_points"]["residuals"][0]
    point = c["parameters"]["POINT"]
    labels = list(point["LABELS"]["value"])
    k = 2
    while len(labels) < pts.shape[1] and f"LABELS{k}" in point:
        labels += list(point[f"LABELS{k}"]["value"])
        k += 1
    out = {}
    for m in range(pts.shape[1]):
        name = labels[m].strip()
        if is_unlabeled(split_subject(name)[1]) or name in out:
            continue
        miss = [
            bool(res[m, f] < 0 or np.isnan(pts[:3, m, f]).any() or (pts[:3, m, f] == 0).all())
            for f in range(pts.shape[2])
        ]
        out[name] = (1 - sum(miss) / len(miss), _runs(miss))
    return out


def _count_trc(path) -> dict[str, tuple[float, list]]:
    """The same from the TRC text: a sample is missing when a cell is blank or NaN."""
    lines = path.read_text().splitlines()
    names = [s.strip() for s in lines[3].split("\t")[2::3]]
    rows = [line.split("\t") for line in lines[5:] if line.strip()]
    out = {}
    for m, name in enumerate(names):
        if not name:
            continue
        miss = []
        for r in rows:
            cells = [c.strip() for c in r[2 + 3 * m : 5 + 3 * m]]
            miss.append(len(cells) < 3 or any(c in ("", "nan", "NaN") for c in cells))
        out[name] = (1 - sum(miss) / len(miss), _runs(miss))
    return out


def _report(path, **kwargs):
    trial = mocapkit.io.read(path)
    return trial, quality_report(trial, trial_links(trial, learn=False), **kwargs)


def _compare(expected: dict, report) -> None:
    got = report.to_dict()["markers"]
    assert set(got) == set(expected)
    for name, (coverage, gaps) in expected.items():
        assert got[name]["coverage"] == pytest.approx(coverage, abs=1e-12), name
        assert [tuple(g[:2]) for g in got[name]["gaps"]] == gaps, name
        assert all(g[2] is None for g in got[name]["gaps"])  # nothing filled


@pytest.mark.parametrize("rel", C3D_FILES)
def test_coverage_and_gaps_match_an_independent_count_c3d(data, rel):
    path = data(rel)
    _, report = _report(path)
    _compare(_count_c3d(path), report)


def test_coverage_and_gaps_match_an_independent_count_trc(data):
    path = data(TRC_FILE)
    _, report = _report(path)
    _compare(_count_trc(path), report)


def test_filled_gaps_carry_their_method(body_trial):
    t = body_trial.copy()
    t.positions[100:110, 2] = np.nan
    t.positions[200:203, 4] = np.nan
    from mocapkit.fill import fill

    filled, rep = fill(t, method="auto")
    q = quality_report(filled, trial_links(filled), fill_report=rep)
    m = q.to_dict()["markers"]
    assert m["S0M2"]["coverage"] == pytest.approx(1 - 10 / t.n_frames)
    ((start, length, method),) = m["S0M2"]["gaps"]
    assert (start, length) == (100, 10)
    chosen = {(g["label"], g["start"]): g["method"] for g in rep["filled"]}
    assert method == chosen[("S0M2", 100)]
    assert q.summary["gaps_filled"] == 2 and q.summary["gaps_unfilled"] == 0
    # without the fill report, the log's method
    q = quality_report(filled, trial_links(filled))
    assert q.to_dict()["markers"]["S1M0"]["gaps"] == [[200, 3, "auto"]]


def test_link_statistics(body_trial):
    t = body_trial.copy()
    links = trial_links(t, build_template(t))
    q = quality_report(t, links)
    assert q.links and all(k.frames_out_of_range == 0 for k in q.links)
    # stretch one marker away for 20 frames: its links leave their ranges there
    t.positions[50:70, 0] += 80.0
    q = quality_report(t, links)
    out = [k for k in q.links if k.frames_out_of_range]
    assert out and all("S0M0" in (k.a, k.b) for k in out)
    assert all(k.frames_out_of_range == 20 for k in out)
    assert max(k.p99_dev_mm for k in out) > 40


def _swapped(trial, a: str, b: str, f0: int, f1: int):
    t = trial.copy()
    i, j = t.labels.index(a), t.labels.index(b)
    t.positions[f0:f1, [i, j]] = t.positions[f0:f1, [j, i]]
    return t


def test_suspected_swap_found_synthetic(body_trial):
    links = trial_links(body_trial, build_template(body_trial))
    assert quality_report(body_trial, links).swaps == []
    a, b = body_trial.labels[links.pairs[0, 0]], body_trial.labels[links.pairs[0, 1]]
    q = quality_report(_swapped(body_trial, a, b, 120, 160), links)
    hits = [s for s in q.swaps if set(s.markers) == {a, b}]
    assert hits and hits[0].frame == 120 and hits[0].frames == 40
    assert q.to_dict()["swaps"][0]["markers"] == sorted([a, b], key=body_trial.labels.index)


def test_suspected_swap_found_real(data):
    trial = mocapkit.io.read(data(TENNIS))
    links = trial_links(trial, build_template(trial))
    assert quality_report(trial, links).swaps == []
    t = _swapped(trial, "Derrick:LKNE", "Derrick:RKNE", 400, 450)
    swaps = quality_report(t, links).swaps
    knees = [s for s in swaps if set(s.markers) == {"Derrick:LKNE", "Derrick:RKNE"}]
    assert knees and knees[0].frame == 400 and knees[0].frames == 50


def _strict(text: str):
    def refuse(x):
        raise ValueError(f"not strict JSON: {x}")

    return json.loads(text, parse_constant=refuse)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "mocapkit.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_report(data, tmp_path):
    src = data(C3D_FILES[0])
    out, js = tmp_path / "r.html", tmp_path / "r.json"
    res = _cli("report", src, "-o", out, "--json", js)
    assert res.returncode == 0, res.stderr
    d = _strict(js.read_text())
    assert {"markers", "links", "swaps", "summary"} <= set(d)
    assert all(
        {"a", "b", "median_mm", "p99_dev_mm", "frames_out_of_range"} <= set(k) for k in d["links"]
    )
    assert all(set(v) >= {"coverage", "gaps"} for v in d["markers"].values())
    text = out.read_text()
    assert text.count("data:image/png;base64,") >= 2  # coverage and link plots
    assert "http://" not in text and "https://" not in text


def test_cli_report_bad_input(tmp_path):
    bad = tmp_path / "bad.trc"
    bad.write_text("nonsense\n")
    res = _cli("report", bad, "-o", tmp_path / "r.html")
    assert res.returncode == 2 and "bad.trc" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    folder = tmp_path / "nobatch"
    folder.mkdir()
    res = _cli("report", folder, "-o", tmp_path / "r.html")
    assert res.returncode == 2 and "batch.json" in res.stderr


def test_cli_report_batch_folder(body_trial, tmp_path):
    outdir = tmp_path / "out"
    outdir.mkdir()
    mocapkit.io.write(body_trial, outdir / "a.trc")
    batch = {
        "trials": [
            {"input": "in/a.trc", "output": str(outdir / "a.trc"), "status": "done"},
            {"input": "in/b.trc", "output": None, "status": "failed", "error": "bad"},
        ],
        "summary": {},
    }
    (outdir / "batch.json").write_text(json.dumps(batch))
    js = tmp_path / "b.json"
    res = _cli("report", outdir, "-o", tmp_path / "b.html", "--json", js)
    assert res.returncode == 0, res.stderr
    d = _strict(js.read_text())
    assert d["summary"]["reported"] == 1 and len(d["trials"]) == 2
    assert d["trials"][0]["summary"]["frames"] == body_trial.n_frames
