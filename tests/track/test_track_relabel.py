"""Relabeling by the periodic checks (open chains, confirmed tracks), carrying it back,
dropping unconfirmed starts, shape-based exchange repair and the coasting reach."""

import numpy as np
from track_helpers import TruthIdentify, altered_identify, segment_template

from mocapkit.track import Labeler, label
from mocapkit.track._labeler import carry_relabel, drop_unconfirmed
from mocapkit.track._shape import repair_by_shape
from mocapkit.trial import PointCloudSequence


def test_open_chain_from_a_wrong_start_is_relabeled(make_trial, monkeypatch):
    """The first identification puts marker 0 on marker 1's point and marker 1 on marker
    2's, leaving marker 2's point out (an open chain, no cycle): the checks relabel the
    three, and the batch labels are right from the first frame."""
    trial = make_trial(300, 100.0, seed=2, n_segments=3, markers_per_segment=4)
    tpl = segment_template(trial, tolerance=400.0)

    def shift(idx, call):
        if call == 1:
            idx[[0, 1, 2]] = [idx[1], idx[2], -1]

    monkeypatch.setattr(
        "mocapkit.track._recover._identify",
        altered_identify(TruthIdentify([(trial, 0, 0)]), shift),
    )
    res = label(PointCloudSequence.from_trial(trial), [tpl])
    assert res.stats["exchanged"] == 1
    np.testing.assert_allclose(res.positions, trial.positions)


def test_confirmed_tracks_outvote_identification(make_trial, monkeypatch):
    """After a check confirmed the tracks, identifications that keep exchanging two
    markers (a near-symmetric pair) change nothing, and do not bring checks closer."""
    trial = make_trial(400, 100.0, seed=3, n_segments=3, markers_per_segment=4)
    tpl = segment_template(trial, tolerance=400.0)

    def flip(idx, call):
        if call > 2:  # right twice, then always exchanged
            idx[[0, 1]] = idx[[1, 0]].copy()

    monkeypatch.setattr(
        "mocapkit.track._recover._identify", altered_identify(TruthIdentify([(trial, 0, 0)]), flip)
    )
    seq = PointCloudSequence.from_trial(trial)
    res = label(seq, [tpl], backward=False)
    assert "exchanged" not in res.stats
    assert res.stats["verified"] <= 5  # frames 10, 30, 70, 150, 310
    np.testing.assert_allclose(res.positions, trial.positions)


def test_carry_relabel_goes_back_to_where_each_track_began():
    F = 10
    assigned = np.tile(np.arange(3), (F, 1))  # slot s holds point s in every frame
    # found at frame 8: slot 0's points are slot 1's since frame 4, slot 1's are 0's
    # since frame 6
    carry_relabel(assigned, 8, [(0, 1, 4), (1, 0, 6)])
    np.testing.assert_array_equal(assigned[:4], np.tile(np.arange(3), (4, 1)))
    np.testing.assert_array_equal(assigned[4:6], [[-1, 0, 2]] * 2)  # 1's old point lost
    np.testing.assert_array_equal(assigned[6:8], [[1, 0, 2]] * 2)
    np.testing.assert_array_equal(assigned[8:], np.tile(np.arange(3), (2, 1)))


def test_drop_unconfirmed_keeps_the_run_through_the_first_agreement():
    assigned = np.array([[5, 1], [6, 1], [-1, 1], [7, 1], [8, 1]])
    out, n = drop_unconfirmed(assigned, np.array([3, -1]))
    np.testing.assert_array_equal(out[:, 0], [-1, -1, -1, 7, 8])
    np.testing.assert_array_equal(out[:, 1], assigned[:, 1])
    assert n == 2


def _foot(F: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Four markers of a rigid foot moving along x, and its links (all six pairs)."""
    shape = np.array([[0.0, 0, 0], [200, 0, 0], [180, 70, 0], [60, 40, 60]])
    t = np.arange(F)[:, None, None]
    pos = shape[None] + t * np.array([5.0, 0, 0]) + rng.normal(0, 0.5, (F, 4, 3))
    link = np.array([(a, b) for a in range(4) for b in range(a + 1, 4)])
    return pos, link


def test_repair_by_shape_exchanges_a_run_of_close_markers():
    rng = np.random.default_rng(0)
    pos, link = _foot(200, rng)
    points = pos.reshape(-1, 3)  # point 4 f + m is marker m of frame f
    truth = np.arange(800).reshape(200, 4)
    truth[[118, 119, 160, 161], 1] = -1  # occlusions, where the tracker exchanged them
    assigned = truth.copy()
    assigned[120:160, [1, 2]] = truth[120:160, [2, 1]]  # toe and fifth metatarsal
    out, n = repair_by_shape(assigned, points, link, floor=2.0)
    assert n == 1
    np.testing.assert_array_equal(out, truth)
    clean, n = repair_by_shape(truth, points, link, floor=2.0)
    assert n == 0 and (clean == truth).all()


def test_a_coasting_marker_keeps_to_half_its_shortest_link(make_trial):
    """Marker 0 is hidden: predicted over several frames with the accelerations a body
    can reach, its gate soon spans its neighbours' places. A point beyond half its
    shortest link (where a lost neighbour, or a ghost, could be) is not taken."""
    trial = make_trial(60, 100.0, seed=4, n_segments=2, markers_per_segment=4)
    tpl = segment_template(trial, tolerance=60.0)  # loose: the links do not reject it
    pos = trial.positions
    T = pos.shape[1]
    lab = Labeler([tpl], rate=100.0, identify=False, verify_every=0)
    for f in range(30):
        lab.push(pos[f], known=np.arange(T))
    reach = max(0.5 * lab.link_lo[lab._slot_links[0]].min(), 10.0)
    taken = []
    for f in range(30, 35):  # from frame 32 a point 1.5 reaches from marker 0
        pts = pos[f, 1:]
        if f >= 32:
            pts = np.vstack([pts, pos[f, 0] + [1.5 * reach, 0.0, 0.0]])
            # inside the gate of the coasting marker
            assert lab.gate * (lab.kf.P[0, 0, 0] + lab.kf.r) > (1.5 * reach) ** 2
        out = lab.push(pts)
        if f >= 32:
            taken.append(int(out[-1]))
    assert taken == [-1] * 3


def test_handedness_tells_mirror_markers_apart():
    """Toe and fifth metatarsal equally far from heel and ankle: distances cannot tell
    them apart, the sign of the volume they span with heel and ankle can."""
    rng = np.random.default_rng(1)
    heel, ankle = [0.0, 0, 0], [60.0, 0, 80]
    toe, mt5 = [200.0, 35, 0], [200.0, -35, 0]  # mirror images across the x-z plane
    shape = np.array([heel, ankle, toe, mt5])
    F = 200
    turn = np.linspace(0, 0.5, F)
    rot = np.stack(
        [
            [np.cos(turn), -np.sin(turn), 0 * turn],
            [np.sin(turn), np.cos(turn), 0 * turn],
            [0 * turn, 0 * turn, 1 + 0 * turn],
        ]
    ).transpose(2, 0, 1)
    pos = np.einsum("fij,mj->fmi", rot, shape) + rng.normal(0, 0.3, (F, 4, 3))
    points = pos.reshape(-1, 3)
    link = np.array([(a, b) for a in range(4) for b in range(a + 1, 4)])
    truth = np.arange(4 * F).reshape(F, 4)
    truth[[80, 81, 150], 3] = -1
    assigned = truth.copy()
    assigned[82:150, [2, 3]] = truth[82:150, [3, 2]]
    out, _ = repair_by_shape(assigned, points, link, floor=2.0)
    assert (out[82:150] != truth[82:150]).any()  # distances alone: no decision
    out, n = repair_by_shape(assigned, points, link, floor=2.0, reference=shape)
    assert n == 1
    np.testing.assert_array_equal(out, truth)
    clean, n = repair_by_shape(truth, points, link, floor=2.0, reference=shape)
    assert n == 0
