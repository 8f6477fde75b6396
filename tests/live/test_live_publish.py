"""The websocket publisher delivers every labeled frame to a client."""

from __future__ import annotations

import asyncio
import json
import threading

import numpy as np
import pytest

from mocapkit.live import LiveError, Publisher, QtmSource, ReplayServer, run_live


class Client(threading.Thread):
    """A websocket client collecting messages until the server closes."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url, self.messages, self.error = url, [], None

    def run(self) -> None:
        from websockets.asyncio.client import connect

        async def main():
            async with connect(self.url) as ws:
                async for message in ws:
                    self.messages.append(json.loads(message))

        try:
            asyncio.run(main())
        except Exception as exc:  # the test reports it
            self.error = exc


def test_every_frame_reaches_a_client(synthetic):
    trial, templates = synthetic
    with Publisher("ws://127.0.0.1:0") as pub, ReplayServer(trial, port=0, rate=200) as srv:
        client = Client(pub.url)
        client.start()
        assert pub.wait_for_clients(1, timeout=10)
        # (every frame waits for the labeler: its labels are the ones compared)
        res = run_live(
            QtmSource("127.0.0.1", srv.port),
            templates,
            publisher=pub,
            queue_size=10**5,
            interim=None,
        )
    client.join(timeout=10)
    assert client.error is None and not client.is_alive()
    msgs = client.messages
    assert len(msgs) == res.frames_labeled == trial.n_frames == res.published
    assert [m["frame"] for m in msgs] == list(
        range(trial.first_frame, trial.first_frame + trial.n_frames)
    )
    live = res.label_result()
    names = live.names
    for f in (0, 57, trial.n_frames - 1):
        m = msgs[f]
        assert m["time"] == pytest.approx(f / 200.0)
        pts = live.sequence.frame(f)
        lab = live.labels[live.sequence.offsets[f] : live.sequence.offsets[f + 1]]
        got = {d["name"]: d["position"] for d in m["markers"]}
        assert set(got) == {names[s] for s in lab[lab >= 0]}
        for k in np.flatnonzero(lab >= 0):
            np.testing.assert_allclose(got[names[lab[k]]], pts[k], atol=1e-4)
        assert len(m["unlabeled"]) == np.count_nonzero(lab < 0)
    # each marker is new in the frame it is first labeled, not in the next
    first = msgs[0]["markers"]
    assert first and all(d["new"] for d in first)
    assert not any(d["new"] for d in msgs[1]["markers"] if d["name"] in {e["name"] for e in first})


def test_publish_url_checked():
    with pytest.raises(LiveError, match="ws://HOST:PORT"):
        Publisher("http://127.0.0.1:80")
    with pytest.raises(LiveError, match="no port"):
        Publisher("ws://127.0.0.1")
