"""Swap repair, single-frame excursions, short runs and fragment voting."""

import numpy as np

from mocapkit.track import detect_swaps, drop_spikes, fragment_ids, repair_swaps, vote_fragments
from mocapkit.track._labeler import drop_short_runs


def _two_markers(F=60):
    t = np.arange(F) / 100.0
    a = np.stack([1000 * t, np.zeros(F), np.zeros(F)], axis=1)
    b = a + np.array([0.0, 80.0, 0.0])
    points = np.concatenate([a, b])  # point f is a at frame f, point F + f is b
    assigned = np.stack([np.arange(F), F + np.arange(F)], axis=1)
    return points, assigned


def test_swap_is_found_and_undone():
    points, truth = _two_markers()
    swapped = truth.copy()
    swapped[20:45] = swapped[20:45, ::-1]  # exchanged from frame 20, back at 45
    found = detect_swaps(swapped, points, [np.array([0, 1])], jump=20.0)
    assert [(s.frame, s.a, s.b) for s in found] == [(20, 0, 1), (45, 0, 1)]
    fixed, done = repair_swaps(swapped, points, [np.array([0, 1])], jump=20.0)
    np.testing.assert_array_equal(fixed, truth)
    assert len(done) == 1
    # a swap that lasts to the end: the shorter side is exchanged
    late = truth.copy()
    late[50:] = late[50:, ::-1]
    fixed, done = repair_swaps(late, points, [np.array([0, 1])], jump=20.0)
    np.testing.assert_array_equal(fixed, truth)
    # nothing to repair on clean labels, or across instances
    assert detect_swaps(truth, points, [np.array([0, 1])], jump=20.0) == []
    assert detect_swaps(swapped, points, [np.array([0]), np.array([1])], jump=20.0) == []


def test_single_frame_excursion_is_unlabeled():
    points, truth = _two_markers()
    ghost = np.array([[300.0, 40.0, 0.0]])
    pts = np.concatenate([points, ghost])
    bad = truth.copy()
    bad[30, 0] = len(points)  # a ghost 40 mm off taken for one frame
    out, n = drop_spikes(bad, pts, jump=10.0)
    assert n == 1 and out[30, 0] == -1
    np.testing.assert_array_equal(np.delete(out, 30, axis=0), np.delete(truth, 30, axis=0))


def test_short_runs_are_dropped():
    a = np.full((10, 2), -1)
    a[2:4, 0] = [5, 6]  # 2 frames
    a[:, 1] = np.arange(10)
    out, n = drop_short_runs(a, 3)
    assert n == 2 and (out[:, 0] == -1).all()
    np.testing.assert_array_equal(out[:, 1], np.arange(10))


def test_fragments_vote_and_split():
    # channel 0 over 20 frames: marker 3 for frames 0-9 (one tracker miss, one wrong
    # label), then wrongly joined to marker 7 for frames 10-19
    frame_of = np.arange(20)
    channel = np.zeros(20, dtype=int)
    labels = np.array([3, 3, -1, 3, 3, 5, 3, 3, 3, 3] + [7] * 10)
    frag = fragment_ids(channel, frame_of)
    assert (frag == 0).all()
    out, splits = vote_fragments(labels, frag, frame_of)
    np.testing.assert_array_equal(out, [3] * 10 + [7] * 10)
    assert splits == 1
    # a gap in a channel starts a new fragment
    ids = fragment_ids(np.array([0, 0, 0, 1]), np.array([0, 1, 3, 0]))
    assert ids[0] == ids[1] != ids[2] and ids[3] not in ids[:3]


def test_vote_never_gives_one_label_twice_in_a_frame():
    # two fragments of one frame range both voted to slot 2; the tracker chose point 1
    frame_of = np.array([0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5])
    frag = np.array([0, 1] * 6)
    labels = np.array([2, -1, 2, -1, 2, -1, 2, -1, 2, -1, -1, 2])
    out, _ = vote_fragments(labels, frag, frame_of, min_run=3)
    for f in range(6):
        row = out[frame_of == f]
        assert np.count_nonzero(row == 2) <= 1
    assert out[11] == 2 and out[10] == -1
