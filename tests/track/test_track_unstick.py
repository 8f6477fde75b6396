"""Tracks that start on wrong points are given up for a fresh identification.

A first frame from elsewhere (8Board1.txt's first frame is 94-620 mm from the second for
every point) under wide gates (a low stated rate, or any rate for a jump this size) sends
the boards' tracks onto their neighbours' points. The link checks then reject most of
them, and anchored identification on the wrong labels left can never complete a board:
before, every board stayed partial for the whole trial (0 % of frames whole at any rate).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_track_report import _board

from mocapkit.track import label
from mocapkit.trial import PointCloudSequence

SHAPES = [
    np.array([[0, 0, 0], [90, 0, 0], [0, 60, 0], [70, 80, 15]], float),
    np.array([[0, 0, 0], [100, 10, 0], [20, 75, 0], [-20, 50, 20]], float),
    np.array([[0, 0, 0], [60, -20, 0], [80, 70, 5], [10, 95, 10]], float),
    np.array([[0, 0, 0], [120, 0, 0], [60, 40, 0], [30, -50, 25]], float),
]
CENTRES = np.array([[0, 0, 1000], [250, 0, 1000], [0, 250, 1000], [250, 250, 1000]], float)


def boards_after_a_bad_first_frame(rate: float, n_frames: int = 300):
    rng = np.random.default_rng(3)
    templates = [_board(f"B{k}", s - s.mean(0)) for k, s in enumerate(SHAPES)]
    frames, truth = [], []
    for f in range(n_frames):
        pts = []
        for k, s in enumerate(SHAPES):
            c, sn = np.cos(0.01 * f + k), np.sin(0.01 * f + k)
            R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
            # frame 0: every board near its neighbour's place
            shift = CENTRES[(k + 1) % 4] + [60, 40, 0] if f == 0 else CENTRES[k] + [f, 0, 0]
            pts.append((s - s.mean(0)) @ R.T + shift)
        p = np.concatenate(pts) + rng.normal(scale=0.1, size=(16, 3))
        order = rng.permutation(len(p))  # point order changes every frame
        frames.append(p[order])
        truth.append(order)  # slot k of the 4 boards' 16 markers is point order == k
    return templates, PointCloudSequence.from_frames(frames, rate=rate), np.concatenate(truth)


@pytest.mark.parametrize("rate", [30.0, 100.0])
def test_boards_recover_from_tracks_on_wrong_points(rate):
    templates, seq, truth = boards_after_a_bad_first_frame(rate)
    res = label(seq, templates)
    labeled = res.labels >= 0
    assert (res.labels[labeled] == truth[labeled]).mean() >= 0.99
    whole = [(res.assigned[:, s] >= 0).all(axis=1) for s in res.instances]
    assert res.stats.get("unstuck", 0) >= 1
    assert min(w.mean() for w in whole) >= 0.9  # before: 0.0 for every board
    assert np.all(whole, axis=0)[100:].all()  # and whole from then on
