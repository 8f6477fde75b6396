"""The C++ pieces of the frames with markers lost (mocapkit._core.partial_update and
advance; nearest_step is tested with track_step in test_track_fast.py) against their NumPy
references (KalmanBank.update of some tracks, Labeler._advance_reference), and the labels
of such frames with and without them: the same bit for bit, whatever the build."""

import numpy as np
import pytest
from track_helpers import segment_template

from _marks import needs_core
from mocapkit._backend import backend
from mocapkit.evaluate.labeling import corrupt
from mocapkit.template import Link, Marker, Template
from mocapkit.track import KalmanBank, Labeler


def _bank(model: str) -> KalmanBank:
    bank = KalmanBank(9, 100.0, model=model, acceleration=1e5, noise=1.0, speed=4e3)
    bank.start(np.arange(9), np.random.default_rng(5).normal(scale=100.0, size=(9, 3)))
    return bank


@needs_core
@pytest.mark.parametrize("model", ["cv", "ca"])
def test_core_partial_update_matches_reference(model, monkeypatch):
    rng = np.random.default_rng(2)
    fast, ref = _bank(model), _bank(model)
    monkeypatch.setattr(ref, "_ext", None)  # the NumPy reference
    truth = rng.normal(scale=100.0, size=(9, 3))
    for f in range(120):
        truth += 5.0
        for bank in (fast, ref):
            bank.predict()
        z = truth + rng.normal(size=(9, 3))
        if f % 3:  # some tracks only (both end up unsteady), else all (steady reached)
            tracks = np.flatnonzero(rng.random(9) < 0.6)
            fast.update(z[tracks], tracks)
            ref.update(z[tracks], tracks)
        else:
            fast.update(z)
            ref.update(z)
        np.testing.assert_array_equal(fast.x, ref.x)
        np.testing.assert_array_equal(fast.P, ref.P)
        assert (fast._steady is None) == (ref._steady is None)
    with pytest.raises(ValueError, match="listed twice"):
        fast.update(np.zeros((2, 3)), np.array([1, 1]))


def _advance_states(live: Labeler) -> list[np.ndarray]:
    return [
        live.active,
        live.miss,
        live.last,
        live.snapshot,
        live.prev_len,
        live._len_frame,
        live._try_wait,
        live._next_try,
    ]


@needs_core
def test_core_advance_matches_reference(monkeypatch):
    rng = np.random.default_rng(3)
    names = [f"M{k}" for k in range(8)]
    tpl = Template(
        "t",
        [Marker(n) for n in names],
        [Link(names[k], names[k + 1], 90.0, 110.0) for k in range(7)],
    )
    fast, ref = (Labeler([tpl], rate=100.0, identify=False) for _ in range(2))
    monkeypatch.setattr(ref, "_ext", None)
    start = rng.normal(size=(8, 3))
    for live in (fast, ref):
        live.active[:] = True
        live.last[:] = start
    for f in range(200):
        pts = rng.normal(scale=100.0, size=(10, 3))
        assigned = np.where(rng.random(8) < 0.6, rng.permutation(10)[:8], -1)
        d = np.where(rng.random(7) < 0.5, rng.uniform(90.0, 110.0, size=7), np.nan)
        for live in (fast, ref):
            live.flags = set()
            live.frame = f
            live._advance(assigned, pts, d.copy())
        for a, b in zip(_advance_states(fast), _advance_states(ref), strict=True):
            np.testing.assert_array_equal(a, b)
        assert fast.flags == ref.flags
        if f % 25 == 0:  # tracks start again
            for live in (fast, ref):
                live.active[:] = True
    assert not fast.active.all()  # some were lost on the way


@needs_core
@pytest.mark.parametrize("drop", [2, 4])
def test_labeler_lost_markers_same_with_core_and_fallback(
    make_trial, truth_identify, monkeypatch, drop
):
    """Occlusions send frames down the paths with lost markers: the same labels, filter
    states and bookkeeping with the C++ pieces and without."""
    trial = make_trial(300, 100.0, seed=4, n_segments=4, markers_per_segment=6)
    tpl = segment_template(trial)
    truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=2, drop=drop, seed=7)
    runs = []
    for use_core in (True, False):
        with backend("core" if use_core else "python"):
            live = Labeler([tpl], rate=trial.rate)
        assert (live._ext is not None) == use_core
        labels = [live.push(case.data.frame(f)) for f in range(case.data.n_frames)]
        runs.append((np.concatenate(labels), live))
    (fast, live), (ref, live_ref) = runs
    np.testing.assert_array_equal(fast, ref)
    assert live.stats == live_ref.stats
    assert live.stats["fast_frames"] > 0  # (the nearest frames count there too)
    np.testing.assert_array_equal(live.kf.x, live_ref.kf.x)
    np.testing.assert_array_equal(live.kf.P, live_ref.kf.P)
    for a, b in zip(_advance_states(live), _advance_states(live_ref), strict=True):
        np.testing.assert_array_equal(a, b)
