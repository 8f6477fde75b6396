"""Reference poses learned from frames, labeled output and the ``identify`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import place, random_rotation, rigid_template
from mocapkit.cli import main
from mocapkit.errors import MocapkitError
from mocapkit.identify import Matcher, estimate_reference, identify_frames, rigid_align
from mocapkit.io import read, write_pointcloud
from mocapkit.template import write_seed_links
from mocapkit.trial import PointCloudSequence


def _links_only(tpl):
    out = rigid_template(tpl.n_markers, seed=0)
    out.links, out.reference, out.rigid_groups = tpl.links, None, []
    out.name = tpl.name
    out.markers = tpl.markers
    return out


def _frames(templates, n_frames=40, seed=0, ghosts=2):
    rng = np.random.default_rng(seed)
    frames = []
    for f in range(n_frames):
        parts = [place(t, rng, offset=(600.0 * k, 5.0 * f, 0.0)) for k, t in enumerate(templates)]
        parts.append(rng.uniform(-300, 1500, (ghosts, 3)) + [0, 0, 900])
        pts = np.concatenate(parts)
        frames.append(pts[rng.permutation(len(pts))])
    return PointCloudSequence.from_frames(frames)


def test_rigid_align_recovers_a_transform():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 3)) * 50
    R = random_rotation(rng)
    R_hat, t_hat = rigid_align(x, x @ R.T + [1.0, 2.0, 3.0])
    assert np.allclose(R_hat, R) and np.allclose(t_hat, [1.0, 2.0, 3.0])


def test_estimate_reference_learns_the_pose_and_enables_the_mirror_check():
    truth = [rigid_template(5, seed=1, name="A"), rigid_template(6, seed=2, name="B")]
    seq = _frames(truth)
    learned = estimate_reference(seq, [_links_only(t) for t in truth], n_frames=30)
    for t, l in zip(truth, learned, strict=True):
        d_true = np.linalg.norm(t.reference[:, None] - t.reference[None], axis=2)
        d_learned = np.linalg.norm(l.reference[:, None] - l.reference[None], axis=2)
        assert np.abs(d_true - d_learned).max() < 0.5
        assert l.rigid_groups == [l.marker_names] and l.extra["reference_frames"] == 30
        # same handedness as the truth: a proper rotation maps one onto the other
        R, _ = rigid_align(l.reference, t.reference)
        assert np.linalg.det(R) > 0 and np.allclose(
            l.reference @ R.T, t.reference - t.reference.mean(0), atol=0.5
        )
    rng = np.random.default_rng(3)
    mirrored = place(truth[1], rng, mirror=True)
    assert Matcher([learned[1]]).identify(mirrored).instances == []
    with pytest.raises(MocapkitError, match="complete"):
        estimate_reference(seq, rigid_template(6, seed=9, name="C"), n_frames=5)


def test_identify_frames_keeps_every_point():
    truth = [rigid_template(5, seed=1, name="A"), rigid_template(5, seed=4, name="B")]
    seq = _frames(truth, n_frames=12, ghosts=3)
    trial, report = identify_frames(seq, truth)
    assert trial.labels[:10] == truth[0].marker_names + truth[1].marker_names
    assert trial.labels[10:] == ["*0", "*1", "*2"]
    assert (~trial.missing).sum() == len(seq.points)  # no point lost, none duplicated
    assert report["all_identified"] == 1.0 and report["instances"]["A"]["complete"] == 1.0
    assert trial.log[-1]["step"] == "identify"
    # several instances get a Name: prefix per instance
    trial2, report2 = identify_frames(seq, truth[:1], instances=2)
    assert trial2.labels[:2] == ["A:A_0", "A:A_1"] and trial2.labels[5] == "A2:A_0"
    assert report2["instances"]["A2"]["identified"] == 0.0
    assert all("instances_missing" in f for f in report2["frame_flags"])


def test_cli_identify(tmp_path):
    truth = [rigid_template(4, seed=6, name="Board")]
    seq = _frames(truth, n_frames=8, ghosts=1)
    frames, links = tmp_path / "frames.txt", tmp_path / "links.txt"
    write_pointcloud(seq, frames)
    write_seed_links(truth, links)
    out, report = tmp_path / "out.trc", tmp_path / "report.json"
    assert (
        main(
            [
                "identify",
                str(frames),
                "-t",
                str(links),
                "-o",
                str(out),
                "--report",
                str(report),
                "--tolerance",
                "2",
                "--rate",
                "100",
            ]
        )
        == 0
    )
    trial = read(out)
    assert trial.n_frames == 8 and not trial.missing[:, :4].any()
    rep = json.loads(report.read_text())
    assert rep["instances"]["Board"]["identified"] == 1.0
    assert set(rep["timing"]) >= {"median_ms", "p95_ms", "engine"}
    assert (
        main(
            [
                "identify",
                str(tmp_path / "absent.txt"),
                "-t",
                str(links),
                "-o",
                str(out),
                "--rate",
                "100",
            ]
        )
        == 2
    )
