"""Frames the labeler is late with go out at once, labeled by their trajectory ids; the
recorded labels stay the labeler's."""

from __future__ import annotations

import numpy as np
from live_testutil import forward_only, wire_sequence
from test_live_publish import Client

from mocapkit.live import Publisher, QtmSource, ReplayServer, run_live


def test_interim_frames_delivered_once_and_recorded_exact(synthetic):
    trial, templates = synthetic
    with Publisher("ws://127.0.0.1:0") as pub, ReplayServer(trial, port=0, rate=200) as srv:
        client = Client(pub.url)
        client.start()
        assert pub.wait_for_clients(1, timeout=10)
        # a deadline of 1 µs: every frame with a known trajectory id goes out interim,
        # unless the labeler is quicker than the interim thread
        res = run_live(
            QtmSource("127.0.0.1", srv.port),
            templates,
            publisher=pub,
            queue_size=10**5,
            interim=1e-6,
        )
        sent = wire_sequence(srv)
    client.join(timeout=10)
    assert client.error is None
    msgs = client.messages
    n = trial.n_frames
    assert len(msgs) == n == res.published == res.frames_labeled  # each frame once
    assert sorted(m["frame"] for m in msgs) == list(
        range(trial.first_frame, trial.first_frame + n)
    )
    interim = [m for m in msgs if m.get("interim")]
    assert len(interim) == res.frames_interim > n // 4
    assert res.latency.summary()["frames"] == n  # every frame's labels out, once
    rep = res.report()
    assert rep["exact_latency_ms"]["frames"] == n and rep["frames_interim"] == len(interim)
    # interim labels are the labeler's labels of the same trajectories, nearly always
    assert rep["interim"]["agreed"] >= 0.95 * rep["interim"]["labels"] > 0
    assert rep["interim"]["labels"] >= 0.8 * rep["interim"]["labeler_labels"]
    names = set(res.names)
    assert all(d["name"] in names and not d["new"] for m in interim for d in m["markers"])
    # what is recorded is the labeler's labeling, equal to forward batch labeling
    live = res.label_result()
    np.testing.assert_array_equal(live.labels, forward_only(sent, templates).labels)
