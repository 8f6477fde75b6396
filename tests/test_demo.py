"""`mocapkit demo` on the sample shipped in mocapkit.data (no ../shared/data needed): every
output reads back, and the printed accuracy is what labeled.c3d holds, recomputed here
from the corruption's own truth (point by point, not by the demo's position matching)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import mocapkit.data
from mocapkit.cli import main
from mocapkit.evaluate.labeling import corrupt
from mocapkit.io import read, read_frames
from mocapkit.template import build_template, read_template


def test_sample_ships_with_the_package():
    s = mocapkit.data.sample()
    assert set(s) == {"static", "motion"}
    names = {p.name for p in mocapkit.data.files()}
    assert {s["static"].name, s["motion"].name, "LICENSE-BTKData.txt", "README.md"} <= names
    assert sum(p.stat().st_size for p in mocapkit.data.files()) < 1_000_000
    static, motion = read(s["static"]), read(s["motion"])
    assert (static.n_frames, motion.n_frames) == (94, 315)
    assert static.n_markers == motion.n_markers == 35 and static.labels == motion.labels
    assert "Arnaud Barr" in (s["static"].parent / "LICENSE-BTKData.txt").read_text()


def _wrist_bar(trial, side: str) -> tuple[float, float]:
    """(median |WRA-ELB| - |WRB-ELB|, median signed volume of WRA, WRB, FIN, ELB)."""

    def at(name):
        return trial.positions[:, trial.labels.index(side + name)]

    a, b, fin, elb = at("WRA"), at("WRB"), at("FIN"), at("ELB")
    farther = np.linalg.norm(a - elb, axis=1) - np.linalg.norm(b - elb, axis=1)
    volume = np.einsum("ij,ij->i", np.cross(b - a, fin - a), elb - a)
    return float(np.nanmedian(farther)), float(np.nanmedian(volume))


def test_the_static_trials_left_wrist_bar_is_labeled_as_in_the_walk():
    """BTKData's static trial has LWRA and LWRB exchanged; the shipped copy does not
    (data/README.md): in both trials and on both arms the thumb-side marker is the one
    farther from the elbow, and the left arm's handedness mirrors the right's."""
    s = mocapkit.data.sample()
    for trial in (read(s["static"]), read(s["motion"])):
        (left_far, left_vol), (right_far, right_vol) = (_wrist_bar(trial, c) for c in "LR")
        assert left_far > 5 and right_far > 5
        assert np.sign(left_vol) == -np.sign(right_vol)


def _recount(out, motion, template):
    """right / wrong / missing of labeled.c3d from corrupt()'s truth: the true slot of
    every raw point, in the order raw.c3d stores them."""
    case = corrupt(motion, [template], seed=0)
    raw = read_frames(out / "raw.c3d")
    assert np.array_equal(raw.counts, case.data.counts)
    frame_of = np.repeat(np.arange(raw.n_frames), raw.counts)
    labeled = read(out / "labeled.c3d")
    names = list(template.marker_names)
    right = wrong = missing = 0
    for f in range(raw.n_frames):
        pts = raw.frame(f)
        slot = case.truth[frame_of == f]
        for m, name in enumerate(names):
            p = labeled.positions[f, labeled.labels.index(name)]
            if np.isnan(p).any():
                missing += int((slot == m).any())
                continue
            k = int(np.argmin(np.linalg.norm(pts - p, axis=1)))
            assert np.linalg.norm(pts[k] - p) < 1e-3  # every label holds a raw point
            if slot[k] == m:
                right += 1
            else:
                wrong += 1
    return right, wrong, missing, int((case.truth >= 0).sum())


def test_demo(tmp_path, capsys):
    out = tmp_path / "new" / "demo"  # created, parents too
    assert main(["demo", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in (
        "template.toml",
        "raw.c3d",
        "labeled.c3d",
        "subject.toml",
        "filled.c3d",
        "label.json",
        "fill.json",
        "view.html",
        "report.html",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    template = read_template(out / "template.toml")[0]
    # the subject's template, learned from the labeled walk (the report's links)
    assert set(read_template(out / "subject.toml")[0].marker_names) <= set(template.marker_names)
    s = mocapkit.data.sample()
    assert template.marker_names == build_template(read(s["static"]))[0].marker_names
    motion = read(s["motion"])
    for name in ("labeled.c3d", "filled.c3d"):
        t = read(out / name)
        assert t.n_frames == motion.n_frames
        assert set(template.marker_names) <= set(t.labels)
    filled = read(out / "filled.c3d")
    cols = [filled.labels.index(n) for n in template.marker_names]
    labeled = read(out / "labeled.c3d")
    assert np.isnan(filled.positions[:, cols]).sum() <= np.isnan(labeled.positions[:, cols]).sum()
    label_report = json.loads((out / "label.json").read_text())
    assert label_report["frames"] == motion.n_frames
    json.loads((out / "fill.json").read_text())
    for page in ("view.html", "report.html"):
        assert (out / page).read_text(encoding="utf-8").lstrip().lower().startswith("<!doctype")

    right, wrong, missing, points = _recount(out, motion, template)
    m = re.search(
        r"of ([\d,]+) marker points.*\n\s*right ([\d,]+) \([\d.]+ %\)\s+wrong "
        r"([\d,]+) \([\d.]+ %\)\s+missing ([\d,]+)",
        printed,
    )
    assert m, printed
    shown = [int(g.replace(",", "")) for g in m.groups()]
    assert shown == [points, right, wrong, missing]
    # issue 19's target (before issue 12's work: 0 of 10,365 points)
    assert right / points >= 0.995 and wrong / points <= 0.001, (right, wrong, points)
    for step in ("template", "raw", "label", "fill", "pages"):
        assert re.search(rf"\b{step}\s+[\d.]+ s", printed), step


def test_demo_default_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from mocapkit.cli import build_parser

    assert build_parser().parse_args(["demo"]).out_dir == "mocapkit-demo"


@pytest.mark.parametrize("argv", [["demo", "extra"]])
def test_demo_bad_arguments(argv):
    with pytest.raises(SystemExit):
        main(argv)


@pytest.mark.parametrize("units, per_mm", [("mm", 1.0), ("m", 1e-3)])
def test_score_labels_matches_points_in_the_files_units(make_trial, units, per_mm):
    """score_labels's 0.01 mm match is in the trial's units: in metres it was once 10 m,
    so every hidden marker counted as in the raw capture (bench_label_transfer's tennis
    serve: 86 % right by the file against 98.8 % by the labels)."""
    from mocapkit.evaluate.labeling import score_labels

    truth = make_trial(40, 100.0, seed=2)
    truth.positions = truth.positions * per_mm
    truth.units = units
    raw = truth.copy()
    raw.positions[:10, 0] = np.nan  # marker 0 hidden in 10 frames: not in the raw capture
    labeled = raw.copy()
    labeled.positions[10:20, 1] = np.nan  # marker 1 left unlabeled in 10 frames
    labeled.positions[20:25, 2] += 5.0 * per_mm  # marker 2 given a point 5 mm away: wrong
    names = truth.labels[:3]
    got = score_labels(labeled, truth, raw, names)
    assert got["points"] == 3 * 40 - 10
    assert (got["right"], got["wrong"], got["missing"]) == (110 - 10 - 5, 5, 10)
