"""`mocapkit identify`'s report counted from the output file (issue 12, "Honest reports"),
and near-symmetric instances labeled by one choice (default) or left (``--ambiguous
leave``)."""

from __future__ import annotations

import json
from itertools import combinations

import numpy as np
import pytest

from mocapkit.cli import main
from mocapkit.identify import Matcher, to_trial
from mocapkit.io import read, read_frames, write_pointcloud
from mocapkit.template import Link, Marker, Template, read_template, write_seed_links
from mocapkit.trial import PointCloudSequence

BOARDS = "graph-matching-cortex/input/Cotex/"


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else q @ np.diag([-1.0, 1.0, 1.0])


def _board(name: str, pose: np.ndarray) -> Template:
    names = [f"{name}_{k + 1}" for k in range(len(pose))]
    links = []
    for a, b in combinations(range(len(pose)), 2):
        d = float(np.linalg.norm(pose[a] - pose[b]))
        links.append(Link(names[a], names[b], d, d))
    return Template(name, [Marker(n) for n in names], links, tolerance=2.0)


def synthetic_boards(n_frames: int = 60, seed: int = 0):
    """A rectangle board ``Sym`` (relabeled by (1 2)(3 4) it fits every link: ambiguous in
    every frame) and a generic 5-marker board ``Gen``, moving slowly, with a ghost per
    frame; ``Gen`` loses one marker in frames 10-19 and all of them in frames 30-34."""
    rng = np.random.default_rng(seed)
    rect = np.array([[0, 0, 0], [100, 0, 0], [100, 60, 0], [0, 60, 0]], dtype=float)
    rect -= rect.mean(axis=0)
    gen = np.array([[0, 0, 0], [40, 0, 0], [0, 90, 0], [70, 60, 20], [20, 30, 60]], float)
    gen -= gen.mean(axis=0)
    templates = [_board("Sym", rect), _board("Gen", gen)]
    R0, R1 = _rotation(rng), _rotation(rng)
    frames = []
    for f in range(n_frames):
        spin = np.array(
            [
                [np.cos(0.01 * f), -np.sin(0.01 * f), 0],
                [np.sin(0.01 * f), np.cos(0.01 * f), 0],
                [0, 0, 1],
            ]
        )
        a = rect @ (spin @ R0).T + [3.0 * f, 0, 1000]
        b = gen @ (spin @ R1).T + [3.0 * f, 500, 1000]
        if 10 <= f < 20:
            b = b[1:]
        if 30 <= f < 35:
            b = b[:0]
        pts = np.concatenate([a, b, rng.uniform(-1000, 1000, (1, 3)) + [0, 0, 3000]])
        frames.append(pts[rng.permutation(len(pts))] + rng.normal(scale=0.1, size=pts.shape))
    return templates, PointCloudSequence.from_frames(frames, rate=100.0)


def output_figures(path, templates) -> dict:
    """The report's figures recomputed from the output file."""
    trial = read(path)
    have = np.isfinite(trial.positions).all(axis=2)
    whole, part = [], []
    per = {}
    for t in templates:
        cols = [trial.labels.index(n) for n in t.marker_names]
        w, p = have[:, cols].all(axis=1), have[:, cols].any(axis=1)
        whole.append(w)
        part.append(p)
        per[t.name] = (float(w.mean()), float(p.mean()))
    return {
        "all_whole": float(np.all(whole, axis=0).mean()),
        "all_partial": float(np.all(part, axis=0).mean()),
        "instances": per,
        "trial": trial,
    }


def run_identify(tmp_path, frames_path, links, rate, *extra) -> tuple[dict, str]:
    out = tmp_path / f"out{len(list(tmp_path.iterdir()))}.c3d"
    rep = tmp_path / f"rep{len(list(tmp_path.iterdir()))}.json"
    assert (
        main(
            [
                "identify",
                str(frames_path),
                "-t",
                str(links),
                "-o",
                str(out),
                "--rate",
                str(rate),
                "--report",
                str(rep),
                *extra,
            ]
        )
        == 0
    )
    return json.loads(rep.read_text()), out


def assert_report_is_output(report: dict, fig: dict) -> None:
    assert report["all_identified"] == pytest.approx(fig["all_whole"], abs=1e-12)
    assert report["all_partial"] == pytest.approx(fig["all_partial"], abs=1e-12)
    assert set(report["instances"]) == set(fig["instances"])
    for name, (w, p) in fig["instances"].items():
        inst = report["instances"][name]
        assert inst["whole"] == pytest.approx(w, abs=1e-12)
        assert inst["partial"] == pytest.approx(p, abs=1e-12)
        assert inst["complete"] == inst["whole"] and inst["identified"] == inst["partial"]


def _flips(positions: np.ndarray) -> int:
    """Frames in which some marker lies nearer another marker's last position than its
    own (labels exchanged)."""
    a, b = positions[1:], positions[:-1]
    d = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=3)
    own = np.einsum("fmm->fm", d).copy()
    m = np.arange(d.shape[1])
    d[:, m, m] = np.inf
    other = np.nan_to_num(d, nan=np.inf).min(axis=2)
    return int((other < np.nan_to_num(own, nan=-1.0)).any(axis=1).sum())


def test_synthetic_report_equals_output_and_ambiguous_default(tmp_path):
    templates, seq = synthetic_boards()
    frames, links = tmp_path / "frames.txt", tmp_path / "links.txt"
    write_pointcloud(seq, frames)
    write_seed_links(templates, links)
    read_back = read_template(links)
    assert [t.marker_names for t in read_back] == [t.marker_names for t in templates]

    labeled, out = run_identify(tmp_path, frames, links, 100)
    fig = output_figures(out, read_back)
    assert_report_is_output(labeled, fig)
    # seed tables keep their marker names (no "Sym:" prefix)
    assert fig["trial"].labels[:9] == [n for t in templates for n in t.marker_names]
    # Gen: whole except frames 10-19 (one marker hidden) and 30-34 (all hidden, not
    # "identified" there)
    assert labeled["instances"]["Gen"]["whole"] == pytest.approx(45 / 60)
    assert labeled["instances"]["Gen"]["partial"] == pytest.approx(55 / 60)
    assert labeled["all_partial"] == pytest.approx(55 / 60)
    # the symmetric board: labeled by one choice, kept from frame to frame, flagged
    sym = labeled["instances"]["Sym"]
    assert sym["whole"] == 1.0 and len(sym["ambiguous_frames"]) == 60
    cols = [fig["trial"].labels.index(n) for n in read_back[0].marker_names]
    assert _flips(fig["trial"].positions[:, cols]) == 0
    assert all("ambiguous" in fl for fl in labeled["frame_flags"])
    assert labeled["instances"]["Gen"]["ambiguous_frames"] == []

    left, out2 = run_identify(tmp_path, frames, links, 100, "--ambiguous", "leave")
    fig2 = output_figures(out2, read_back)
    assert_report_is_output(left, fig2)
    assert left["ambiguous"] == "leave" and labeled["ambiguous"] == "label"
    # "leave" is the identification as it was: the ambiguity check's markers unlabeled
    seq_back = read_frames(frames, rate=100.0)
    matcher = Matcher(read_back)
    before = to_trial(seq_back, matcher.identify_sequence(seq_back), matcher)
    np.testing.assert_allclose(fig2["trial"].positions[:, :9], before.positions[:, :9], atol=1e-3)
    assert set(left["instances"]["Sym"]["ambiguous_frames"]) <= set(sym["ambiguous_frames"])


def test_an_instance_with_no_markers_is_not_identified(tmp_path):
    templates, seq = synthetic_boards(n_frames=20)
    frames, links = tmp_path / "frames.txt", tmp_path / "links.txt"
    write_pointcloud(seq, frames)
    write_seed_links(templates[1:], links)
    rep, out = run_identify(tmp_path, frames, links, 100, "--instances", "2")
    trial = read(out)
    assert rep["instances"]["Gen2"]["partial"] == 0.0
    assert rep["all_identified"] == 0.0 and rep["all_partial"] == 0.0
    cols = [trial.labels.index(f"Gen2:{n}") for n in templates[1].marker_names]
    assert np.isnan(trial.positions[:, cols]).all()


@pytest.mark.parametrize("rate", [60, 100])
def test_8board_report_equals_output(tmp_path, data, rate):
    frames = data(BOARDS + "8Board1.txt")
    table = data(BOARDS + "8Board_marker_templates.txt")
    converted = tmp_path / "boards.toml"
    assert main(["template", "convert", str(table), str(converted)]) == 0
    templates = read_template(converted)
    labeled, out = run_identify(tmp_path, frames, converted, rate)
    fig = output_figures(out, templates)
    assert_report_is_output(labeled, fig)
    assert fig["trial"].labels[:4] == ["Board4_1_1", "Board4_1_2", "Board4_1_3", "Board4_1_4"]
    # Board4_2_1 and Board5_4_2 have one link each in the table: never placed without a
    # reference pose, so those boards are never whole and the report says so
    assert labeled["instances"]["Board4_2"]["whole"] == 0.0
    assert labeled["all_identified"] == 0.0
    # the near-symmetric Board5_4 is labeled (and flagged) where "leave" drops it
    left, out2 = run_identify(tmp_path, frames, converted, rate, "--ambiguous", "leave")
    assert_report_is_output(left, output_figures(out2, templates))
    amb = labeled["instances"]["Board5_4"]["ambiguous_frames"]
    assert len(amb) > 0.5 * labeled["frames"]
    assert labeled["instances"]["Board5_4"]["partial"] >= left["instances"]["Board5_4"]["partial"]
    assert labeled["all_partial"] >= left["all_partial"]


def test_identify_holds_a_processed_trials_model_outputs_out_and_writes_them_back(data, tmp_path):
    """`identify` on pycgm's processed static trial: its computed points (angles, forces,
    moments, powers, segment axes, joint centres: 102 of 141 channels) are no
    candidates, and the output holds each of them under its name, as it was."""
    folder = "pycgm/SampleData/ROM/"
    trial_path = data(folder + "Sample_Static.c3d")
    out, report = tmp_path / "id.c3d", tmp_path / "id.json"
    args = ["identify", str(trial_path), "-t", str(data(folder + "Sample_SM.vsk"))]
    assert main([*args, "-o", str(out), "--report", str(report)]) == 0
    assert json.loads(report.read_text())["model_outputs_held"] >= 100  # measured 102
    given, written = read(trial_path), read(out)
    for name in given.source["model_outputs"]:
        np.testing.assert_array_equal(
            written.positions[:, written.labels.index(name)],
            given.positions[:, given.labels.index(name)],
        )
