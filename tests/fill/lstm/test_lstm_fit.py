"""The rotations, the sub-sampled fit and the edge poses of the neighbourhood fit."""

from __future__ import annotations

import dataclasses

import numpy as np
from test_lstm_segment import _setup

from mocapkit.fill.lstm._fit import _kabsch_svd, kabsch_rotations


def test_newton_rotations_match_the_svd_reference():
    rng = np.random.default_rng(3)
    n = 400
    R_true = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    P = rng.normal(size=(n, 5, 3)) * [100.0, 80.0, 30.0]
    P[:20, :, 2] = 0.0                                   # planar: det(H) ~ 0, SVD path
    Y = P @ np.swapaxes(R_true, 1, 2) + rng.normal(size=P.shape)
    H = np.swapaxes(P, 1, 2) @ Y
    H[20:40] *= -1.0                                     # reflections: SVD path
    H[40] = 0.0                                          # degenerate
    R = kabsch_rotations(H)
    np.testing.assert_allclose(R, _kabsch_svd(H), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R[41:]), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[41:] @ np.swapaxes(R[41:], 1, 2),
                               np.broadcast_to(np.eye(3), (n - 41, 3, 3)), atol=1e-12)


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
    X = X * (1.0 + rng.normal(scale=0.3, size=X.shape))   # every bone direction off
    hidden = np.where(fill[..., None], np.nan, Y)
    plain = feat.positions(X, hidden, centre, fill, False)
    edged = dataclasses.replace(feat, edge_poses=True).positions(X, hidden, centre, fill,
                                                                 False)
    err_plain = np.linalg.norm(plain[fill] - Y[fill], axis=1).mean()
    err_edged = np.linalg.norm(edged[fill] - Y[fill], axis=1).mean()
    assert err_plain > 10.0 and err_edged < 0.25 * err_plain
    np.testing.assert_array_equal(edged[~fill], Y[~fill])
