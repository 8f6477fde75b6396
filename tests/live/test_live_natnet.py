"""NatNet (OptiTrack Motive's stream) on 127.0.0.1: the client receives every frame of
``replay --protocol natnet``, live labels equal forward batch labeling, a server that goes
silent gives the clean error and keeps what was labeled."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import numpy as np
import pytest
from live_testutil import PIG_GHOSTS, forward_only

from mocapkit.cli import main
from mocapkit.io import read, write
from mocapkit.live import (
    FrameQueue,
    LiveError,
    NatNetReplayServer,
    NatNetSource,
    open_source,
    run_live,
)
from mocapkit.live import _natproto as nn
from mocapkit.template import build_template, read_template, write_template
from mocapkit.trial import PointCloudSequence

CUT = 60  # frames a quiet server sends


class QuietServer(NatNetReplayServer):
    """A NatNet server that stops sending in the middle of the stream, without a word."""

    def _stream(self, to, stop):
        off = self.seq.offsets
        for f in range(CUT):
            rows = slice(off[f], off[f + 1])
            self._send(
                nn.message(
                    nn.NAT_FRAMEOFDATA,
                    nn.frame_payload(f + 1, self._points_m[rows], self._ids[rows], f / self.rate),
                ),
                to,
            )
            stop.wait(1.0 / self.rate)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def natnet_wire(server: NatNetReplayServer) -> PointCloudSequence:
    """The frames a NatNet replay sends, as a client receives them (float32 metres)."""
    seq = server.seq
    pts = (seq.points / 1000.0).astype(np.float32).astype(np.float64)
    return PointCloudSequence(
        pts, seq.offsets, rate=server.rate, units="m", first_frame=seq.first_frame
    )


def _receive(source: NatNetSource) -> tuple[FrameQueue, list]:
    source.open()
    queue, frames = FrameQueue(10**5), []
    source.start(queue)
    while True:
        frame = queue.get(timeout=5)
        if frame is None:
            if queue.finished:
                break
            continue
        frames.append(frame)
    source.stop()
    return queue, frames


@pytest.mark.parametrize("multicast", [None, "239.255.42.99"])
def test_client_receives_every_frame(synthetic, multicast):
    trial, _ = synthetic
    data_port = _free_udp_port()
    with NatNetReplayServer(
        trial, port=0, rate=400, multicast=multicast, data_port=data_port
    ) as server:
        source = NatNetSource("127.0.0.1", server.port, timeout=5)
        queue, frames = _receive(source)
        sent = natnet_wire(server)
    assert source.server["natnet"] == nn.VERSION and source.server["multicast"] == multicast
    assert queue.reason == "end_of_stream" and queue.error is None
    assert [f.number for f in frames] == list(
        range(trial.first_frame, trial.first_frame + trial.n_frames)
    )
    for f, frame in enumerate(frames):
        np.testing.assert_array_equal(frame.points, sent.frame(f))
        assert frame.time == pytest.approx(f / 400.0)
    # each trial column is one marker id, kept while it is seen
    ids = np.concatenate([f.ids for f in frames])
    assert ids.min() >= 1 and len(np.unique(ids)) == trial.n_markers


def test_live_natnet_equals_forward_labeling_of_a_real_capture(data, tmp_path):
    trial = read(data(PIG_GHOSTS))
    templates = build_template(trial)
    tpath, out, rep = tmp_path / "t.toml", tmp_path / "live.c3d", tmp_path / "r.json"
    write_template(templates, tpath)
    with NatNetReplayServer(trial, port=0) as server:
        code = main(
            [
                "live",
                f"natnet://127.0.0.1:{server.port}",
                "-t",
                str(tpath),
                "-o",
                str(out),
                "--report",
                str(rep),
                "--queue",
                "100000",
            ]
        )
        sent = natnet_wire(server)
    assert code == 0
    report = json.loads(rep.read_text())
    assert report["frames_received"] == report["frames_labeled"] == sent.n_frames
    assert report["units"] == "m" and report["rate"] == trial.rate
    batch = forward_only(sent, read_template(tpath))
    got = read(out)
    n = len(batch.names)
    assert got.labels[:n] == batch.names and got.units == "m"
    np.testing.assert_array_equal(got.positions[:, :n], batch.positions)
    assert report["labeled_points"] == int(np.count_nonzero(batch.labels >= 0))
    assert np.mean(batch.labels >= 0) > 0.5


def test_silent_server_is_a_lost_connection(synthetic, tmp_path, capsys):
    trial, templates = synthetic
    tpath, out = tmp_path / "t.toml", tmp_path / "kept.c3d"
    write_template(templates, tpath)
    with QuietServer(trial, port=0, rate=200) as server:
        code = main(
            [
                "live",
                f"natnet://127.0.0.1:{server.port}",
                "-t",
                str(tpath),
                "-o",
                str(out),
                "--timeout",
                "0.5",
                "--queue",
                "100000",
            ]
        )
    assert code == 2
    line = [s for s in capsys.readouterr().err.splitlines() if "mocapkit live:" in s][-1]
    assert f"no frame from natnet://127.0.0.1:{server.port} for 0.5 s after {CUT} frames" in line
    assert str(out) in line
    assert read(out).n_frames == CUT


def test_natnet_refused_and_bad_urls(synthetic, tmp_path, capsys):
    tpath = tmp_path / "t.toml"
    write_template(synthetic[1], tpath)
    port = _free_udp_port()
    assert main(["live", f"natnet://127.0.0.1:{port}", "-t", str(tpath)]) == 2
    line = capsys.readouterr().err.splitlines()[-1]
    assert "cannot connect to natnet://" in line and "refused" in line
    with pytest.raises(LiveError, match="rate of"):
        open_source("natnet://127.0.0.1?rate=fast")
    with pytest.raises(LiveError, match="no host"):
        open_source("natnet://")


def test_replay_command_serves_natnet(synthetic, tmp_path):
    """``mocapkit replay --protocol natnet`` in its own process, as Motive would run."""
    trial, templates = synthetic
    path = tmp_path / "capture.trc"
    write(trial, path)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mocapkit.cli",
            "replay",
            str(path),
            "--protocol",
            "natnet",
            "--port",
            "0",
            "--rate",
            "400",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stderr.readline()
        assert "natnet://127.0.0.1:" in line, line
        port = int(line.split("natnet://127.0.0.1:")[1].split()[0].rstrip(";"))
        res = run_live(NatNetSource("127.0.0.1", port), templates, queue_size=10**5)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert res.reason == "end_of_stream" and res.frames_labeled == trial.n_frames
    assert proc.returncode == 143
