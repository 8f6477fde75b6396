"""Linear, cubic and Woltring quintic interpolation of one trajectory."""

import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.fill import linear_fill, spline_fill, woltring_fill, woltring_gcv
from mocapkit.fill._interp import _penalty_banded, _penalty_dense


def _series(fn, n=80, gap=(30, 45)):
    t = np.arange(n, dtype=float)
    x = np.stack([fn(t), 2 * fn(t) + 1, -fn(t)], axis=1)
    y = x.copy()
    y[gap[0] : gap[1]] = np.nan
    return x, y, np.arange(*gap)


def test_linear_exact_on_lines():
    x, y, rows = _series(lambda t: 3 * t - 2)
    np.testing.assert_allclose(linear_fill(y, rows), x[rows], atol=1e-9)


def test_spline_exact_on_cubics_linear_is_not():
    x, y, rows = _series(lambda t: 1e-3 * (t - 40) ** 3 + 0.1 * t**2)
    np.testing.assert_allclose(spline_fill(y, rows), x[rows], atol=1e-6)
    assert np.abs(linear_fill(y, rows) - x[rows]).max() > 1.0


def test_woltring_reproduces_a_quintic_in_the_gap():
    # the discrete quintic spline with little smoothing bridges a gap in a quintic
    x, y, rows = _series(lambda t: 1e-6 * (t - 40) ** 5 + 1e-3 * t**3)
    assert np.abs(woltring_fill(y, rows, smoothing=1e-4) - x[rows]).max() < 1e-2
    assert np.abs(spline_fill(y, rows) - x[rows]).max() > 0.1


def test_penalty_banded_matches_dense():
    n = 12
    ab = _penalty_banded(n)
    dense = _penalty_dense(n)
    for k in range(4):  # diagonal k above the main one
        np.testing.assert_allclose(ab[3 - k, k:], np.diag(dense, k))


def test_gcv_smooths_noise_more_than_clean_data():
    rng = np.random.default_rng(0)
    t = np.arange(300) / 100.0
    clean = np.stack([np.sin(2 * t), np.cos(3 * t), t], axis=1) * 100
    noisy = clean + rng.normal(scale=2.0, size=clean.shape)
    assert woltring_gcv(noisy) > 10 * woltring_gcv(clean)
    assert np.isfinite(woltring_gcv(noisy))


def test_woltring_beats_spline_on_noisy_smooth_motion():
    rng = np.random.default_rng(1)
    t = np.arange(400) / 120.0
    clean = np.stack([np.sin(4 * t), np.cos(5 * t), np.sin(3 * t + 1)], axis=1) * 200
    noisy = clean + rng.normal(scale=0.5, size=clean.shape)
    rows = np.arange(200, 215)
    y = noisy.copy()
    y[rows] = np.nan
    err_w = np.abs(woltring_fill(y, rows) - clean[rows]).mean()
    err_s = np.abs(spline_fill(y, rows) - clean[rows]).mean()
    assert err_w < err_s


def test_too_few_samples_is_an_error():
    y = np.full((10, 3), np.nan)
    y[4] = 1.0
    with pytest.raises(MocapkitError, match="2 observed"):
        spline_fill(y, np.array([5]))


def test_woltring_ignores_a_long_unobserved_tail():
    # the full-length system over 1000 unobserved rows is singular to rounding
    n, seen = 1200, 200
    t = np.arange(n, dtype=float)
    x = np.stack([100 * np.sin(t / 20), 50 * np.cos(t / 15), 1000 + t], 1)
    truth = x[100:105].copy()
    x[seen:] = np.nan
    x[100:105] = np.nan
    est = woltring_fill(x, np.arange(100, 105), smoothing=100.0)
    assert np.isfinite(est).all()
    assert np.abs(est - truth).max() < 5.0


@pytest.mark.parametrize("lam", [0.0, -1.0, np.nan, np.inf])
def test_woltring_refuses_bad_smoothing(lam):
    x = np.tile(np.arange(20.0)[:, None], (1, 3))
    x[8:10] = np.nan
    with pytest.raises(MocapkitError, match="smoothing"):
        woltring_fill(x, np.arange(8, 10), smoothing=lam)
