"""Kabsch, rigid-body and pattern fills; learned segments."""

import numpy as np
from scipy.spatial.transform import Rotation

from mocapkit.fill import kabsch, learn_segments, pattern_fill, rigid_fill


def test_kabsch_recovers_rotations_batched():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(5, 3))
    rot = Rotation.random(20, random_state=1).as_matrix()
    t = rng.normal(size=(20, 3))
    dst = np.einsum("fij,kj->fki", rot, src) + t[:, None]
    r, tt = kabsch(src, dst)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(tt, t, atol=1e-9)
    # a mirrored target still yields a proper rotation
    r2, _ = kabsch(src, src * [1, 1, -1])
    assert np.isclose(np.linalg.det(r2), 1.0)


def test_rigid_fill_is_exact_on_a_rigid_segment(body_trial):
    x = body_trial.positions.copy()
    truth = x[100:160, 1].copy()
    x[100:160, 1] = np.nan
    est = rigid_fill(x, 1, 100, 160, [0, 2, 3])
    np.testing.assert_allclose(est, truth, atol=1e-6)
    assert rigid_fill(x, 1, 100, 160, [0, 2]) is None  # needs 3 donors


def test_pattern_fill_follows_a_translating_donor():
    t = np.arange(100.0)
    donor = np.stack([np.sin(t / 9) * 50, t, 0 * t], axis=1)
    marker = donor + [10.0, 0, 5]
    x = np.stack([marker, donor], axis=1)
    x[40:70, 0] = np.nan
    np.testing.assert_allclose(pattern_fill(x, 0, 40, 70, [1]), marker[40:70], atol=1e-9)


def test_learned_segments_are_the_rigid_bodies(body_trial):
    groups = learn_segments(body_trial)
    assert sorted(map(sorted, groups)) == [[4 * s + k for k in range(4)] for s in range(5)]
