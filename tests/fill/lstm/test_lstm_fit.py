"""The rotations, the sub-sampled fit and the edge poses of the neighbourhood fit."""

from __future__ import annotations

import dataclasses

import numpy as np
from test_lstm_segment import _setup

from _marks import needs_core
from mocapkit._backend import backend
from mocapkit._geometry import kabsch_rotations, kabsch_svd, rigid_fits, rigid_fits_numpy
from mocapkit.fill.lstm._fit import (
    distance_spread,
    distance_spread_numpy,
    onto_bones,
    onto_bones_numpy,
)


def test_newton_rotations_match_the_svd_reference():
    rng = np.random.default_rng(3)
    n = 400
    R_true = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    P = rng.normal(size=(n, 5, 3)) * [100.0, 80.0, 30.0]
    P[:20, :, 2] = 0.0  # planar: det(H) ~ 0, SVD path
    Y = P @ np.swapaxes(R_true, 1, 2) + rng.normal(size=P.shape)
    H = np.swapaxes(P, 1, 2) @ Y
    H[20:40] *= -1.0  # reflections: SVD path
    H[40] = 0.0  # degenerate
    R = kabsch_rotations(H)
    np.testing.assert_allclose(R, kabsch_svd(H), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R[41:]), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        R[41:] @ np.swapaxes(R[41:], 1, 2), np.broadcast_to(np.eye(3), (n - 41, 3, 3)), atol=1e-12
    )


@needs_core
def test_rigid_fits_in_cpp_match_the_numpy_reference(monkeypatch):
    """The C++ fits (Newton polar factor) and the NumPy reference agree, also where the
    C++ leaves a fit to the SVD (planar, reflected, degenerate) and with zero weights."""
    rng = np.random.default_rng(5)
    n, S = 300, 7
    R_true = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    P = rng.normal(size=(n, S, 3)) * [100.0, 80.0, 30.0]
    P[:20, :, 2] = 0.0  # planar
    Y = P @ np.swapaxes(R_true, 1, 2) + rng.normal(size=(n, S, 3)) + [500.0, 0.0, 900.0]
    Y[20:40] = -Y[20:40]  # reflected
    P[40], Y[40] = 0.0, 1.0  # degenerate
    w = rng.uniform(0.0, 1.0, size=(n, S))
    w[50:60, :3] = 0.0  # neighbours not seen
    w /= w.sum(axis=1, keepdims=True)
    out, res = rigid_fits(P, Y, w)
    ref_out, ref_res = rigid_fits_numpy(P, Y, w)
    np.testing.assert_allclose(out, ref_out, atol=1e-8)
    np.testing.assert_allclose(res, ref_res, atol=1e-8)
    with backend("python"):  # the fallback is the reference
        np.testing.assert_array_equal(rigid_fits(P, Y, w)[0], ref_out)


@needs_core
def test_spread_and_bone_projection_in_cpp_match_the_numpy_references(body_trial):
    rng = np.random.default_rng(2)
    Y = np.concatenate([body_trial.positions] * 8)  # 2400 frames: every 2nd one counted
    observed = rng.random(Y.shape[:2]) > 0.3
    observed[:, 4] = False
    observed[5, 4] = True  # seen once: an infinite spread
    Y = np.where(observed[..., None], Y, np.nan)
    near = [0, 2, 3, 4, 7]
    for k in (1, 6):
        got, ref = (
            distance_spread(k, near, Y, observed),
            distance_spread_numpy(k, near, Y, observed),
        )
        assert np.isinf(got[3]) and np.isinf(ref[3])
        # (sums in another order: rigid pairs, s.d. ~0, differ by the rounding of
        # E[d^2] - E[d]^2 at 100 mm, ~1e-5 mm)
        np.testing.assert_allclose(got[[0, 1, 2, 4]], ref[[0, 1, 2, 4]], rtol=1e-9, atol=1e-4)
    x = Y[:300, 1] + rng.normal(0.0, 20.0, (300, 3))
    x[7] = np.nan
    parent, child = Y[:300, 0].copy(), Y[:300, 2].copy()
    child[:50] = np.nan  # one end only there
    child[60:70] = parent[60:70] = np.nan  # no end: kept
    ends = [(parent, 120.0), (child, 90.0)]
    np.testing.assert_allclose(onto_bones(x, ends, 20), onto_bones_numpy(x, ends, 20), atol=1e-9)
    np.testing.assert_array_equal(onto_bones(x, ends, 20)[60:70], x[60:70])


def _gap_case(body_trial, k_name="S1M2"):
    feat, Y = _setup(body_trial, segment=2)
    centre = feat.centre(Y)
    X, _ = feat.features(Y, centre)
    fill = np.zeros(Y.shape[:2], dtype=bool)
    k = body_trial.index(k_name)
    fill[80:200, k] = True
    return feat, Y, centre, X, fill, k


def test_fit_at_every_other_frame_stays_close_and_keeps_observations(body_trial):
    feat, Y, centre, X, fill, k = _gap_case(body_trial)
    t = np.arange(len(X))[:, None, None] / body_trial.rate
    phase = np.arange(X.shape[1])[:, None] + 2.0 * np.arange(3)
    X = X * (1.0 + 0.3 * np.sin(2.0 * t + phase))  # a smooth error in every direction
    hidden = np.where(fill[..., None], np.nan, Y)
    one = feat.positions(X, hidden, centre, fill, True, body_trial.rate)
    two = feat.positions(X, hidden, centre, fill, True, body_trial.rate, every=2)
    np.testing.assert_array_equal(two[~fill], Y[~fill])
    np.testing.assert_allclose(two[81:200:2, k], one[81:200:2, k], atol=1e-9)  # fitted
    between = two[80:200:2, k] - one[80:200:2, k]  # interpolated, then onto the bones
    assert 0 < np.abs(between).max() < 0.05 * np.abs(one[fill] - Y[fill]).max()


def test_edge_poses_place_a_marker_of_a_rigid_segment(body_trial):
    """A distorted predicted pose misplaces the marker; the observed pose at the gap's
    edges, rigid with its own segment's markers, explains them far better and wins."""
    feat, Y, centre, X, fill, k = _gap_case(body_trial)
    rng = np.random.default_rng(1)
    X = X * (1.0 + rng.normal(scale=0.3, size=X.shape))  # every bone direction off
    hidden = np.where(fill[..., None], np.nan, Y)
    plain = feat.positions(X, hidden, centre, fill, False)
    edged = dataclasses.replace(feat, edge_poses=True).positions(X, hidden, centre, fill, False)
    err_plain = np.linalg.norm(plain[fill] - Y[fill], axis=1).mean()
    err_edged = np.linalg.norm(edged[fill] - Y[fill], axis=1).mean()
    assert err_plain > 10.0 and err_edged < 0.25 * err_plain
    np.testing.assert_array_equal(edged[~fill], Y[~fill])
