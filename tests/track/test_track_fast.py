"""The C++ step of the common tracking frame, of the frame with markers lost, and the steady
Kalman correction against their NumPy references (mocapkit.track._fast.track_step and
nearest_step, KalmanBank.update)."""

import numpy as np
import pytest
from track_helpers import segment_template

from _marks import needs_core
from mocapkit import _backend
from mocapkit._backend import backend
from mocapkit.evaluate.labeling import corrupt
from mocapkit.track import KalmanBank, Labeler
from mocapkit.track._fast import nearest_step, track_step


def _links(rng: np.random.Generator, truth: np.ndarray):
    """Random links between the (T, 3) true positions: (L, 2) ends, and ranges, steps and
    previous lengths (partly NaN) that the truth passes."""
    T = len(truth)
    pairs = np.array([(a, b) for a in range(T) for b in range(a + 1, T)])
    link = pairs[rng.choice(len(pairs), size=min(2 * T, len(pairs)), replace=False)]
    d = np.linalg.norm(truth[link[:, 0]] - truth[link[:, 1]], axis=1)
    mid = d + rng.uniform(-5.0, 5.0, size=d.size)
    half = np.full(d.size, 6.0)
    step = np.full(d.size, 4.0)
    prev = d + rng.uniform(-3.0, 3.0, size=d.size)
    prev[rng.random(d.size) < 0.3] = np.nan
    return link, mid, half, step, prev


def _case(rng: np.random.Generator, T: int = 12, extra: int = 4):
    """A frame whose nearest points are the answer, then one way of breaking it (or none):
    a point outside its gate, two tracks on one point, a link out of its range or moved
    too far since the last frame. Previous lengths are partly NaN."""
    truth = rng.normal(scale=200.0, size=(T, 3))
    pred = truth + rng.normal(scale=2.0, size=(T, 3))
    S = rng.uniform(1.0, 3.0, size=T)
    points = np.concatenate([truth, rng.normal(scale=200.0, size=(extra, 3)) + 1000.0])
    link, mid, half, step, prev = _links(rng, truth)
    gate = 30.0
    kind = rng.integers(6)
    t = rng.integers(T)
    if kind == 1:  # outside its gate
        pred[t] = truth[t] + 12.0
    elif kind == 2:  # two tracks nearest to one point
        pred[t] = pred[(t + 1) % T] + 0.1
    elif kind == 3:  # a link out of range
        half[rng.integers(half.size)] = 0.0
    elif kind == 4:  # a link moved more than its step
        prev[rng.integers(half.size)] = 1e6
    elif kind == 5:  # NaN previous lengths everywhere: they pass
        prev[:] = np.nan
    points = points[rng.permutation(len(points))]
    return (gate, link[:, 0].copy(), link[:, 1].copy(), mid, half, step, pred, S, points, prev)


def _run(fn, args):
    T, N, L = len(args[6]), len(args[8]), len(args[1])
    out = (np.full(T, -7), np.full(N, -7), np.full((T, 3), np.nan), np.full(L, np.nan))
    return fn(*args, *out), out


@needs_core
def test_core_step_matches_reference():
    rng = np.random.default_rng(0)
    outcomes = set()
    for _ in range(300):
        args = _case(rng, T=int(rng.integers(3, 30)), extra=int(rng.integers(0, 6)))
        ok, (best, labels, z, d) = _run(_backend.core().track_step, args)
        ok_ref, (best_ref, labels_ref, z_ref, d_ref) = _run(track_step, args)
        assert ok == ok_ref
        outcomes.add(ok)
        if ok:
            np.testing.assert_array_equal(best, best_ref)
            np.testing.assert_array_equal(labels, labels_ref)
            np.testing.assert_array_equal(z, z_ref)
            np.testing.assert_allclose(d, d_ref, rtol=0, atol=1e-12)
            points = args[8]
            np.testing.assert_array_equal(z, points[best])
            assert (labels[best] == np.arange(len(best))).all()
            assert np.count_nonzero(labels >= 0) == len(best)
    assert outcomes == {True, False}


@needs_core
def test_core_step_checks_its_arguments():
    ext = _backend.core()
    args = _case(np.random.default_rng(1), T=5, extra=2)
    T, N, L = 5, 7, len(args[1])
    out = [np.empty(T, np.int64), np.empty(N, np.int64), np.empty((T, 3)), np.empty(L)]
    bad = list(args)
    bad[1] = bad[1].copy()
    bad[1][0] = T  # a link end beyond the tracks
    with pytest.raises(ValueError, match="out of range"):
        ext.track_step(*bad, *out)
    with pytest.raises(ValueError, match="one entry per point"):
        ext.track_step(*args, out[0], np.empty(N + 1, np.int64), *out[2:])
    with pytest.raises(ValueError, match="same length"):
        ext.track_step(*args[:9], args[9][:-1], *out)
    # outputs are written in place: one that would need a converted copy is refused
    with pytest.raises(TypeError):
        ext.track_step(*args, out[0], out[1], np.empty((T, 3), np.float32), out[3])
    with pytest.raises(TypeError):
        ext.track_step(*args, *out[:2], np.empty((3, T)).T, out[3])


def _nearest_case(rng: np.random.Generator, T: int, extra: int):
    """Some of T slots tracked near their points, some coasting (a reach cap, often
    closing their gate), then one way of breaking the frame (or none)."""
    truth = rng.normal(scale=200.0, size=(T, 3))
    pred = truth + rng.normal(scale=2.0, size=(T, 3))
    S = rng.uniform(1.0, 3.0, size=T)
    act = np.flatnonzero(rng.random(T) < 0.7)
    cap2 = np.full(act.size, np.inf)
    coasting = rng.random(act.size) < 0.3
    cap2[coasting] = rng.uniform(0.0, 12.0, size=np.count_nonzero(coasting)) ** 2
    seen = np.flatnonzero(rng.random(T) < 0.9)  # some slots' points missing
    points = np.concatenate([truth[seen], rng.normal(scale=200.0, size=(extra, 3)) + 1e3])
    link, mid, half, step, prev = _links(rng, truth)
    kind = rng.integers(5)
    if kind == 1 and act.size > 1:  # two tracks nearest to one point
        pred[act[0]] = pred[act[1]] + 0.1
    elif kind == 2:  # a link out of range
        half[rng.integers(half.size)] = 0.0
    elif kind == 3:  # a link moved more than its step
        prev[rng.integers(half.size)] = 1e6
    elif kind == 4:  # fewer points than tracks
        points = points[: max(0, act.size - 1)]
    points = np.ascontiguousarray(points[rng.permutation(len(points))])
    return (
        30.0,
        link[:, 0].copy(),
        link[:, 1].copy(),
        mid,
        half,
        step,
        pred,
        S,
        act,
        cap2,
        points,
        prev,
    )


def _run_nearest(fn, args):
    """``fn`` on the case's arguments and fresh outputs: (passed, (assigned, d))."""
    T, N, L = len(args[6]), len(args[10]), len(args[1])
    assigned, d = np.full(T, -7), np.full(L, -7.0)
    return fn(*args, assigned, d, np.zeros(N, dtype=np.int64)), (assigned, d)


@needs_core
def test_core_nearest_step_matches_reference():
    rng = np.random.default_rng(0)
    passed = []
    for _ in range(400):
        args = _nearest_case(rng, T=int(rng.integers(3, 30)), extra=int(rng.integers(0, 6)))
        got = _run_nearest(_backend.core().nearest_step, args)
        want = _run_nearest(nearest_step, args)
        assert got[0] == want[0]
        passed.append(got[0])
        if not got[0]:
            continue
        (assigned, d), (assigned_ref, d_ref) = got[1], want[1]
        np.testing.assert_array_equal(assigned, assigned_ref)
        np.testing.assert_array_equal(d, d_ref)  # NaN where an end has no point
        act = args[8]
        assert (assigned[act] >= 0).all()
        assert np.count_nonzero(assigned >= 0) == act.size
    assert any(passed) and not all(passed)


@needs_core
def test_core_nearest_step_checks_its_arguments():
    ext = _backend.core()
    args = list(_nearest_case(np.random.default_rng(1), T=6, extra=2))
    T, N, L = 6, len(args[10]), len(args[1])
    out = [np.empty(T, np.int64), np.empty(L), np.empty(N, np.int64)]
    with pytest.raises(ValueError, match="one entry per tracked marker"):
        ext.nearest_step(*args[:9], args[9][:-1], *args[10:], *out)
    with pytest.raises(ValueError, match="one entry per point"):
        ext.nearest_step(*args, *out[:2], np.empty(N + 1, np.int64))
    bad = list(args)
    bad[8] = np.array([T], dtype=np.int64)
    bad[9] = np.array([np.inf])
    with pytest.raises(ValueError, match="out of range"):
        ext.nearest_step(*bad, *out)
    with pytest.raises(TypeError):  # an output that would need a converted copy
        ext.nearest_step(*args, out[0], out[1].astype(np.float32), out[2])


def _kalman_run(monkeypatch, use_core: bool) -> np.ndarray:
    rng = np.random.default_rng(2)
    with backend("core" if use_core else "python"):
        bank = KalmanBank(8, 100.0, model="ca", acceleration=1e5, noise=1.0, speed=4e3)
    assert (bank._ext is not None) == use_core
    states, truth = [], rng.normal(scale=100.0, size=(8, 3))
    for _ in range(200):
        truth += 5.0
        bank.predict()
        bank.update(truth + rng.normal(size=(8, 3)))
        states.append(bank.x.copy())
    assert bank._steady is not None  # the steady correction ran
    return np.array(states)


@needs_core
def test_core_steady_update_matches_reference(monkeypatch):
    np.testing.assert_array_equal(_kalman_run(monkeypatch, True), _kalman_run(monkeypatch, False))


def _labels(monkeypatch, case, tpl, rate, use_core: bool) -> tuple[np.ndarray, Labeler, int]:
    with backend("core" if use_core else "python"):
        live = Labeler([tpl], rate=rate)
    assert (live._step.func is not track_step) == use_core
    seq = case.data
    labels, settled = [], 0
    for f in range(seq.n_frames):
        labels.append(live.push(seq.frame(f)))
        settled += live._settled  # the frame taken by the step
    return np.concatenate(labels), live, settled


@needs_core
@pytest.mark.parametrize("drop", [0, 2])
def test_labeler_same_labels_with_core_and_fallback(make_trial, truth_identify, monkeypatch, drop):
    trial = make_trial(400, 100.0, seed=3, n_segments=5, markers_per_segment=6)
    tpl = segment_template(trial)
    truth_identify([(trial, 0, 0)])
    # without occlusions most frames are the step's, with them the other paths' (which
    # use the steady Kalman correction too)
    case = corrupt(trial, [tpl], ghosts=2, drop=drop, seed=5)
    fast, live, settled = _labels(monkeypatch, case, tpl, trial.rate, True)
    ref, live_ref, settled_ref = _labels(monkeypatch, case, tpl, trial.rate, False)
    assert settled == settled_ref and (settled > 300 or drop > 0)
    np.testing.assert_array_equal(fast, ref)
    assert live.stats == live_ref.stats
    np.testing.assert_array_equal(live.kf.x, live_ref.kf.x)
    # (lengths identical too where einsum sums x + z first, as the C++ step does)
    np.testing.assert_allclose(live.prev_len, live_ref.prev_len, rtol=1e-15, atol=0)
