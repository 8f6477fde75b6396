"""Labels shifted along a limb are moved to the marker they belong to (track/_shifted.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._shifted import repair_shifted_labels

# shoulder, elbow, forearm, wrist, then a trunk: the static trial's elbow bent
SHOULDER, ELBOW, FOREARM, WRIST = 0, 1, 2, 3
REFERENCE = np.array(
    [
        [0.0, 0, 1400],  # shoulder
        [0, 0, 1100],  # elbow
        [0, 150, 1100],  # forearm: bent forward at the elbow
        [0, 270, 1100],  # wrist
        [-150, 0, 1450],
        [150, -20, 1450],
        [0, -100, 1200],
    ]
)


def _walk(n_frames: int = 80) -> np.ndarray:
    """(F, 7, 3): the arm straight down and swinging, the trunk walking forward."""
    out = np.empty((n_frames, 7, 3))
    for f in range(n_frames):
        swing = 0.3 * np.sin(f / 10.0)
        down = np.array([0.0, np.sin(swing), -np.cos(swing)])
        arm = [REFERENCE[SHOULDER] + r * down for r in (0.0, 300.0, 450.0, 570.0)]
        out[f] = np.vstack([arm, REFERENCE[4:]]) + [0.0, 10.0 * f, 0]
    return out


def _labeled(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    F, M, _ = poses.shape
    return poses.reshape(-1, 3), np.arange(F * M).reshape(F, M)


def test_a_forearm_labeled_as_the_wrist_is_moved_to_the_forearm():
    points, right = _labeled(_walk())
    shifted = right.copy()
    shifted[:, WRIST] = right[:, FOREARM]  # the forearm's point named the wrist
    shifted[:, FOREARM] = -1
    fixed, counts = repair_shifted_labels(shifted, points, REFERENCE)
    assert counts == {"moved": 1, "dropped": 0}
    np.testing.assert_array_equal(fixed[:, FOREARM], right[:, FOREARM])
    assert (fixed[:, WRIST] == -1).all()


def test_labels_that_fit_their_mates_are_kept():
    points, right = _labeled(_walk())
    partial = right.copy()
    partial[:, FOREARM] = -1  # a marker left out is no reason to move the others
    fixed, counts = repair_shifted_labels(partial, points, REFERENCE)
    assert counts == {"moved": 0, "dropped": 0}
    np.testing.assert_array_equal(fixed, partial)


def test_nothing_moves_where_two_free_markers_fit_alike():
    reference = REFERENCE.copy()
    reference[5] = reference[FOREARM] + [0.0, 0, 0.5]  # another marker, as far from the elbow
    points, right = _labeled(_walk())
    shifted = right.copy()
    shifted[:, WRIST] = right[:, FOREARM]
    shifted[:, [FOREARM, 5]] = -1
    fixed, counts = repair_shifted_labels(shifted, points, reference)
    assert counts == {"moved": 0, "dropped": 0}
    np.testing.assert_array_equal(fixed, shifted)
    # a doubtful marker's stretch that fits no marker clearly is unlabeled instead
    doubtful = np.zeros(len(reference), dtype=bool)
    doubtful[WRIST] = True
    fixed, counts = repair_shifted_labels(shifted, points, reference, doubtful=doubtful)
    assert counts == {"moved": 0, "dropped": 1}
    assert (fixed[:, WRIST] == -1).all()
    np.testing.assert_array_equal(fixed[:, :WRIST], shifted[:, :WRIST])


def test_percentiles_by_sorting_equal_numpy_s():
    from mocapkit.track._shifted import _percentiles

    rng = np.random.default_rng(0)
    d = rng.normal(100.0, 5.0, size=(57, 9))
    d[rng.random(d.shape) < 0.3] = np.nan
    d[0] = 1.0  # every column holds a finite value
    got = np.array(_percentiles(d, (5.0, 50.0, 95.0)))
    np.testing.assert_allclose(got, np.nanpercentile(d, [5, 50, 95], axis=0))
