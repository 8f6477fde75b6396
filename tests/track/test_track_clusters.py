"""A segment whose markers are all lost is found whole by its shape (track/_clusters.py)."""

from __future__ import annotations

import numpy as np

from mocapkit.track._clusters import (
    clusters_from_reference,
    find_lost_clusters,
    rigid_in,
    segments_by_shape,
)

# a right foot (heel, toe, lateral, top: not in one plane), its shank above, a trunk
FOOT = np.array([[0.0, -50, 0], [0, 150, 0], [45, 60, 10], [0, 90, 55]])
SHANK = np.array([[0.0, 0, 250], [40, 10, 300], [0, -30, 380]])
TRUNK = np.array([[0.0, 0, 1300], [150, 0, 1300], [-150, 0, 1300], [0, 60, 1100]])
REFERENCE = np.vstack([FOOT + [100, 0, 0], SHANK + [100, 0, 0], TRUNK])
FOOT_ROWS = [0, 1, 2, 3]


def _turned(points: np.ndarray, angle: float, about: np.ndarray) -> np.ndarray:
    """``points`` turned by ``angle`` about the x axis through ``about``."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return (points - about) @ rot.T + about


def _frame(angle: float = 0.6) -> np.ndarray:
    """The set with the foot pointed down by ``angle`` about the ankle, and moved."""
    pose = REFERENCE.copy()
    pose[FOOT_ROWS] = _turned(pose[FOOT_ROWS], angle, np.array([100.0, 0, 60]))
    return pose + [300.0, 40, 0]


def _lost_foot(points: np.ndarray) -> np.ndarray:
    """Every marker labeled (marker k is point k) but the foot's."""
    idx = np.arange(len(REFERENCE), dtype=np.int64)
    idx[FOOT_ROWS] = -1
    return idx


def test_clusters_are_four_close_markers_not_in_one_plane():
    clusters = clusters_from_reference(REFERENCE, 1.0)
    sets = [set(m.tolist()) for m in clusters.members]
    assert set(FOOT_ROWS) in sets
    # a foot twice as large, far away, is another cluster, after the more compact one
    two = clusters_from_reference(np.vstack([2.0 * FOOT + [3000.0, 0, 0], FOOT]), 1.0)
    assert [set(m.tolist()) for m in two.members] == [{4, 5, 6, 7}, {0, 1, 2, 3}]
    flat = np.vstack([REFERENCE[:, :2], REFERENCE[:, :2]])  # every marker at z = 0
    assert clusters_from_reference(np.c_[flat, np.zeros(len(flat))], 1.0) is None


def test_a_lost_foot_is_found_whole_on_its_own_points():
    clusters = clusters_from_reference(REFERENCE, 1.0)
    points = _frame()
    ghosts = points[FOOT_ROWS].mean(axis=0) + np.array([[90.0, 0, 0], [0, 120, 40]])
    cloud = np.vstack([points, ghosts])
    idx = _lost_foot(points)
    assert find_lost_clusters(idx, cloud, clusters) >= 1
    found = idx[FOOT_ROWS] >= 0
    assert found.sum() >= 3
    np.testing.assert_array_equal(idx[FOOT_ROWS][found], np.array(FOOT_ROWS)[found])


def test_the_mirror_image_of_a_foot_is_not_taken_for_it():
    clusters = clusters_from_reference(REFERENCE, 1.0)
    points = _frame()
    centre = points[FOOT_ROWS].mean(axis=0)
    mirrored = points.copy()  # the left foot where the right one should be: x mirrored
    mirrored[FOOT_ROWS, 0] = 2 * centre[0] - points[FOOT_ROWS, 0]
    idx = _lost_foot(mirrored)
    find_lost_clusters(idx, mirrored, clusters)
    assert (idx[FOOT_ROWS] < 0).all()


def test_two_sets_that_fit_alike_are_left_alone():
    clusters = clusters_from_reference(REFERENCE, 1.0)
    points = _frame()
    twin = points[FOOT_ROWS] + [0.0, 0, 25]  # a second foot-shaped set beside it
    idx = _lost_foot(points)
    find_lost_clusters(idx, np.vstack([points, twin]), clusters)
    assert (idx[FOOT_ROWS] < 0).all()


def test_a_foot_far_from_every_anchor_is_not_taken():
    clusters = clusters_from_reference(REFERENCE, 1.0)
    points = _frame()
    points[FOOT_ROWS] += [0.0, 2000, 0]  # two metres from its shank: a ghost pattern
    idx = _lost_foot(points)
    find_lost_clusters(idx, points, clusters)
    assert (idx[FOOT_ROWS] < 0).all()


def test_clusters_seen_bending_are_dropped_and_unseen_ones_kept():
    # three markers on a thigh and one on the shank, close in the reference pose
    knee = np.array([[0.0, 0, 0], [100, 0, 0], [20, 60, 0], [70, -30, 50]])
    clusters = clusters_from_reference(knee, 1.0)
    assert clusters is not None and len(clusters.members) == 1
    angles = np.linspace(0.0, 1.6, 40)
    whole = np.stack([_turned(knee, a, np.zeros(3)) for a in angles])
    bent = np.stack([np.vstack([knee[:3], _turned(knee[3:], a, np.zeros(3))]) for a in angles])
    assert rigid_in(clusters, whole, 20) is not None  # turning whole keeps its shape
    assert rigid_in(clusters, bent, 20) is None  # the shank marker turned about the knee
    unseen = bent.copy()
    unseen[:, 3] = np.nan  # never seen whole: nothing known, so kept
    assert rigid_in(clusters, unseen, 20) is not None


def _turn(angle: float, axis: int) -> np.ndarray:
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = (
        np.cos(angle),
        -np.sin(angle),
        np.sin(angle),
        np.cos(angle),
    )
    return r


def test_segments_are_found_by_their_shape_alone_wherever_their_joints_are():
    """Two rigid segments (4 and 5 markers) and two loose markers: each segment moved on
    its own (a skeleton's default pose holds the joints elsewhere) among ghosts is found
    by its shape, every marker on its point; the mirror image of a segment is not
    taken; a segment with a hidden basis marker is left to the rest."""
    rng = np.random.default_rng(4)
    # a solid four: no rotation fits its mirror image (23.7 mm off, tolerance 10.1)
    solid = [[0.0, 0.0, 0.0], [150.0, 0.0, 0.0], [20.0, 100.0, 0.0], [100.0, 70.0, 120.0]]
    thorax = [[0.0, 0.0, 0.0], [0.0, 120.0, 10.0], [70.0, 20.0, 0.0], [30.0, 60.0, 90.0]]
    thorax += [[-40.0, 80.0, 150.0]]
    ref = np.vstack(
        [solid, np.add(thorax, [0.0, 0.0, 600.0]), rng.normal(scale=300.0, size=(2, 3))]
    )
    groups = [[0, 1, 2, 3], [4, 5, 6, 7, 8]]
    now = ref.copy()
    now[:4] = ref[:4] @ _turn(0.7, 2).T + [400.0, 0.0, 0.0]
    now[4:9] = ref[4:9] @ _turn(-1.1, 0).T + [-300.0, 200.0, 100.0]
    ghosts = rng.uniform(-800.0, 800.0, size=(6, 3))
    points = np.vstack([now, ghosts])
    order = rng.permutation(len(points))
    points = points[order]
    where = np.argsort(order)  # marker k is at row where[k]
    idx = segments_by_shape(points, ref, groups, 1.0)
    np.testing.assert_array_equal(idx[:9], where[:9])
    assert (idx[9:] == -1).all()
    mirrored = points.copy()
    mirrored[where[:4]] = mirrored[where[:4]] * [-1.0, 1.0, 1.0]  # the first segment's mirror
    idx = segments_by_shape(mirrored, ref, groups, 1.0)
    assert (idx[:4] == -1).all() and (idx[4:9] == where[4:9]).all()
    hidden = np.delete(points, where[0], axis=0)
    idx = segments_by_shape(hidden, ref, groups, 1.0)
    assert (idx[:4] == -1).all()
