"""Two close markers labeled the other way round are exchanged back by the reference
pose's distances to the markers rigid with both (track/_exchanged.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._exchanged import close_pairs, repair_exchanged_pairs

# a wrist bar (thumb side, little-finger side), the hand, the elbow, a far trunk marker:
# the bar's markers lie 94 and 88 mm from the hand's
REFERENCE = np.array(
    [
        [0.0, 40, 0],  # WRA
        [0, -40, 0],  # WRB
        [92.64, 21.56, 0],  # FIN: 94 from WRA, 88 from WRB
        [-285, 0, 0],  # ELB
        [-300, 0, 600],  # a trunk marker
    ]
)
WRA, WRB, FIN, ELB, TRUNK = range(5)


def _moving(n_frames: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """(points (F*M, 3), assigned (F, M)): the reference turning and moving as one body,
    every marker's point stored in order (the elbow joint bends: its distances vary)."""
    out = []
    for f in range(n_frames):
        a = 0.02 * f
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        pose = REFERENCE @ rot.T + [5.0 * f, 0, 0]
        pose[ELB] += [0, 0, 30 * np.sin(0.3 * f)]  # the elbow flexes
        out.append(pose)
    points = np.concatenate(out)
    return points, np.arange(len(points)).reshape(n_frames, -1)


def test_a_wrist_bar_exchanged_for_the_whole_trial_is_exchanged_back():
    points, truth = _moving()
    assigned = truth.copy()
    assigned[:, [WRA, WRB]] = truth[:, [WRB, WRA]]
    out, n = repair_exchanged_pairs(assigned, points, REFERENCE)
    assert n == 1 and np.array_equal(out, truth)


def test_labels_the_right_way_round_stay():
    points, truth = _moving()
    out, n = repair_exchanged_pairs(truth, points, REFERENCE)
    assert n == 0 and np.array_equal(out, truth)


def test_the_exchange_covers_the_frames_one_of_the_two_was_hidden_in():
    points, truth = _moving()
    assigned = truth.copy()
    assigned[:, [WRA, WRB]] = truth[:, [WRB, WRA]]
    assigned[20:30, WRA] = -1  # the label on WRB's point hidden: tracking kept WRB's on WRA
    out, n = repair_exchanged_pairs(assigned, points, REFERENCE)
    assert n == 1
    assert np.array_equal(out[20:30, WRB], np.full(10, -1))
    assert np.array_equal(out[20:30, WRA], truth[20:30, WRA])


def test_no_rigid_mate_no_verdict():
    """With the hand's marker gone, only the bending elbow is left: nothing tells."""
    points, truth = _moving()
    assigned = truth.copy()
    assigned[:, [WRA, WRB]] = truth[:, [WRB, WRA]]
    assigned[:, FIN] = -1
    out, n = repair_exchanged_pairs(assigned, points, REFERENCE)
    assert n == 0 and np.array_equal(out, assigned)


def _foot(n_frames: int = 60, ankle_bend: float = 0.3) -> tuple[np.ndarray, ...]:
    """A foot's two forefoot markers (medial, lateral: 58 mm apart, both 233 mm from the
    heel) and the two ankle markers across the joint (the medial one nearer the medial
    forefoot marker): the ankle bends, so no marker is rigid with the pair but the heel,
    which is as far from both."""
    ref = np.array(
        [[0.0, 29, 0], [0, -29, 0], [-231.2, 0, 29], [-160, 45, 60], [-165, -45, 55]]
    )  # medial, lateral, heel, medial ankle, lateral ankle
    out = []
    for f in range(n_frames):
        pose = ref.copy()
        pose[3:] += [0, 0, 25 * np.sin(ankle_bend * f)]  # the ankle's markers move
        out.append(pose + [12.0 * f, 0, 0])
    points = np.concatenate(out)
    return ref, points, np.arange(len(points)).reshape(n_frames, -1)


def test_a_forefoot_pair_exchanged_is_told_by_which_ankle_marker_is_nearer():
    """No marker keeps its distance to both forefoot markers but the heel, at the same
    distance from each: the ankle's two markers, each nearer one of the pair, tell."""
    ref, points, truth = _foot()
    assigned = truth.copy()
    assigned[:, [0, 1]] = truth[:, [1, 0]]
    out, n = repair_exchanged_pairs(assigned, points, ref)
    assert n == 1 and np.array_equal(out, truth)
    out, n = repair_exchanged_pairs(truth, points, ref)  # the right way round: kept
    assert n == 0 and np.array_equal(out, truth)


def test_one_neighbour_disagreeing_is_no_exchange():
    """Only the medial ankle marker sees the pair exchanged (the lateral one hidden): one
    witness is not enough."""
    ref, points, truth = _foot()
    assigned = truth.copy()
    assigned[:, [0, 1]] = truth[:, [1, 0]]
    assigned[:, 4] = -1
    out, n = repair_exchanged_pairs(assigned, points, ref)
    assert n == 0 and np.array_equal(out, assigned)


def test_close_pairs_are_each_markers_nearest_within_reach():
    d = np.linalg.norm(REFERENCE[:, None] - REFERENCE[None], axis=2)
    assert close_pairs(d, 1.0) == [(WRA, WRB), (WRA, FIN), (WRB, FIN)]


def test_a_pig_wrist_bar_labeled_exchanged_from_the_static_trial(data):
    """PiG ANTO_M (BTKData): its static trial's registration took the right wrist bar the
    other way round, and tracking kept it for the whole walk (540 labels wrong)."""
    from mocapkit.evaluate.labeling import corrupt, truth_names
    from mocapkit.io import read
    from mocapkit.template import build_template
    from mocapkit.track import label
    from mocapkit.track._adapt import restricted

    pig = "btkdata/Input/C3DSamples/PiG/"
    template = build_template(read(data(pig + "PiG_Calibration-FlatFoot-Hole.c3d")))[0]
    motion = read(data(pig + "PiG_Motion-FlatFoot-Hole.c3d"))
    seen = {n for n in motion.labels if np.isfinite(motion.positions[:, motion.index(n)]).any()}
    template = restricted(template, [n for n in template.marker_names if n in seen])
    case = corrupt(motion, [template], ghosts=3, drop=5, seed=0)
    res = label(case.data, [template])
    truth = truth_names(case, template)
    names = np.array(res.names + [None], dtype=object)
    got = names[np.where(res.labels >= 0, res.labels, len(names) - 1)]
    for marker in ("RWRA", "RWRB"):
        mine = truth == marker
        assert (got[mine] == marker).mean() > 0.8, marker
        assert ((got == marker) & ~mine).sum() < 0.05 * mine.sum(), marker


def test_a_sprinters_forefoot_pair_labeled_exchanged_from_the_static_trial(data):
    """SprintCalib -> SprintMotion as 20-200-frame trajectories (bench_label_transfer
    (a)): the right forefoot's two markers were labeled exchanged over the whole sprint
    (1,492 labels wrong); only the ankle's markers, across the joint, tell them apart."""
    from mocapkit.evaluate.labeling import corrupt, truth_names
    from mocapkit.io import read
    from mocapkit.template import build_template
    from mocapkit.track import label

    trc = "btkdata/Input/TRCSamples/"
    from mocapkit.track._adapt import restricted

    template = build_template(read(data(trc + "SprintCalib.trc")))[0]
    motion = read(data(trc + "SprintMotion.trc"))
    seen = {n for n in motion.labels if np.isfinite(motion.positions[:, motion.index(n)]).any()}
    template = restricted(template, [n for n in template.marker_names if n in seen])
    case = corrupt(
        motion, [template], ghosts=3, drop=5, mode="fragment", seed=0, fragment_range=(20, 200)
    )
    res = label(case.data, [template])
    truth = truth_names(case, template)
    names = np.array(res.names + [None], dtype=object)
    got = names[np.where(res.labels >= 0, res.labels, len(names) - 1)]
    for marker in ("R.Foot.Med", "R.Foot.Lat"):
        mine = truth == marker
        assert (got[mine] == marker).mean() > 0.8, marker
        assert ((got == marker) & ~mine).sum() < 0.05 * mine.sum(), marker
