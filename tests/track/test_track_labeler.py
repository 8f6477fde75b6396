"""Batch and streaming labeling on synthetic bodies, with identification by ground truth
(the tracker's own behaviour, independent of the search in :mod:`mocapkit.identify`)."""

import numpy as np
import pytest
from track_helpers import segment_template

from mocapkit.errors import MocapkitError
from mocapkit.evaluate.labeling import corrupt, label_metrics
from mocapkit.track import Labeler, label
from mocapkit.trial import PointCloudSequence, Trial


@pytest.fixture
def body(make_trial):
    trial = make_trial(400, 100.0, seed=3, n_segments=5, markers_per_segment=6)
    return trial, segment_template(trial)


def test_clean_shuffled_points_are_all_labeled(body, truth_identify):
    trial, tpl = body
    stand_in = truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=0, drop=0, seed=1)
    res = label(case.data, [tpl])
    m = label_metrics(res, case.truth)
    assert m["accuracy"] == 1.0 and m["wrong_rate"] == 0.0 and m["rf"] == 1.0
    # identification at the start, then only the periodic checks (which agree)
    assert res.rf == 1.0 and stand_in.calls == 1 + res.stats["verified"]
    # a check 0.1 s after the identification, then at doubling intervals while they
    # agree: frames 10, 30, 70, 150, 310
    assert res.stats["verified"] == 5 and "exchanged" not in res.stats
    np.testing.assert_allclose(res.positions, trial.positions)


def test_ghosts_and_occlusions(body, truth_identify):
    trial, tpl = body
    truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=3, drop=5, seed=2)
    res = label(case.data, [tpl])
    m = label_metrics(res, case.truth)
    assert m["accuracy"] >= 0.99
    assert m["wrong_rate"] <= 0.002
    assert m["swaps"] == 0
    rep = res.report()
    assert set(rep["labeled_fraction"]) == set(tpl.marker_names)
    assert rep["fps"] > 0 and "frame_flags" in rep


def test_fragments_fill_frames_the_tracker_missed(body, truth_identify):
    trial, tpl = body
    truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=3, drop=5, mode="fragment", seed=4)
    assert isinstance(case.data, Trial) and case.data.unlabeled.all()
    res = label(case.data, [tpl])
    m = label_metrics(res, case.truth)
    assert m["accuracy"] >= 0.99 and m["wrong_rate"] <= 0.002
    out = res.to_trial(like=case.data)
    # every input point is in the output, labeled or as an unlabeled trajectory
    assert np.count_nonzero(~out.missing) == len(res.sequence.points)
    assert out.labels[: tpl.n_markers] == tpl.marker_names


def test_stream_equals_batch_forward_only(body, truth_identify):
    trial, tpl = body
    truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=2, drop=3, seed=5)
    res = label(case.data, [tpl], backward=False, repair=False, fragments=False)
    live = Labeler([tpl], rate=trial.rate)
    seq = case.data
    pushed = np.concatenate([live.push(seq.frame(f)) for f in range(seq.n_frames)])
    np.testing.assert_array_equal(pushed, res.labels)
    assert live.names == res.names


def test_backward_pass_labels_a_subject_found_late(body, truth_identify, monkeypatch):
    trial, tpl = body
    stand_in = truth_identify([(trial, 0, 0)])
    calls = {"n": 0}

    def blind_at_first(points, templates, **kw):
        # the first searches fail (a pose the template cannot match, say)
        calls["n"] += 1
        return stand_in(points[:0] if calls["n"] <= 4 else points, templates, **kw)

    monkeypatch.setattr("mocapkit.track._recover._identify", blind_at_first)
    seq = PointCloudSequence.from_trial(trial)
    fwd = label(seq, [tpl], backward=False)
    assert not (fwd.assigned[0] >= 0).any()
    calls["n"] = 0
    both = label(seq, [tpl])
    assert (both.assigned >= 0).all()  # carried back to frame 0
    np.testing.assert_allclose(both.positions, trial.positions)


def test_two_subjects_with_one_template(truth_identify, make_trial):
    a = make_trial(200, 100.0, seed=7, n_segments=4, markers_per_segment=5)
    b = make_trial(200, 100.0, seed=7, n_segments=4, markers_per_segment=5)
    b.positions += np.array([1500.0, 0, 0])
    b.positions[:] = b.positions[::-1].copy()  # moving differently
    tpl = segment_template(a)
    truth_identify([(a, 0, 0), (b, 0, 1)])
    scene = Trial(
        np.concatenate([a.positions, b.positions], axis=1),
        [f"A:{s}" for s in a.labels] + [f"B:{s}" for s in b.labels],
        rate=100.0,
    )
    seq = PointCloudSequence.from_trial(scene)
    res = label(seq, [tpl], instances=2)
    assert res.names[0] == "body:S0M0" and res.names[-1] == "body2:S3M4"
    assert res.rf == 1.0
    pos = res.positions
    got = {tuple(np.round(pos[0, s[0]], 6)) for s in res.instances}
    assert got == {tuple(np.round(a.positions[0, 0], 6)), tuple(np.round(b.positions[0, 0], 6))}


def test_units_in_metres(body, truth_identify):
    trial, tpl = body
    metres = Trial(trial.positions / 1000.0, trial.labels, rate=trial.rate, units="m")
    truth_identify([(metres, 0, 0)])
    case = corrupt(metres, [tpl], ghosts=2, drop=2, seed=8)
    res = label(case.data, [tpl])  # template in mm, converted
    m = label_metrics(res, case.truth)
    assert m["accuracy"] >= 0.99 and m["wrong_rate"] <= 0.002


def test_bad_input(body):
    trial, tpl = body
    live = Labeler([tpl], rate=100.0, identify=False)
    with pytest.raises(MocapkitError, match="NaN or infinite"):
        live.push(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(MocapkitError, match="limit"):
        live.push(np.zeros((5000, 3)))
    with pytest.raises(MocapkitError, match=r"shape \(N, 3\)"):
        live.push(np.zeros((4, 2)))
    empty = PointCloudSequence.from_frames([np.empty((0, 3))] * 3)
    with pytest.raises(MocapkitError, match="no points"):
        label(empty, [tpl])
    other = Trial(trial.positions[:, :3], ["x", "y", "z"], rate=100.0)
    with pytest.raises(MocapkitError, match="markers not in the trial"):
        corrupt(other, [tpl])
    with pytest.raises(MocapkitError, match="no template"):
        Labeler([], rate=100.0)
    with pytest.raises(MocapkitError, match="instance counts"):
        Labeler([tpl], instances=0, rate=100.0)
