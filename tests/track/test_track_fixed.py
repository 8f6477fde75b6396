"""Markers fixed in the lab are labeled at their static position (track/_fixed.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._fixed import fixed_markers, label_fixed_markers

BLOCK = np.array([[-600.0, 260, 25], [-930, -120, 35]])  # a starting block's two markers
BODY = np.array([[0.0, 0, 1000], [0, 150, 1000]])  # the runner's, standing in the static
REFERENCE = np.vstack([BODY, BLOCK])


def _frames(n_frames: int = 50, hidden: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Points and offsets: the runner moving away, the block still (its first marker
    hidden in the first ``hidden`` frames), a ghost by the block."""
    frames = []
    for f in range(n_frames):
        body = BODY + [20.0 * f, 0, 0]
        block = BLOCK[1:] if f < hidden else BLOCK
        frames.append(np.vstack([body, block, BLOCK[1] + [0.0, 0, 40]]))
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in frames])])
    return np.vstack(frames), offsets


def test_the_block_is_found_and_the_runner_is_not():
    points, offsets = _frames()
    fixed = fixed_markers(points, offsets, REFERENCE)
    assert sorted(fixed) == [2, 3]
    assert (fixed[2][:3] == -1).all() and (fixed[2][3:] >= 0).all()
    np.testing.assert_allclose(points[fixed[3]], np.broadcast_to(BLOCK[1], (50, 3)))


def test_a_fixed_marker_is_labeled_on_its_point_and_nowhere_else():
    points, offsets = _frames()
    fixed = fixed_markers(points, offsets, REFERENCE)
    assigned = np.full((50, 4), -1, dtype=np.int64)
    assigned[:, 0] = offsets[:-1]  # the runner's first marker, right
    assigned[:, 2] = offsets[:-1] + 1  # the block's label on the runner's second marker
    assigned[:3, 1] = offsets[:3] + 2  # and the block's point taken by the runner's
    out = label_fixed_markers(assigned, fixed)
    np.testing.assert_array_equal(out[:, 0], assigned[:, 0])
    np.testing.assert_array_equal(out[:, 2], fixed[2])  # hidden frames: unlabeled
    assert (out[:3, 1] == -1).all()  # the block's point is the block's
    assert (out[:, 3] == fixed[3]).all()


def test_nothing_is_fixed_in_a_reference_of_another_frame():
    points, offsets = _frames()
    assert fixed_markers(points, offsets, REFERENCE + [0.0, 500, 0]) == {}
