"""Mirrored symmetric groups read against their neighbours (track/_mirror.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._mirror import candidate_groups, repair_mirrored_groups, symmetries

# a head band (left/right front, left/right back) above a trunk: C7, shoulders, sternum
BAND = np.array([[-31.0, 60, 1700], [31, 60, 1700], [-75, -70, 1700], [75, -70, 1700]])
TRUNK = np.array([[0.0, -90, 1480], [-180, -20, 1430], [180, -20, 1430], [0, 80, 1350]])
REFERENCE = np.vstack([BAND, TRUNK])


def _poses(n_frames: int = 120) -> np.ndarray:
    """(F, 8, 3): the body turning about the vertical and nodding its head."""
    t = np.arange(n_frames) / 60.0
    out = np.empty((n_frames, 8, 3))
    for f, (turn, nod) in enumerate(zip(1.2 * t, 0.3 * np.sin(2 * t), strict=True)):
        c, s = np.cos(nod), np.sin(nod)
        pivot = np.array([0, -60, 1560])
        nodded = (BAND - pivot) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T + pivot
        body = np.vstack([nodded, TRUNK])
        c, s = np.cos(turn), np.sin(turn)
        out[f] = body @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [400 * t[f], 0, 0]
    return out


def _as_points(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (F * M, 3) and the assignment (F, M) that labels each one right."""
    F, M, _ = poses.shape
    return poses.reshape(-1, 3), np.arange(F * M).reshape(F, M)


def test_a_head_band_is_symmetric_and_a_trunk_is_not():
    orders = symmetries(BAND)
    assert any((p == [1, 0, 3, 2]).all() for p in orders)  # left and right exchanged
    assert symmetries(np.array([[0.0, 0, 0], [100, 0, 0], [0, 160, 0]])) == []  # scalene
    assert any(set(g.tolist()) == {0, 1, 2, 3} for g in candidate_groups(REFERENCE))


def test_a_mirrored_band_is_exchanged_back_and_a_right_one_is_kept():
    points, right = _as_points(_poses())
    right[[29, 90], 2] = -1  # hidden: the band is found again (and turned about)
    wrong = right.copy()
    wrong[30:90, :4] = right[30:90][:, [1, 0, 3, 2]]
    fixed, n = repair_mirrored_groups(wrong, points, REFERENCE)
    assert n == 1
    np.testing.assert_array_equal(fixed, right)
    kept, n = repair_mirrored_groups(right, points, REFERENCE)
    assert n == 0
    np.testing.assert_array_equal(kept, right)


def test_too_few_neighbours_say_nothing():
    points, right = _as_points(_poses())
    wrong = right.copy()
    wrong[:, :4] = right[:, [1, 0, 3, 2]]
    wrong[:, 5:] = -1  # two of the four neighbours never labeled
    fixed, n = repair_mirrored_groups(wrong, points, REFERENCE)
    assert n == 0
    np.testing.assert_array_equal(fixed, wrong)


def test_qualisys_head_band_is_not_mirrored(data):
    """Qualisys.c3d, template from the first 30 %, the rest as unlabeled trajectories
    (fragments of 20-200 frames, 3 ghosts a frame): the head band came out left for
    right over the whole trial (92.5 % right, 7.4 % wrong); read against its
    neighbours, 98.3 % right and none wrong."""
    from mocapkit.evaluate.labeling import corrupt, name_metrics, truth_names
    from mocapkit.io import read
    from mocapkit.template import build_template
    from mocapkit.track import label

    full = read(data("ezc3d-testFiles/Qualisys.c3d"))
    k = int(0.3 * full.n_frames)
    part = full.select(full.labels)
    part.positions, part.filled = full.positions[:k].copy(), full.filled[:k].copy()
    rest = full.select(full.labels)
    rest.positions, rest.filled = full.positions[k:].copy(), full.filled[k:].copy()
    tpl = build_template(part)[0]
    case = corrupt(rest, [tpl], drop=5, mode="fragment", seed=0, fragment_range=(20, 200))
    res = label(case.data, [tpl])
    scores = name_metrics(res, truth_names(case, tpl))
    assert res.stats["mirror_exchanged"] >= 1
    assert scores["accuracy"] > 0.97  # measured 0.983
    assert scores["wrong_rate"] < 0.005  # measured 0.0
