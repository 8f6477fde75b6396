"""Lab Streaming Layer on this machine (pylsl's own liblsl, its loopback discovery): an
``lsl://`` stream labeled live equals forward batch labeling, and ``--publish-lsl``
delivers every labeled frame to an inlet."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from live_testutil import forward_only

from mocapkit.live import FileSource, LiveError, LslSource, open_source, run_live

pylsl = pytest.importorskip(
    "pylsl", reason="pylsl is not installed (pip install 'mocapkit[lsl]'): no LSL tests"
)


class Outlet(threading.Thread):
    """An LSL outlet playing a trial: 3 float32 channels per column, NaN where unseen,
    once an inlet is connected."""

    def __init__(self, trial, name: str, rate: float = 200.0):
        super().__init__(daemon=True)
        info = pylsl.StreamInfo(
            name, "MoCap", 3 * trial.n_markers, rate, pylsl.cf_float32, f"test-{name}"
        )
        ch = info.desc().append_child("channels").append_child("channel")
        ch.append_child_value("unit", "millimeters")
        self.outlet, self.trial, self.rate = pylsl.StreamOutlet(info), trial, rate
        self.error = None

    def run(self) -> None:
        import time

        try:
            if not self.outlet.wait_for_consumers(10):
                raise RuntimeError("no inlet connected")
            time.sleep(0.2)  # (the inlet is reading)
            for f in range(self.trial.n_frames):
                self.outlet.push_sample(self.trial.positions[f].astype(np.float32).ravel())
                time.sleep(1.0 / self.rate)
        except Exception as exc:  # the test reports it
            self.error = exc


def test_lsl_stream_labeled_live(synthetic):
    trial, templates = synthetic
    outlet = Outlet(trial, "mocapkit-test-capture")
    outlet.start()
    source = open_source("lsl://mocapkit-test-capture", timeout=10)
    assert isinstance(source, LslSource)
    res = run_live(source, templates, max_frames=trial.n_frames, queue_size=10**5)
    outlet.join(timeout=10)
    assert outlet.error is None
    assert res.reason == "frames" and res.frames_labeled == trial.n_frames
    assert res.info.rate == 200.0 and res.info.units == "mm"
    live = res.label_result()
    pts = trial.positions.astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(live.sequence.points, pts[~np.isnan(pts[..., 0])])
    np.testing.assert_array_equal(live.labels, forward_only(live.sequence, templates).labels)
    assert np.mean(live.labels >= 0) > 0.8


def test_publish_lsl_delivers_every_frame(synthetic):
    """Every frame labeled after the inlet connected arrives, in order, as the labeled
    markers' x, y, z (NaN where unlabeled), the last one too (the outlet was once
    destroyed with its last frame unsent). Each sample is matched to its frame by
    content, so that a missing frame reads as missing rather than as every later frame
    misplaced."""
    trial, templates = synthetic
    got = []

    def read_stream():
        found = pylsl.resolve_byprop("name", "mocapkit-test-labels", 1, 10)
        inlet = pylsl.StreamInlet(found[0])
        inlet.open_stream(timeout=10)
        while True:
            sample, _ = inlet.pull_sample(timeout=2)
            if sample is None:
                return
            got.append(np.asarray(sample, dtype=np.float32))

    reader = threading.Thread(target=read_stream, daemon=True)
    reader.start()
    # at a quarter of its speed (8 s) the inlet has 100 frames (4 s) to resolve the
    # stream and connect: at full speed (1 s) a loaded CI machine once missed it
    res = run_live(
        FileSource(trial, speed=0.25), templates, lsl="mocapkit-test-labels", interim=None
    )
    reader.join(timeout=15)
    live = res.label_result()
    T, n = len(live.names), len(got)
    assert trial.n_frames - 100 <= n <= trial.n_frames  # the inlet connects in time
    seq = live.sequence

    def sent(f: int) -> np.ndarray:
        lab = live.labels[seq.offsets[f] : seq.offsets[f + 1]]
        want = np.full((T, 3), np.nan, dtype=np.float32)
        want[lab[lab >= 0]] = seq.frame(f)[lab >= 0]
        return want

    frames, f = [], 0
    for sample in got:  # each sample is a later frame than the one before, unchanged
        while f < trial.n_frames and not np.array_equal(
            sample.reshape(T, 3), sent(f), equal_nan=True
        ):
            f += 1
        assert f < trial.n_frames, f"sample {len(frames)} matches no frame after {frames[-1:]}"
        frames.append(f)
        f += 1
    assert frames == list(range(trial.n_frames - n, trial.n_frames))  # none missing


def test_lsl_stream_not_found():
    with pytest.raises(LiveError, match="no LSL stream named 'nobody-streams-this'"):
        LslSource("nobody-streams-this", timeout=0.5).open()
    with pytest.raises(LiveError, match="no stream name"):
        open_source("lsl://")
