"""Gated assignment: optimal against brute force, gating, the nearest-point shortcut."""

import itertools

import numpy as np
import pytest

from mocapkit.track import assign, gate_threshold, mahalanobis2


def _brute(cost, gate):
    K, N = cost.shape
    best = np.inf
    options = list(range(N)) + [-1]
    for a in itertools.product(options, repeat=K):
        used = [p for p in a if p >= 0]
        if len(used) != len(set(used)):
            continue
        if any(p >= 0 and cost[k, p] >= gate for k, p in enumerate(a)):
            continue
        total = sum(cost[k, p] if p >= 0 else gate for k, p in enumerate(a))
        if total < best - 1e-12:
            best = total
    return best


@pytest.mark.parametrize("seed", range(30))
def test_assignment_is_optimal(seed):
    rng = np.random.default_rng(seed)
    K, N = rng.integers(1, 5), rng.integers(0, 5)
    cost = rng.uniform(0, 10, size=(K, N))
    gate = 6.0
    a = assign(cost, gate)
    used = a[a >= 0]
    assert len(set(used.tolist())) == used.size
    assert np.all(cost[np.flatnonzero(a >= 0), used] < gate)
    total = sum(cost[k, p] if p >= 0 else gate for k, p in enumerate(a))
    assert total == pytest.approx(_brute(cost, gate))


def test_conflict_goes_to_the_better_marker():
    # both markers nearest to point 0; marker 1 is much closer, marker 0 takes point 1
    cost = np.array([[1.0, 2.0], [0.1, 9.0]])
    np.testing.assert_array_equal(assign(cost, 5.0), [1, 0])
    # outside the gate: "no point" rather than a far one
    np.testing.assert_array_equal(assign(np.array([[1.0, 2.0], [0.1, 9.0]]), 1.5), [-1, 0])


def test_mahalanobis_and_gate():
    z = np.array([[0.0, 0, 0], [10, 0, 0]])
    p = np.array([[3.0, 4, 0], [10, 0, 1]])
    d2 = mahalanobis2(z, np.array([1.0, 4.0]), p)
    np.testing.assert_allclose(d2, [[25, 101], [(49 + 16) / 4, 0.25]])
    assert gate_threshold(0.9999) == pytest.approx(21.107, abs=1e-3)
