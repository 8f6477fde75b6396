"""Kalman bank: parity with the textbook matrix filter, motion models, noise."""

import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.track import KalmanBank, process_noise, transition, unit_scale


def _matrix_filter(F, Q, r, x, P, zs):
    """The textbook filter on one axis of one track: x (n,), P (n, n)."""
    H = np.zeros((1, F.shape[0]))
    H[0, 0] = 1.0
    out = []
    for z in zs:
        x = F @ x
        P = F @ P @ F.T + Q
        if z is not None:
            S = H @ P @ H.T + r
            K = P @ H.T / S
            x = x + (K * (z - H @ x)).ravel()
            P = (np.eye(len(x)) - K @ H) @ P
        out.append(x.copy())
    return np.array(out), P


@pytest.mark.parametrize("model", ["cv", "ca"])
def test_bank_matches_matrix_filter(model):
    rng = np.random.default_rng(1)
    bank = KalmanBank(4, 100.0, model=model, acceleration=4e4, noise=1.0, speed=4e3)
    z0 = rng.normal(size=(4, 3)) * 100
    bank.start(np.arange(4), z0)
    x_ref = [np.concatenate([[z0[k, 0]], np.zeros(bank.F.shape[0] - 1)]) for k in range(4)]
    P_ref = bank.P0.copy()
    zs = z0[None] + np.cumsum(rng.normal(size=(30, 4, 3)) * 5, axis=0)
    seen = rng.random((30, 4)) > 0.3
    for k in range(4):
        traj, P = _matrix_filter(
            bank.F,
            bank.Q,
            bank.r,
            x_ref[k],
            P_ref,
            [zs[t, k, 0] if seen[t, k] else None for t in range(30)],
        )
        x_ref[k] = (traj, P)
    for t in range(30):
        bank.predict()
        idx = np.flatnonzero(seen[t])
        bank.update(zs[t, idx], idx)
    for k in range(4):
        traj, P = x_ref[k]
        np.testing.assert_allclose(bank.x[:, k, 0], traj[-1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(bank.P[:, :, k], P, rtol=1e-9, atol=1e-12)


def test_constant_velocity_is_predicted_exactly():
    bank = KalmanBank(1, 50.0, model="cv", acceleration=1e3, noise=0.1, speed=1e3)
    v = np.array([[300.0, -100.0, 50.0]])  # mm/s
    bank.start(np.array([0]), np.zeros((1, 3)))
    for t in range(1, 80):
        bank.predict()
        bank.update(v * t / 50.0)
    bank.predict()
    np.testing.assert_allclose(bank.position[0], v[0] * 80 / 50.0, atol=1e-3)
    np.testing.assert_allclose(bank.velocity[0], v[0], atol=1e-2)


def test_models_and_noise():
    np.testing.assert_allclose(transition(1, 0.1), [[1, 0.1], [0, 1]])
    np.testing.assert_allclose(transition(2, 0.1), [[1, 0.1, 0.005], [0, 1, 0.1], [0, 0, 1]])
    Q = process_noise(1, 0.01, 2.0)
    np.testing.assert_allclose(Q, 4.0 * np.outer([0.5e-4, 0.01], [0.5e-4, 0.01]))
    assert np.all(np.linalg.eigvalsh(process_noise(2, 0.01, 3.0)) >= -1e-18)
    # the gate widens with higher reachable accelerations
    slow = KalmanBank(1, 100.0, acceleration=1e3, noise=1.0, speed=1e3)
    fast = KalmanBank(1, 100.0, acceleration=1e5, noise=1.0, speed=1e3)
    for b in (slow, fast):
        b.predict()
    assert fast.innovation_var()[0] > slow.innovation_var()[0]
    assert unit_scale("mm") == 1000.0 and unit_scale("m") == 1.0
    with pytest.raises(MocapkitError, match="unknown length unit"):
        unit_scale("furlong")
    with pytest.raises(MocapkitError, match="motion model"):
        KalmanBank(1, 100.0, model="jerk", acceleration=1.0, noise=1.0, speed=1.0)


def test_steady_covariances_are_reused_without_changing_the_filter():
    """Tracked together frame after frame the covariances reach a fixed point and are
    reused; partial updates, frames without an update and restarts end that. The states
    stay those of a bank that recomputes everything."""
    rng = np.random.default_rng(0)
    kw = dict(acceleration=120000.0, noise=1.0, speed=4000.0)
    cached, plain = KalmanBank(5, 100.0, **kw), KalmanBank(5, 100.0, **kw)
    steady = 0
    for f in range(400):
        z = rng.normal(size=(5, 3)) * 10 + f
        for kf in (cached, plain):
            if f % 150 == 0:
                kf.start(np.arange(5), z)
                continue
            kf.predict()
            if f % 97 == 50:
                kf.update(z[:3], np.arange(3))
            elif f % 131 != 7:
                kf.update(z)
        plain._unsteady()  # never reuses
        steady += cached._steady is not None
        np.testing.assert_allclose(cached.x, plain.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(cached.P, plain.P, rtol=1e-9, atol=1e-12)
    assert steady > 200


def test_partial_update_corrects_only_its_tracks():
    """An update of some tracks gives them the textbook correction and leaves the others'
    states and covariances bit for bit as predicted."""
    rng = np.random.default_rng(3)
    bank = KalmanBank(6, 100.0, model="ca", acceleration=4e4, noise=1.0, speed=4e3)
    bank.start(np.arange(6), rng.normal(size=(6, 3)))
    bank.predict()
    x0, P0 = bank.x.copy(), bank.P.copy()
    tracks = np.array([4, 0, 2])
    z = rng.normal(size=(3, 3))
    bank.update(z, tracks)
    rest = np.array([1, 3, 5])
    np.testing.assert_array_equal(bank.x[:, rest], x0[:, rest])
    np.testing.assert_array_equal(bank.P[:, :, rest], P0[:, :, rest])
    for k, t in enumerate(tracks):
        S = P0[0, 0, t] + bank.r
        K = P0[:, 0, t] / S
        np.testing.assert_allclose(bank.x[:, t], x0[:, t] + K[:, None] * (z[k] - x0[0, t]))
        np.testing.assert_allclose(bank.P[:, :, t], P0[:, :, t] - np.outer(K, P0[0, :, t]))


def test_steady_innovation_variance_is_that_of_the_prediction():
    bank = KalmanBank(3, 100.0, acceleration=4e4, noise=1.0, speed=4e3)
    bank.start(np.arange(3), np.zeros((3, 3)))
    for _ in range(300):
        bank.predict()
        S = bank.P[0, 0] + bank.r
        np.testing.assert_array_equal(bank.innovation_var(), S)
        bank.update(np.zeros((3, 3)))
    assert bank._steady is not None
