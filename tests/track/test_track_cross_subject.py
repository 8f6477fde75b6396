"""Labeling a subject with a template learned on another one (issue #5): plates found by
parts, template calibrated to the subject (``label(adapt=...)``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocapkit.evaluate.labeling import corrupt, name_metrics, rescaled_subject, truth_names
from mocapkit.identify import identify, identify_by_parts
from mocapkit.io import read
from mocapkit.template import build_template
from mocapkit.track import adapt_template, label
from mocapkit.trial import Trial

AML = "auto-marker-label/data/"  # of the shared data folder (the `data` fixture)

# segment: parent, joint offset in the parent (m), swing axis, amplitude (rad), frequency
SEGMENTS = {
    "pelvis": (None, (0.0, 0.0, 1.0), (0.3, 0.2, 1), 0.3, 0.8),
    "trunk": ("pelvis", (0.0, 0.0, 0.1), (1, 0, 0), 0.3, 0.5),
    "lthigh": ("pelvis", (-0.1, 0.0, 0.0), (1, 0, 0), 0.6, 0.7),
    "lshank": ("lthigh", (0.0, 0.0, -0.42), (1, 0, 0), 0.7, 0.7),
    "rthigh": ("pelvis", (0.1, 0.0, 0.0), (1, 0, 0), 0.6, 0.9),
    "rshank": ("rthigh", (0.0, 0.0, -0.42), (1, 0, 0), 0.7, 0.9),
    "larm": ("trunk", (-0.2, 0.0, 0.45), (0, 1, 0), 0.5, 0.4),
    "rarm": ("trunk", (0.2, 0.0, 0.45), (0, 1, 0), 0.5, 0.6),
}
# plate: segment, mount point in the segment (m, scales with the body), shape seed (plates
# of one seed are the same physical shape)
PLATES = {
    "PE": ("pelvis", (0.0, -0.12, 0.0), 1),
    "TR": ("trunk", (0.0, -0.12, 0.3), 2),
    "LT": ("lthigh", (-0.07, 0.0, -0.2), 3),
    "RT": ("rthigh", (0.07, 0.0, -0.2), 3),
    "LS": ("lshank", (-0.06, 0.0, -0.2), 4),
    "RS": ("rshank", (0.06, 0.0, -0.2), 5),
    "LA": ("larm", (-0.05, 0.0, -0.15), 6),
    "RA": ("rarm", (0.05, 0.0, -0.15), 6),
}
SINGLES = {
    "HEAD": ("trunk", (0.0, 0.0, 0.7)),
    "LANK": ("lshank", (-0.03, 0.0, -0.42)),
    "RANK": ("rshank", (0.03, 0.0, -0.42)),
}


def _rotation(axis, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations by ``angle`` (F,) about ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _plate_shape(seed: int) -> np.ndarray:
    """(4, 3) plate markers about their centre, m: a warped rectangle, a few mm deep."""
    rng = np.random.default_rng(seed)
    corners = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    size = np.array([0.035, 0.05, 0.0]) + rng.uniform(0, 0.015, 3) * [1, 1, 0]
    return corners * size + rng.normal(0, [0.006, 0.006, 0.008], (4, 3))


def synthetic_subject(scale: float = 1.0, frames: int = 240, rate: float = 120.0) -> Trial:
    """A walking-like body with 8 marker plates and 3 single markers; ``scale`` sizes the
    body (not the plates)."""
    t = np.arange(frames) / rate
    pose: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, (parent, offset, axis, amp, freq) in SEGMENTS.items():
        rot = _rotation(axis, amp * np.sin(2 * np.pi * freq * t + len(name)))
        off = np.asarray(offset) * scale
        if parent is None:
            origin = off + np.outer(t, [0.0, 0.8, 0.0])
            pose[name] = (rot, origin)
        else:
            prot, porg = pose[parent]
            pose[name] = (prot @ rot, porg + prot @ off)
    labels, cols = [], []
    for name, (seg, mount, seed) in PLATES.items():
        rot, org = pose[seg]
        centre = org + rot @ (np.asarray(mount) * scale)
        for k, p in enumerate(_plate_shape(seed)):
            labels.append(f"{name}{k}")
            cols.append(centre + rot @ p)
    for name, (seg, where) in SINGLES.items():
        rot, org = pose[seg]
        labels.append(name)
        cols.append(org + rot @ (np.asarray(where) * scale))
    return Trial(np.stack(cols, axis=1) * 1000.0, labels, rate=rate, units="mm")


def _shuffled(trial: Trial, template, seed: int = 0):
    case = corrupt(trial, [template], ghosts=0, drop=0, seed=seed)
    return case.data, truth_names(case, template)


@pytest.fixture(scope="module")
def template():
    tpl = build_template(synthetic_subject())[0]
    assert len(tpl.rigid_groups) >= 6  # the plates are what the adaptation rests on
    return tpl


def test_identify_by_parts_finds_a_bigger_subject(template):
    other = synthetic_subject(1.12)
    pts = other.positions[100]
    assert not identify(pts, [template]).instances  # the template's own lengths fail
    found = identify_by_parts(pts, template)
    names = np.array(other.labels)
    plate = np.array([n[:2] in PLATES and n[2:].isdigit() for n in template.marker_names])
    got = found >= 0
    assert got[plate].mean() > 0.9
    assert (names[found[got]] == np.array(template.marker_names)[got]).all()


def test_label_adapts_automatically_to_a_scaled_subject(template):
    data, truth = _shuffled(synthetic_subject(1.12), template)
    # the plate-based adaptation, not the reference-pose calibration (test_track_transfer)
    assert (
        name_metrics(label(data, [template], adapt=False, calibrate=False), truth)["accuracy"]
        < 0.5
    )
    res = label(data, [template], calibrate=False)
    scores = name_metrics(res, truth)
    assert template.name in res.stats["adapted"]
    assert scores["accuracy"] > 0.85
    assert scores["wrong_rate"] < 0.005
    # the markers calibration left out keep an empty trajectory each in the output
    out = res.to_trial()
    assert res.left_out and set(template.marker_names) <= set(out.labels)
    for name in res.left_out:
        assert np.isnan(out.positions[:, out.labels.index(name)]).all()


def test_same_subject_is_not_adapted(template):
    data, truth = _shuffled(synthetic_subject(), template)
    res = label(data, [template])
    assert "adapted" not in res.stats
    assert name_metrics(res, truth)["accuracy"] > 0.99


def test_rescaled_subject_keeps_plates_rigid(template):
    base, other = synthetic_subject(), None
    other = rescaled_subject(base, template, 1.1)
    for group in template.rigid_groups:
        cols = [base.labels.index(n) for n in group]
        d0 = np.linalg.norm(base.positions[:, cols[0]] - base.positions[:, cols[1]], axis=1)
        d1 = np.linalg.norm(other.positions[:, cols[0]] - other.positions[:, cols[1]], axis=1)
        np.testing.assert_allclose(d0, d1, atol=1e-9)


def test_adapt_template_learns_the_subjects_ranges(template):
    other = synthetic_subject(1.12)
    seq = _shuffled(other, template)[0]
    adapted = adapt_template(seq, template)
    assert adapted.extra["adapted"]["links"] > 0
    assert adapted.n_markers >= 0.8 * template.n_markers
    lengths = {l.pair: (l.min, l.max) for l in adapted.links}
    for l in template.links:
        if l.pair in lengths and l.min > 300:  # long links grow with the body
            assert lengths[l.pair][1] > l.max


def test_label_command_adapts(template, tmp_path):
    from mocapkit.cli import main
    from mocapkit.io import write
    from mocapkit.template import write_template

    case = corrupt(synthetic_subject(1.12), [template], ghosts=0, drop=0, mode="fragment")
    raw, tpath = tmp_path / "raw.trc", tmp_path / "body.toml"
    write(case.data, raw)
    write_template([template], tpath)
    for adapt in ("no", "auto"):
        out, rep = tmp_path / f"{adapt}.trc", tmp_path / f"{adapt}.json"
        assert (
            main(
                [
                    "label",
                    str(raw),
                    "-t",
                    str(tpath),
                    "-o",
                    str(out),
                    "--report",
                    str(rep),
                    "--adapt",
                    adapt,
                    "--calibrate",
                    "no",
                ]
            )
            == 0
        )
        report = json.loads(rep.read_text())
        if adapt == "no":
            assert report["labeled_points"] == 0
        else:
            assert template.name in report["stats"]["adapted"]
            assert report["labeled_points"] > 0.8 * np.count_nonzero(case.truth >= 0)
            written = read(out)
            assert written.log[-1]["params"]["adapted"]
            # markers calibration left out still have their (empty) trajectories
            assert set(template.marker_names) <= set(written.labels)


def test_real_other_subject_is_labeled_with_rigid_plates(data):
    # S09 and a transfer-learning trial of another subject (auto-marker-label)
    subject = data(AML + "S09_KneeltoRun02.c3d")
    tpl = build_template(read(data(AML + "transfer_learning_data/KneeltoProne01.c3d")))[0]
    res = label(read(subject), [tpl], calibrate=False)
    assert tpl.name in res.stats["adapted"]
    a = res.assigned >= 0
    assert (a.mean(axis=1) >= 0.5).mean() > 0.9  # most frames, most kept markers
    assert len(res.names) >= 0.6 * tpl.n_markers
    pos = res.positions
    checked = 0
    for group in res.templates[0].rigid_groups:
        i, j = res.names.index(group[0]), res.names.index(group[1])
        d = np.linalg.norm(pos[:, i] - pos[:, j], axis=1)
        if np.isfinite(d).sum() >= 100:
            assert np.nanstd(d) < 3.0  # mm: a mislabeled plate would not stay rigid
            checked += 1
    assert checked >= 6
