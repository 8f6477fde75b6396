"""Labeling with templates from elsewhere (a static trial, another part of the capture):
the reference-pose labeler, label -> calibrate -> relabel, and the command's options."""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mocapkit.evaluate.labeling import corrupt, name_metrics, truth_names
from mocapkit.io import read, write
from mocapkit.template import build_template, read_template
from mocapkit.track import label
from mocapkit.track._pose import Partners, label_by_pose, predict_from_partners
from mocapkit.track._register import register
from mocapkit.track._transfer import SCALE_TRUSTED, fit_share, scaled_to_subject, subject_scale
from mocapkit.trial import Trial

# the synthetic articulated body of the suite's top conftest (a per-folder conftest
# shadows the name ``conftest``)
_spec = importlib.util.spec_from_file_location(
    "_suite_conftest", Path(__file__).parents[1] / "conftest.py"
)
_suite = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_suite)
make_body_trial = _suite.make_body_trial


def _static_of(trial: Trial, frame: int = 0, n: int = 40, noise: float = 0.5) -> Trial:
    """A static trial: one pose of ``trial`` held for ``n`` frames, with noise (mm)."""
    rng = np.random.default_rng(3)
    pose = trial.positions[frame]
    return Trial(
        pose[None] + rng.normal(scale=noise, size=(n, *pose.shape)),
        list(trial.labels),
        rate=trial.rate,
        units=trial.units,
    )


@pytest.fixture(scope="module")
def moving():
    return make_body_trial(n_frames=300, seed=1)


@pytest.fixture(scope="module")
def static_template(moving):
    return build_template(_static_of(moving))[0]


def test_partners_carry_a_marker_by_their_rigid_motion():
    """A marker is put where a proper rotation and a translation of its partners carry
    it, exactly; fewer than three partners in both poses give no prediction."""
    rng = np.random.default_rng(0)
    then = rng.normal(scale=100.0, size=(7, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a proper rotation
    now = then @ q.T + [10.0, -20.0, 30.0]
    index = np.array([[1, 2, 3, 4]] + [[0, 2, 3, 4]] * 6)
    hidden = now.copy()
    hidden[0] = np.nan
    pred = predict_from_partners(np.array([0]), then[None], hidden, index)
    np.testing.assert_allclose(pred[0], now[0], atol=1e-8)
    hidden[[2, 3]] = np.nan  # two partners left
    assert np.isnan(predict_from_partners(np.array([0]), then[None], hidden, index)).all()


def test_partners_predict_a_hidden_marker(moving):
    pos = moving.positions
    partners = Partners.learned(pos, 4, Partners.from_reference(pos[0], 4), 1.0)
    now = pos[150].copy()
    now[5] = np.nan  # hidden now, seen at frame 100
    pred = predict_from_partners(
        np.array([5]), pos[100][None], now, partners.index, partners.weight
    )
    assert np.linalg.norm(pred[0] - pos[150, 5]) < 1.0  # its partners are its segment


def test_register_finds_a_turned_pose(moving):
    ref = moving.positions[0]
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(1)
    order = rng.permutation(len(ref))
    pts = (ref @ turn.T + [500.0, -200.0, 0.0])[order]
    idx, _ = register(pts, ref, 40.0)
    assert (idx == np.argsort(order)).all()


def test_static_template_does_not_fit_motion(moving, static_template):
    """The case calibration is for: a static trial's ranges find no moving pose."""
    case = corrupt(moving, [static_template], seed=0)
    assert fit_share(case.data, static_template) < 0.2
    res = label(case.data, [static_template], calibrate=False)
    assert name_metrics(res, truth_names(case, static_template))["accuracy"] < 0.5


@pytest.mark.parametrize("mode", ["shuffle", "fragment"])
def test_static_template_labels_motion(moving, static_template, mode):
    case = corrupt(moving, [static_template], seed=0, mode=mode)
    res = label(case.data, [static_template])
    assert "calibrated" in res.stats
    scores = name_metrics(res, truth_names(case, static_template))
    # two independent starts must agree: measured 0.90 right, 0.4-1.8 % wrong (one start
    # gave 0.95-0.97 right but 0.7-2.8 % wrong)
    assert scores["accuracy"] > 0.85
    assert scores["wrong_rate"] < 0.03


def test_pose_labeler_alone_is_deterministic(moving, static_template):
    case = corrupt(moving, [static_template], seed=2)
    a = label_by_pose(case.data, static_template.reference)
    b = label_by_pose(case.data, static_template.reference)
    assert np.array_equal(a.labels, b.labels)
    assert len(a.stats["start_frames"]) == 2  # a third of the trial apart
    assert abs(a.stats["start_frames"][0] - a.stats["start_frames"][1]) >= 100
    assert min(a.stats["start_found"]) >= 3


def test_self_template_keeps_the_tracker(moving):
    """A template learned on these very poses fits them: no calibration."""
    tpl = build_template(moving)[0]
    case = corrupt(moving, [tpl], seed=0)
    res = label(case.data, [tpl])
    assert "calibrated" not in res.stats
    assert name_metrics(res, truth_names(case, tpl))["accuracy"] > 0.99


def test_label_command_calibrates_and_saves_the_template(moving, static_template, tmp_path):
    from mocapkit.cli import main
    from mocapkit.template import write_template

    case = corrupt(moving, [static_template], seed=0, mode="fragment")
    raw, tpath = tmp_path / "raw.trc", tmp_path / "static.toml"
    write(case.data, raw)
    write_template([static_template], tpath)
    out, rep, saved = tmp_path / "out.trc", tmp_path / "r.json", tmp_path / "subject.toml"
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
                "--save-template",
                str(saved),
            ]
        )
        == 0
    )
    report = json.loads(rep.read_text())
    assert "calibrated" in report["stats"]
    labeled = read(out)
    assert labeled.log[-1]["params"]["calibrated"] is True
    # the figures of the report are what the output holds
    names = set(static_template.marker_names)
    held = sum(
        int(np.isfinite(labeled.positions[:, k, 0]).sum())
        for k, n in enumerate(labeled.labels)
        if n in names
    )
    assert held == report["labeled_points"]
    # the saved template is this subject's, learned in motion: it labels the subject's
    # other captures (here another corruption of the same one)
    subject = read_template(saved)[0]
    assert set(subject.marker_names) <= names
    case2 = corrupt(moving, [subject], seed=5)
    scores = name_metrics(label(case2.data, [subject]), truth_names(case2, subject))
    assert scores["accuracy"] > 0.9 and scores["wrong_rate"] < 0.04


def test_point_cloud_text_needs_a_rate(tmp_path, capsys):
    from mocapkit.cli import main
    from mocapkit.io import write_pointcloud
    from mocapkit.template import write_template

    trial = make_body_trial(n_frames=20)
    txt, tpath = tmp_path / "cloud.txt", tmp_path / "t.toml"
    write_pointcloud(corrupt(trial, build_template(trial), seed=0).data, txt)
    write_template(build_template(trial), tpath)
    for argv in (
        ["label", str(txt), "-t", str(tpath), "-o", str(tmp_path / "o.c3d")],
        ["identify", str(txt), "-t", str(tpath), "-o", str(tmp_path / "i.c3d")],
        ["fill", str(txt), "-o", str(tmp_path / "f.c3d")],
    ):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(txt) in err[0] and "--rate" in err[0]
    assert (
        main(["label", str(txt), "-t", str(tpath), "-o", str(tmp_path / "o.c3d"), "--rate", "100"])
        == 0
    )


PIG = "btkdata/Input/C3DSamples/PiG/"


def test_static_trial_labels_the_walk():
    """Plug-in Gait, subject BELT_C (the demo's pair, mocapkit.data): the static
    calibration labels the walk (before: 0 of 10,365 points; then 86.8 % right with the
    right foot never found: one start took its heel and toe exchanged)."""
    import mocapkit.data

    sample = mocapkit.data.sample()
    tpl = build_template(read(sample["static"]))[0]
    case = corrupt(read(sample["motion"]), [tpl], seed=0)
    scores = name_metrics(label(case.data, [tpl]), truth_names(case, tpl))
    assert scores["accuracy"] > 0.995  # measured 0.998
    assert scores["wrong_rate"] < 0.001  # measured 0.0006


def test_a_static_trial_labeled_otherwise_misleads_only_where_it_is(data):
    """BTKData's own copy of that static trial has the left wrist bar's labels exchanged
    (mocapkit/data/README.md): the wrong labels it leads to are the wrist bar's (70 of
    74 measured), the other markers are labeled as with the corrected copy."""
    static = read(data(PIG + "PiG_Calibration-FlatFoot-Full.c3d"))
    walk = read(data(PIG + "PiG_Motion-FlatFoot-Full.c3d"))
    tpl = build_template(static)[0]
    case = corrupt(walk, [tpl], seed=0)
    res = label(case.data, [tpl])
    truth = truth_names(case, tpl)
    names = np.array(res.names + [None], dtype=object)
    got = names[np.where(res.labels >= 0, res.labels, len(names) - 1)]
    bar = np.isin(truth, ["LWRA", "LWRB"])
    wrong = (got != None) & (got != truth)  # noqa: E711 (elementwise)
    assert wrong[bar].sum() >= 0.9 * wrong.sum()
    rest = ~bar & (truth != None)  # noqa: E711
    assert (got[rest] == truth[rest]).mean() > 0.99


def test_labeled_c3d_carries_its_template(moving, tmp_path):
    """`label` writes the templates it labeled with into MOCAPKIT:TEMPLATE (a viewer
    draws their links from the labeled file alone)."""
    import ezc3d

    from mocapkit.cli import main
    from mocapkit.template import write_template

    tpl = build_template(moving)[0]
    raw, tpath, out = tmp_path / "raw.c3d", tmp_path / "t.toml", tmp_path / "out.c3d"
    write(corrupt(moving, [tpl], seed=1, mode="fragment").data, raw)
    write_template([tpl], tpath)
    assert main(["label", str(raw), "-t", str(tpath), "-o", str(out)]) == 0
    text = "".join(ezc3d.c3d(str(out))["parameters"]["MOCAPKIT"]["TEMPLATE"]["value"])
    back = tmp_path / "back.toml"
    back.write_text(text)
    got = read_template(back)[0]
    assert got.marker_names == tpl.marker_names and len(got.links) == len(tpl.links)


def test_frames_without_points_and_templates_without_geometry(moving, static_template):
    from mocapkit.errors import MocapkitError
    from mocapkit.template.model import Marker, Template
    from mocapkit.trial import PointCloudSequence

    # a capture where the subject leaves the volume for a while: empty frames
    case = corrupt(moving, [static_template], seed=0)
    frames = [case.data.frame(f) for f in range(case.data.n_frames)]
    for f in range(100, 130):
        frames[f] = np.zeros((0, 3))
    seq = PointCloudSequence.from_frames(frames, rate=100.0, units="mm")
    res = label(seq, [static_template], calibrate=True)
    assert (res.assigned[100:130] < 0).all() and (res.labels >= 0).sum() > 1000
    # names only (an OpenSim MarkerSet without its model): a clear error
    names = Template("names", [Marker(n) for n in static_template.marker_names])
    with pytest.raises(MocapkitError, match="neither links nor a reference pose"):
        label(case.data, [names])


def test_consensus_takes_the_two_runs_that_agree():
    """Three starts: one registration turned about (left for right) labels its own way;
    the labels kept are those of the two that agree, where both give them."""
    from mocapkit.track._pose import consensus

    rng = np.random.default_rng(0)
    good = rng.permutation(12)[None].repeat(50, axis=0)  # (F, M): point of each marker
    turned = good[:, ::-1].copy()
    other = good.copy()
    other[10:20, 3] = -1  # lost a while
    other[30, 4] = good[30, 5]  # one disagreement
    point, pair = consensus([turned, good, other])
    assert pair == (1, 2)
    want = np.where(good == other, good, -1)
    np.testing.assert_array_equal(point, want)
    alone, _ = consensus([good])
    np.testing.assert_array_equal(alone, good)
    # no two share half their labels (a static trial's starts): the first two, strictly
    third = np.roll(good, 1, axis=1)
    third[:20] = good[:20]
    point, pair = consensus([good, turned, third])
    assert pair == (0, 1)
    np.testing.assert_array_equal(point, np.where(good == turned, good, -1))


def _box_template(trial: Trial, stretch: float, scale: float = 1.0):
    """A Cortex-like template of ``trial``: each link's measured [min, max] (times
    ``scale``) with a relative ExtraStretch."""
    from mocapkit.template.model import RELATIVE, Link, Marker, Template

    names = trial.labels
    links = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            d = np.linalg.norm(trial.positions[:, i] - trial.positions[:, j], axis=1)
            links.append(Link(names[i], names[j], scale * d.min(), scale * d.max()))
    return Template(
        "box",
        [Marker(n) for n in names],
        links,
        tolerance=stretch,
        tolerance_mode=RELATIVE,
        units=trial.units,
    )


def _moving_box(n_frames: int = 400) -> Trial:
    """Four markers on a turning, travelling box; two of them 57 mm apart."""
    box = np.array([[0.0, 0, 0], [197, 0, 0], [0, 212, 0], [40, 0, 41]])
    t = np.arange(n_frames) / 200.0
    a = 1.5 * t
    rot = np.stack(
        [np.stack([np.cos(a), -np.sin(a), 0 * a], -1), np.stack([np.sin(a), np.cos(a), 0 * a], -1)]
        + [np.stack([0 * a, 0 * a, 1 + 0 * a], -1)],
        axis=1,
    )  # (F, 3, 3) about z
    pos = np.einsum("fij,mj->fmi", rot, box) + np.stack([300 * t, 0 * t, 800 + 0 * t], -1)[:, None]
    return Trial(pos, ["box1", "box2", "box3", "box4"], rate=200.0)


def test_loose_system_stretch_is_tried_tight():
    """A system template's 15 % stretch lets markers 57 mm apart take each other's
    places; labeled with a 2 % stretch first (the relabeling widens what the frames
    show), and left loose where the tight ranges identify fewer frames."""
    from mocapkit.track._labeler import _as_sequence
    from mocapkit.track._transfer import TIGHT_STRETCH, tightened

    trial = _moving_box()
    seq, _ = _as_sequence(trial)
    fits = _box_template(trial, 0.15)
    (tight,), original = tightened(seq, [fits])
    assert original == {"box": 0.15} and tight.tolerance == TIGHT_STRETCH
    bigger = _box_template(trial, 0.15, scale=1.1)  # another box's ranges
    (kept,), original = tightened(seq, [bigger])
    assert original == {} and kept.tolerance == 0.15
    case = corrupt(trial, [fits], drop=1, seed=0)
    res = label(case.data, [fits])
    assert res.stats["tightened"] == {"box": 0.15}
    scores = name_metrics(res, truth_names(case, fits))
    assert scores["accuracy"] > 0.97 and scores["wrong_rate"] < 0.01


def test_cortex_box_with_its_mars(data):
    """libmocap box.mars (ExtraStretch 15 %) on its own box.trc, shuffled with one
    marker hidden and 3 ghosts a frame: 21.3 % right, 35.5 % wrong with the stretch,
    99.87 % / 0.18 % tried tight first."""
    tpl = read_template(data("libmocap/box.mars"))
    trial = read(data("libmocap/box.trc"))
    case = corrupt(trial, tpl, drop=1, seed=0)
    res = label(case.data, tpl)
    assert res.stats["tightened"] == {"box": 0.15}
    scores = name_metrics(res, truth_names(case, tpl[0]))
    assert scores["accuracy"] > 0.99  # measured 0.9987
    assert scores["wrong_rate"] < 0.005  # measured 0.0018


OSIM = "opensim-models/Pipelines/"
SPRINT = "btkdata/Input/TRCSamples/"


def _static_to_motion(data, static_path: str, motion_path: str):
    """Scores of labeling ``motion`` (shuffled, 5 hidden, 3 ghosts a frame) with the
    template of ``static``, restricted to the markers the motion holds, and the result."""
    from mocapkit.track._adapt import restricted

    static, motion = read(data(static_path)), read(data(motion_path))
    tpl = build_template(static)[0]
    seen = np.isfinite(motion.positions).all(axis=2).any(axis=0)
    held = {n for n, s in zip(motion.labels, seen, strict=True) if s}
    tpl = restricted(tpl, [m for m in tpl.marker_names if m in held])
    case = corrupt(motion, [tpl], seed=0)
    res = label(case.data, [tpl])
    truth = truth_names(case, tpl)
    return res, truth, name_metrics(res, truth)


def _marker_share(res, truth, marker: str) -> float:
    names = np.array(res.names + [None], dtype=object)
    got = names[np.where(res.labels >= 0, res.labels, len(names) - 1)]
    mine = truth == marker
    return float((got[mine] == marker).mean())


def test_a_running_subjects_feet_are_found_by_their_shape(data):
    """Hamner subject02, static -> running at 60 Hz: the feet swing out of the static
    pose faster than tracking follows and had no labeled marker to be found again by (0
    of 4,300 foot points right); each is now found whole by four of its markers' shape
    (track/_clusters.py): 30.1 -> 46.7 % right, wrong 1.5 -> 1.4 %."""
    res, truth, scores = _static_to_motion(
        data, OSIM + "Hamner/subject02_static.trc", OSIM + "Hamner/subject02_running.trc"
    )
    for foot in ("R.Heel", "L.Toe.Tip", "R.Midfoot.Lat"):
        assert _marker_share(res, truth, foot) > 0.4, foot  # L.Toe.Tip lowest: 0.49
    assert scores["accuracy"] > 0.42  # measured 0.467
    assert scores["wrong_rate"] < 0.02  # measured 0.0136


def test_a_forearm_labeled_as_the_wrist_is_moved_back(data):
    """Rajagopal static_walk_1 -> motion_capture_walk: the static trial's bent elbow put
    the wrist's label on the forearm marker for the whole walk (2.8 % of the labels
    wrong); the reference distances to its segment mates move it (track/_shifted.py)."""
    res, truth, scores = _static_to_motion(
        data,
        OSIM + "Rajagopal/ExpData/static_walk_1.trc",
        OSIM + "Rajagopal/ExpData/motion_capture_walk.trc",
    )
    assert res.stats["reference_checked"]["shifted_moved"] >= 1
    assert _marker_share(res, truth, "R.Forearm") > 0.9
    assert scores["wrong_rate"] < 0.005  # measured 0.0008 (before: 0.028)
    assert scores["accuracy"] > 0.95  # measured 0.973


def test_starting_blocks_are_labeled_where_the_static_trial_has_them(data):
    """SprintCalib -> SprintMotion: the four starting-block markers stand where the
    static trial has them; registered with the runner they were labeled on the runner's
    points (track/_fixed.py)."""
    res, truth, scores = _static_to_motion(
        data, SPRINT + "SprintCalib.trc", SPRINT + "SprintMotion.trc"
    )
    blocks = ["StartG", "StartD", "StartAvt", "StartArr"]
    assert sorted(res.stats["reference_checked"]["fixed_in_lab"]) == sorted(blocks)
    for m in blocks:
        assert _marker_share(res, truth, m) > 0.9, m
    assert scores["wrong_rate"] < 0.012  # measured 0.0061 (before: 0.0146)


def test_arms_only_the_relabeling_found_are_dropped_where_they_fit_nothing(data):
    """Gait2354 subject01, static -> walk: the first labeling never finds the arms (held
    otherwise in the static trial); the relabeling labels them by the static template's
    loosened links, and put R.Bicep on the left elbow's point for 131 frames (3.2 % of
    the labels wrong). Such labels whose segment mates contradict the reference pose by
    twice the misfit, and fit no other marker, are dropped."""
    res, truth, scores = _static_to_motion(
        data,
        OSIM + "Gait2354_Simbody/subject01_static.trc",
        OSIM + "Gait2354_Simbody/subject01_walk1.trc",
    )
    assert res.stats["reference_checked"]["doubtful_dropped"] >= 1
    assert scores["wrong_rate"] < 0.015  # measured 0.0093 (before: 0.032)
    assert scores["accuracy"] > 0.77  # measured 0.799, as before


def test_a_scaled_template_keeps_its_shape_and_tolerances(static_template):
    big = static_template.scaled(1.2)
    ref, out = static_template.reference, big.reference
    ok = np.isfinite(ref).all(axis=1)
    centre = ref[ok].mean(axis=0)
    np.testing.assert_allclose(out[ok], centre + 1.2 * (ref[ok] - centre))
    np.testing.assert_allclose(out[ok].mean(axis=0), centre)  # about its centroid
    for a, b in zip(static_template.links, big.links, strict=True):
        assert (b.min, b.max) == pytest.approx((1.2 * a.min, 1.2 * a.max))
        assert b.tolerance == a.tolerance
    assert big.tolerance == static_template.tolerance
    assert static_template.reference is ref  # the original is left as it was
    with pytest.raises(ValueError, match="scale factor"):
        static_template.scaled(0.0)


@pytest.mark.parametrize("factor", [1.0, 0.87, 1.15])
def test_the_subjects_size_is_measured_against_the_reference(moving, static_template, factor):
    """A body ``factor`` times the template's, moving, shuffled, with ghosts and hidden
    markers: its size is measured to 1 %, and a template of its own size is left as it
    is."""
    centre = np.nanmean(moving.positions, axis=(0, 1))
    bigger = Trial(
        centre + factor * (moving.positions - centre),
        list(moving.labels),
        rate=moving.rate,
        units=moving.units,
    )
    case = corrupt(bigger, [static_template], seed=0)
    scale, agreement = subject_scale(case.data, static_template.reference)
    assert scale == pytest.approx(factor, rel=0.01)
    assert agreement >= SCALE_TRUSTED
    tpl, info = scaled_to_subject(case.data, static_template)
    assert info["applied"] == (factor != 1.0)
    assert (tpl is static_template) == (factor == 1.0)


def test_another_subjects_walk_labels_this_one_at_its_size(data):
    """PiG: BELT_C's walk as the template of ANTO_M's (taller by 21 % in the distances of
    neighbouring markers): 12.1 % right as it was, 89.5 % scaled (measured, wrong 2.1 %)."""
    template = build_template(read(data(PIG + "PiG_Motion-FlatFoot-Full.c3d")))[0]
    case = corrupt(read(data(PIG + "PiG_Motion-FlatFoot-Hole.c3d")), [template], seed=0)
    res = label(case.data, [template])
    size = res.stats["calibrated"]["subject_scale"]
    assert size["applied"] and 1.15 < size["scale"] < 1.27  # measured 1.216
    scores = name_metrics(res, truth_names(case, template))
    assert scores["accuracy"] > 0.85
    assert scores["wrong_rate"] < 0.03


def test_a_skeletons_default_pose_is_put_into_the_trials(moving, static_template):
    """A template whose reference is a model's default pose (``reference_pose`` "model")
    gets the pose the subject holds in the trial: the markers its registration kept at
    their points there, the others carried by their neighbours; a measured reference is
    kept as it is."""
    from mocapkit.template.model import MEASURED, MODEL
    from mocapkit.track._transfer import reposed

    case = corrupt(moving, [static_template], seed=0)
    same, info = reposed(case.data, static_template)
    assert same is static_template and info == {}
    model = copy.deepcopy(static_template)
    model.reference_pose = MODEL
    out, info = reposed(case.data, model)
    assert out.reference_pose == MEASURED and out is not model
    frame, found = info["frame"], info["found"]
    assert found.sum() >= 0.4 * model.n_markers
    truth = moving.positions[frame]
    at_truth = np.linalg.norm(out.reference[found] - truth[found], axis=1) < 1e-9
    assert at_truth.mean() >= 0.9  # measured 14 of 15 (one on a ghost)
    assert np.isfinite(out.reference).all()
    assert model.reference_pose == MODEL  # the given template is left as it was


def test_a_vsk_labels_its_static_trial_from_the_subjects_pose(data):
    """pycgm Sample_SM.vsk: its skeleton at zero has the arms at the sides and the feet
    together, the subject in Sample_Static.c3d arms out and feet apart. Labeled from
    the default pose: 39.4 % right, 2.0 % wrong; from the pose the registration found
    in the trial: 64.5 % right, 0.15 % wrong (measured; the arms are still not found)."""
    template = read_template(data("pycgm/SampleData/ROM/Sample_SM.vsk"))[0]
    assert template.reference_pose == "model"
    case = corrupt(read(data("pycgm/SampleData/ROM/Sample_Static.c3d")), [template], seed=0)
    res = label(case.data, [template])
    assert len(res.stats["calibrated"]["reposed"]["found"]) >= 14  # measured 16
    scores = name_metrics(res, truth_names(case, template))
    assert scores["accuracy"] > 0.6
    assert scores["wrong_rate"] < 0.005


def test_the_pose_labeler_starts_from_the_posture_the_trial_fits_clearly_better(
    moving, static_template
):
    """A motion template's typical posture replaces its reference as the pose labeler's
    start only where the trial's registrations keep clearly more markers with it."""
    from mocapkit.track._transfer import POSTURE_GAIN, from_posture

    case = corrupt(moving, [static_template], seed=0)
    assert from_posture(case.data, static_template) == (static_template, {})  # none
    same = copy.deepcopy(static_template)
    same.posture = same.reference.copy()
    out, info = from_posture(case.data, same)
    assert out is same and not info["posture"]  # as good: the reference stays
    garbled = copy.deepcopy(static_template)
    garbled.posture = garbled.reference.copy()
    centre = np.nanmean(garbled.reference, axis=0)
    garbled.reference = centre + (garbled.reference - centre) * [1.0, 1.0, 0.6]  # a crouch
    out, info = from_posture(case.data, garbled)
    assert info["posture"] and info["kept_posture"] >= POSTURE_GAIN * info["kept_reference"]
    np.testing.assert_array_equal(out.reference, garbled.posture)
    assert not np.array_equal(garbled.reference, garbled.posture)  # left as it was


def test_a_vsk_whose_default_pose_no_frame_fits_starts_from_its_segments(data):
    """pycgm 59993_Frame_SM.vsk: its skeleton at zero has the knees 6 mm apart, and its
    registration keeps 7 of 35 markers (4 wrong); the pelvis, head and thorax found by
    their shape alone give the pose instead: 6.9 % right, 2.2 % wrong before; 40.8 %,
    2.9 % measured (the trunk and pelvis; most of the legs and the arms still lost)."""
    folder = "pycgm/SampleData/59993_Frame/"
    template = read_template(data(folder + "59993_Frame_SM.vsk"))[0]
    case = corrupt(read(data(folder + "59993_Frame_Static.c3d")), [template], seed=0)
    res = label(case.data, [template])
    found = res.stats["calibrated"]["reposed"]["found"]
    assert {"LASI", "RASI", "LPSI", "RPSI", "C7", "T10", "CLAV", "STRN", "RBAK"} <= set(found)
    scores = name_metrics(res, truth_names(case, template))
    assert scores["accuracy"] > 0.35
    assert scores["wrong_rate"] < 0.035


def test_a_processed_trials_model_outputs_are_held_out_and_written_back(data):
    """A processed Plug-in Gait static trial holds 102 computed points (angles, forces,
    moments, powers, segment axes, joint centres) beside its 35 markers. Labeled as it
    is, with its .vsk: the computed points are no candidates (before: 2,750 of 38,775
    points labeled, 10 markers' worth; now 6,050 of the 9,625 marker samples, all on
    their markers' points), and the output holds each of them, under its name, as it
    was."""
    folder = "pycgm/SampleData/ROM/"
    trial = read(data(folder + "Sample_Static.c3d"))
    template = read_template(data(folder + "Sample_SM.vsk"))[0]
    res = label(trial, [template])
    held = res.sequence.source["held"]
    assert len(held) >= 100
    names = set(template.marker_names)
    assert not any(trial.labels[c] in names for c in held)
    out = res.to_trial(like=trial)
    for c in held:
        k = out.labels.index(trial.labels[c])
        np.testing.assert_array_equal(out.positions[:, k], trial.positions[:, c])
    # the markers: labeled on their own points
    right = wrong = total = 0
    for name in template.marker_names:
        truth = trial.positions[:, trial.labels.index(name)]
        got = out.positions[:, out.labels.index(name)]
        seen, labeled = np.isfinite(truth).all(axis=1), np.isfinite(got).all(axis=1)
        same = labeled & (np.abs(np.nan_to_num(got - truth, nan=1.0)) < 1e-6).all(axis=1)
        total, right, wrong = (
            total + seen.sum(),
            right + same.sum(),
            wrong + (labeled & ~same).sum(),
        )
    assert right > 0.55 * total  # measured 0.629 (the arms still not found)
    assert wrong < 0.005 * total
    assert len(res.sequence.points) < 0.3 * int((~trial.missing).sum())
