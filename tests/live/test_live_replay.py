"""`mocapkit replay` speaks enough of QTM's real-time protocol for Qualisys' own client."""

from __future__ import annotations

import asyncio
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
import qtm_rt
from qtm_rt.packet import QRTEvent

from mocapkit.io import read, write
from mocapkit.live import ReplayServer
from mocapkit.live import _rtproto as rt


async def _receive_all(port: int, component: str = "3dnolabels", timeout: float = 15.0):
    """Connect with qtm-rt, read the parameters, stream until RT-from-file stops."""
    events: asyncio.Queue = asyncio.Queue()
    conn = await qtm_rt.connect("127.0.0.1", port, on_event=events.put_nowait, timeout=5)
    assert conn is not None
    version = await conn.qtm_version()
    xml = await conn.get_parameters(["general", "3d"])
    frames = []

    def on_packet(packet):
        getter = {
            "3dnolabels": packet.get_3d_markers_no_label,
            "3dnolabelsres": packet.get_3d_markers_no_label_residual,
            "3d": packet.get_3d_markers,
        }[component]
        _, markers = getter()
        frames.append((packet.framenumber, packet.timestamp, markers))

    await conn.stream_frames(components=[component], on_packet=on_packet)
    while (await asyncio.wait_for(events.get(), timeout)) != QRTEvent.EventRTfromFileStopped:
        pass
    state = await conn.get_state()
    conn.disconnect()
    return version, xml, frames, state


def _start_replay(path, *args) -> tuple[subprocess.Popen, int]:
    """`mocapkit replay PATH --port 0 ...` in a child process, and its port."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mocapkit.cli", "replay", str(path), "--port", "0", *args],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = proc.stderr.readline()
    match = re.search(r"qtm://127\.0\.0\.1:(\d+)", line)
    if match is None:
        proc.kill()
        raise AssertionError(f"replay did not start: {line!r}")
    return proc, int(match.group(1))


def test_qtm_rt_client_receives_every_frame_from_the_command(tmp_path, synthetic):
    trial, _ = synthetic
    path = tmp_path / "capture.c3d"
    write(trial, path)
    proc, port = _start_replay(path, "--rate", "250")
    try:
        version, xml, frames, state = asyncio.run(_receive_all(port))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert version.startswith(b"QTM Version is mocapkit replay")
    rate, labels = rt.parse_parameters(xml)
    assert rate == 250.0
    sent = read(path)
    assert labels == [s for s, u in zip(sent.labels, sent.unlabeled, strict=True) if not u]
    # every frame, in order, each with all the points of the file's frame and their ids
    assert [f[0] for f in frames] == list(
        range(sent.first_frame, sent.first_frame + sent.n_frames)
    )
    assert [f[1] for f in frames] == [round(k * 1e6 / 250) for k in range(sent.n_frames)]
    for (_, _, markers), pos in zip(frames, sent.positions, strict=True):
        seen = np.flatnonzero(~np.isnan(pos[:, 0]))
        assert [m.id for m in markers] == seen.tolist()
        got = np.array([[m.x, m.y, m.z] for m in markers])
        np.testing.assert_allclose(got, pos[seen], atol=1e-3)
    assert state == QRTEvent.EventRTfromFileStopped  # the last state change


def test_residual_and_labeled_components(synthetic):
    trial, _ = synthetic
    with ReplayServer(trial, port=0, rate=500) as server:
        _, _, res, _ = asyncio.run(_receive_all(server.port, "3dnolabelsres"))
        _, _, lab, _ = asyncio.run(_receive_all(server.port, "3d"))
    assert len(res) == len(lab) == trial.n_frames
    assert all(m.residual == 0.0 for m in res[0][2])
    named = int((~trial.unlabeled).sum())
    assert all(len(f[2]) == named for f in lab)  # every labeled marker, NaN when hidden
    assert server.clients == 2


async def _ask(port: int, *commands: str) -> list[tuple[int, bytes]]:
    """Send raw commands; the packets answering them (after the greeting)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    out = []
    size, kind = rt.HEADER.unpack(await reader.readexactly(8))
    assert (kind, await reader.readexactly(size - 8)) == (
        rt.COMMAND,
        b"QTM RT Interface connected\0",
    )
    for cmd in commands:
        writer.write(rt.text_packet(rt.COMMAND, cmd))
        size, kind = rt.HEADER.unpack(await reader.readexactly(8))
        out.append((kind, (await reader.readexactly(size - 8)).rstrip(b"\0")))
    writer.close()
    return out


def test_commands_answered_as_qtm_does(synthetic):
    trial, _ = synthetic
    with ReplayServer(trial, port=0) as server:
        got = asyncio.run(
            _ask(
                server.port,
                "Version 1.25",
                "version 2.0",
                "ByteOrder",
                "GetParameters 6d",
                "streamframes allframes 2d",
                "streamframes allframes udp:4545 3dnolabels",
                "bogus",
                "GetState",
                "GetCurrentFrame 3DNoLabels",
            )
        )
    kinds = [k for k, _ in got]
    assert got[0] == (rt.COMMAND, b"Version set to 1.25")
    assert kinds[1] == rt.ERROR and got[2] == (rt.COMMAND, b"Byte order is little endian")
    assert kinds[3:7] == [rt.ERROR] * 4
    assert got[7] == (rt.EVENT, bytes([rt.EVENT_CONNECTED]))
    assert kinds[8] == rt.DATA


def test_replay_needs_a_rate_for_point_cloud_text(tmp_path, capsys):
    from mocapkit.cli import main

    path = tmp_path / "points.txt"
    path.write_text("1 2 3 4 5 6\n1 2 3 4 5 6\n")
    assert main(["replay", str(path), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rate" in err[0]


def test_pacing_follows_the_rate(synthetic):
    trial, _ = synthetic
    with ReplayServer(trial, port=0, rate=200) as server:
        t0 = time.perf_counter()
        asyncio.run(_receive_all(server.port))
        took = time.perf_counter() - t0
    assert took >= trial.n_frames / 200 * 0.95  # not faster than the rate


@pytest.mark.parametrize("rate", [0.0, -5.0])
def test_bad_rate(synthetic, rate):
    from mocapkit.errors import MocapkitError

    with pytest.raises(MocapkitError, match="rate"):
        ReplayServer(synthetic[0], rate=rate)
