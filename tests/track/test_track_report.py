"""`mocapkit label`'s report counted from the output file (issue 12, "Honest reports"):
``rf`` (every instance whole), ``all_partial`` and per instance, and seed-table marker
names kept as ``identify`` writes them."""

from __future__ import annotations

import json
from itertools import combinations

import numpy as np
import pytest

from mocapkit.cli import main
from mocapkit.io import read, write_pointcloud
from mocapkit.template import Link, Marker, Template, read_template, write_seed_links
from mocapkit.trial import PointCloudSequence

BOARDS = "graph-matching-cortex/input/Cotex/"


def _board(name: str, pose: np.ndarray) -> Template:
    names = [f"{name}_{k + 1}" for k in range(len(pose))]
    links = [
        Link(
            names[a],
            names[b],
            float(np.linalg.norm(pose[a] - pose[b])),
            float(np.linalg.norm(pose[a] - pose[b])),
        )
        for a, b in combinations(range(len(pose)), 2)
    ]
    return Template(name, [Marker(n) for n in names], links, tolerance=2.0)


def synthetic_boards(n_frames: int = 120):
    """Two boards moving smoothly; board B loses marker 1 in frames 40-59 and everything
    in frames 80-89."""
    rng = np.random.default_rng(1)
    a = np.array([[0, 0, 0], [110, 5, 0], [95, 70, 10], [-10, 55, 5]], dtype=float)
    b = np.array([[0, 0, 0], [40, 0, 0], [0, 90, 0], [70, 60, 20], [20, 30, 60]], dtype=float)
    templates = [_board("A", a - a.mean(0)), _board("B", b - b.mean(0))]
    frames = []
    for f in range(n_frames):
        c, s = np.cos(0.02 * f), np.sin(0.02 * f)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        pa = templates_pose(a) @ R.T + [2.0 * f, 0, 1000]
        pb = templates_pose(b) @ R.T + [2.0 * f, 400, 1000]
        if 40 <= f < 60:
            pb = pb[1:]
        if 80 <= f < 90:
            pb = pb[:0]
        pts = np.concatenate([pa, pb]) + rng.normal(scale=0.1, size=(len(pa) + len(pb), 3))
        frames.append(pts[rng.permutation(len(pts))])
    return templates, PointCloudSequence.from_frames(frames, rate=100.0)


def templates_pose(x: np.ndarray) -> np.ndarray:
    return x - x.mean(axis=0)


def figures(path, templates) -> dict:
    trial = read(path)
    have = np.isfinite(trial.positions).all(axis=2)
    whole, part, per = [], [], {}
    for t in templates:
        cols = [trial.labels.index(n) for n in t.marker_names]
        w, p = have[:, cols].all(axis=1), have[:, cols].any(axis=1)
        whole.append(w)
        part.append(p)
        per[t.name] = (float(w.mean()), float(p.mean()))
    return {
        "rf": float(np.all(whole, 0).mean()),
        "all_partial": float(np.all(part, 0).mean()),
        "instances": per,
        "labels": trial.labels,
    }


def run_label(tmp_path, frames, links, rate, tag="") -> tuple[dict, dict]:
    out, rep = tmp_path / f"label{tag}.c3d", tmp_path / f"label{tag}.json"
    assert (
        main(
            [
                "label",
                str(frames),
                "-t",
                str(links),
                "-o",
                str(out),
                "--rate",
                str(rate),
                "--report",
                str(rep),
            ]
        )
        == 0
    )
    return json.loads(rep.read_text()), figures(out, read_template(links))


def assert_report_is_output(report: dict, fig: dict) -> None:
    assert report["rf"] == pytest.approx(fig["rf"], abs=1e-12)
    assert report["all_partial"] == pytest.approx(fig["all_partial"], abs=1e-12)
    assert set(report["instances"]) == set(fig["instances"])
    for name, (w, p) in fig["instances"].items():
        assert report["instances"][name]["whole"] == pytest.approx(w, abs=1e-12)
        assert report["instances"][name]["partial"] == pytest.approx(p, abs=1e-12)
    assert report["rf_instances"] == pytest.approx([w for w, _ in fig["instances"].values()])


def test_synthetic_label_report_equals_output(tmp_path):
    templates, seq = synthetic_boards()
    frames, links = tmp_path / "frames.txt", tmp_path / "links.txt"
    write_pointcloud(seq, frames)
    write_seed_links(templates, links)
    rep, fig = run_label(tmp_path, frames, links, 100)
    assert_report_is_output(rep, fig)
    assert fig["instances"]["B"][1] == pytest.approx(110 / 120, abs=0.02)
    assert fig["instances"]["B"][0] <= 90 / 120 + 1e-9
    assert rep["rf"] <= 90 / 120 + 1e-9 and rep["all_partial"] < 1.0
    # the seed table's names, as identify writes them (no "A:" prefix)
    out = tmp_path / "identify.c3d"
    assert main(["identify", str(frames), "-t", str(links), "-o", str(out), "--rate", "100"]) == 0
    names = [n for t in read_template(links) for n in t.marker_names]
    assert fig["labels"][: len(names)] == names == read(out).labels[: len(names)]


@pytest.mark.parametrize("rate", [30, 60, 100])
def test_8board_label_report_equals_output(tmp_path, data, rate):
    frames = data(BOARDS + "8Board1.txt")
    table = data(BOARDS + "8Board_marker_templates.txt")
    converted = tmp_path / "boards.toml"
    assert main(["template", "convert", str(table), str(converted)]) == 0
    rep, fig = run_label(tmp_path, frames, converted, rate, tag=str(rate))
    assert_report_is_output(rep, fig)
    assert fig["labels"][:2] == ["Board4_1_1", "Board4_1_2"]
    assert all(isinstance(v["ambiguous_frames"], list) for v in rep["instances"].values())
    # tracking does not hinge on the stated rate: at 60 Hz (the seed paper's) two boards
    # once took each other's points early on and stayed partial for the whole trial (0 %
    # of frames with all 8 whole, 2486 frames); anchored identification on wrong labels
    # cannot complete them, a fresh one does (Recovery._unstick)
    assert rep["rf"] >= {30: 0.92, 60: 0.99, 100: 0.996}[rate]
