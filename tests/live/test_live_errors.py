"""Refused and lost connections: one line, exit 2, and what was labeled is kept."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from live_testutil import forward_only, wire_sequence

from mocapkit.cli import main
from mocapkit.io import read
from mocapkit.live import Frame, FrameQueue, LatencyStats, LiveError, ReplayServer, open_source
from mocapkit.template import write_template

CUT = 60  # frames sent before the server goes away


class CutServer(ReplayServer):
    """A replay server that drops the connection in the middle of the stream."""

    async def _stream(self, writer, stream):
        for n in range(CUT):
            writer.write(self._frame_packet(n, n, stream.components))
            await writer.drain()
            await asyncio.sleep(1.0 / self.rate)
        writer.transport.abort()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def template_file(synthetic, tmp_path):
    path = tmp_path / "t.toml"
    write_template(synthetic[1], path)
    return path


def _one_line(capsys) -> str:
    err = [s for s in capsys.readouterr().err.splitlines() if s.startswith("mocapkit live:")]
    last = err[-1]
    assert "Traceback" not in last
    return last


def test_lost_connection_keeps_what_was_labeled(synthetic, template_file, tmp_path, capsys):
    trial, templates = synthetic
    out, rep = tmp_path / "kept.c3d", tmp_path / "r.json"
    with CutServer(trial, port=0, rate=200) as server:
        code = main(
            [
                "live",
                f"qtm://127.0.0.1:{server.port}",
                "-t",
                str(template_file),
                "-o",
                str(out),
                "--report",
                str(rep),
                "--queue",
                "100000",
            ]
        )
        sent = wire_sequence(server)
    assert code == 2
    line = _one_line(capsys)
    assert f"lost the connection to qtm://127.0.0.1:{server.port} after {CUT} frames" in line
    assert str(out) in line
    got = read(out)
    assert got.n_frames == CUT
    first = sent.offsets[CUT]
    from mocapkit.trial import PointCloudSequence

    part = PointCloudSequence(
        sent.points[:first],
        sent.offsets[: CUT + 1],
        rate=sent.rate,
        units="mm",
        first_frame=sent.first_frame,
    )
    batch = forward_only(part, templates)
    n = len(batch.names)
    np.testing.assert_array_equal(got.positions[:, :n], batch.positions)
    assert '"end": "lost"' in rep.read_text()


def test_connection_refused(template_file, capsys):
    port = _free_port()
    assert main(["live", f"qtm://127.0.0.1:{port}", "-t", str(template_file)]) == 2
    line = _one_line(capsys)
    assert "cannot connect" in line and "refused" in line


def test_unknown_component_and_source(template_file, capsys):
    assert main(["live", "qtm://127.0.0.1:1?component=6d", "-t", str(template_file)]) == 2
    assert "unknown component '6d'" in _one_line(capsys)
    assert main(["live", "udp://somewhere", "-t", str(template_file)]) == 2
    assert "unknown source" in _one_line(capsys)
    with pytest.raises(LiveError, match="no such file"):
        open_source("file:///no/such/capture.c3d")


def test_server_that_is_not_qtm(template_file, capsys):
    """A server that accepts and says nothing: the connection times out cleanly."""

    async def silent(reader, writer):
        await reader.read(1 << 16)

    async def run():
        server = await asyncio.start_server(silent, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        loop = asyncio.get_running_loop()
        code = await loop.run_in_executor(
            None,
            main,
            ["live", f"qtm://127.0.0.1:{port}", "-t", str(template_file), "--timeout", "0.5"],
        )
        server.close()
        return code

    assert asyncio.run(run()) == 2
    assert "cannot connect" in _one_line(capsys)


def test_queue_drops_the_oldest_and_counts():
    q = FrameQueue(3, keep_dropped=True)
    for k in range(5):
        q.put(Frame(k, k / 100, np.zeros((1, 3)), np.zeros(1, dtype=np.int64)))
    assert (q.received, q.dropped, len(q)) == (5, 2, 3)
    assert [f.number for f in q.dropped_frames] == [0, 1]
    q.close("end_of_stream")
    assert [q.get(0).number for _ in range(3)] == [2, 3, 4]
    assert q.get(0) is None and q.finished


def test_latency_summary():
    stats = LatencyStats()
    assert stats.summary()["p50"] is None
    for v in np.arange(1, 101) / 1000.0:
        stats.add(v)
    s = stats.summary()
    assert s["frames"] == 100 and s["max"] == pytest.approx(100.0)
    assert s["p50"] == pytest.approx(50.5) and s["p99"] == pytest.approx(99.01)
