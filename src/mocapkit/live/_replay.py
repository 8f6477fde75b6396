"""``mocapkit replay``: a small server speaking QTM's real-time protocol, serving a
recorded capture's points as if a Qualisys system were measuring them."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from dataclasses import dataclass

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.live import _rtproto as rt
from mocapkit.template import raw_marker_columns
from mocapkit.track import unit_scale
from mocapkit.trial import PointCloudSequence, Trial

WRITE_LIMIT = 1 << 20  # bytes queued for a client before the server waits for it


@dataclass
class _Stream:
    """What one client asked ``streamframes`` for."""

    components: list[int]
    every: int  # send every n-th frame


class ReplayServer:
    """Serve a recorded capture over QTM's real-time protocol (TCP, little endian).

    Each client that sends ``streamframes`` gets the capture from its first frame, at
    ``rate`` frames per second, then a no-more-data packet and the "RT from file stopped"
    event (with ``loop``, the capture starts over instead, frame numbers going on).
    Points are sent in mm, as QTM does.

    Parameters
    ----------
    data : Trial or PointCloudSequence
        The capture. Each channel of a trial is one trajectory id of the 3DNoLabels
        components; the labeled channels are also the 3D component's labels.
    rate : float, optional
        Frames per second (default: the capture's).
    host, port : str, int
        Where to listen (port 0: any free port; see :attr:`port`).
    loop : bool
        Serve the capture over and over.
    """

    def __init__(
        self,
        data: Trial | PointCloudSequence,
        *,
        rate: float | None = None,
        host: str = "127.0.0.1",
        port: int = rt.DEFAULT_PORT,
        loop: bool = False,
    ):
        if isinstance(data, Trial):
            data = measured(data)
            seq = PointCloudSequence.from_trial(data)
            named = np.flatnonzero(~data.unlabeled)
            self.labels = [data.labels[k] for k in named]
            self._labeled = data.positions[:, named]
        elif isinstance(data, PointCloudSequence):
            seq, self.labels = data, []
            self._labeled = np.empty((data.n_frames, 0, 3))
        else:
            raise MocapkitError(f"cannot replay a {type(data).__name__}")
        self.rate = float(seq.rate if rate is None else rate)
        if not self.rate > 0 or not np.isfinite(self.rate):
            raise MocapkitError(f"replay rate must be positive, got {self.rate}")
        mm = 1000.0 / unit_scale(seq.units)
        self._labeled = self._labeled * mm
        self.seq = PointCloudSequence(
            seq.points * mm, seq.offsets, rate=self.rate, units="mm", first_frame=seq.first_frame
        )
        channel = seq.source.get("channel")
        within = np.arange(len(seq.points)) - np.repeat(seq.offsets[:-1], seq.counts)
        self._ids = np.asarray(channel if channel is not None else within, dtype=np.int64)
        self.host, self.port, self.loop = host, int(port), bool(loop)
        self._server: asyncio.base_events.Server | None = None
        self._event_loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._tasks: set[asyncio.Task] = set()
        self.clients = 0  # connections served so far

    @property
    def n_frames(self) -> int:
        return self.seq.n_frames

    # -- running ------------------------------------------------------------------------
    async def open(self) -> None:
        """Start listening (the current event loop serves the clients)."""
        try:
            self._server = await asyncio.start_server(self._client, self.host, self.port)
        except OSError as exc:
            raise MocapkitError(
                f"cannot listen on {self.host}:{self.port} ({exc.strerror or exc})"
            ) from None
        self.port = self._server.sockets[0].getsockname()[1]

    async def serve_forever(self) -> None:
        """Listen and serve until cancelled."""
        if self._server is None:
            await self.open()
        async with self._server:
            await self._server.serve_forever()

    def start(self) -> ReplayServer:
        """Serve from a background thread; returns once listening (:attr:`port` set)."""
        ready = threading.Event()
        failed: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._event_loop = loop
            try:
                loop.run_until_complete(self.open())
            except BaseException as exc:  # reported to start()'s caller
                failed.append(exc)
                ready.set()
                loop.close()
                return
            ready.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(self._shutdown())
                loop.close()

        self._thread = threading.Thread(target=run, name="mocapkit-replay", daemon=True)
        self._thread.start()
        ready.wait()
        if failed:
            raise failed[0]
        return self

    def close(self) -> None:
        """Stop a server started with :meth:`start`."""
        if self._thread is None or self._event_loop is None:
            return
        with contextlib.suppress(RuntimeError):  # the loop already stopped
            self._event_loop.call_soon_threadsafe(self._event_loop.stop)
        self._thread.join(timeout=5)
        self._thread = None

    def __enter__(self) -> ReplayServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    async def _shutdown(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    # -- one client ---------------------------------------------------------------------
    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.clients += 1
        task = asyncio.current_task()
        self._tasks.add(task)
        streaming: asyncio.Task | None = None
        writer.write(rt.text_packet(rt.COMMAND, "QTM RT Interface connected"))
        try:
            while True:
                size, kind = rt.HEADER.unpack(await reader.readexactly(rt.HEADER.size))
                body = await reader.readexactly(max(size - rt.HEADER.size, 0))
                if kind != rt.COMMAND:
                    writer.write(rt.text_packet(rt.ERROR, "Command packet expected"))
                    continue
                text = body.rstrip(b"\0").decode(errors="replace").strip()
                streaming = self._command(text, writer, streaming)
                await writer.drain()
        except (asyncio.IncompleteReadError, ConnectionError, asyncio.CancelledError):
            pass
        finally:
            if streaming is not None:
                streaming.cancel()
            self._tasks.discard(task)
            writer.close()
            with contextlib.suppress(ConnectionError, asyncio.CancelledError):
                await writer.wait_closed()

    def _command(
        self, text: str, writer: asyncio.StreamWriter, streaming: asyncio.Task | None
    ) -> asyncio.Task | None:
        """Answer one command; returns the client's streaming task (new, or as it was)."""
        words = text.split()
        verb = words[0].lower() if words else ""
        args = words[1:]
        if verb == "streamframes":
            if streaming is not None:
                streaming.cancel()
            if args and args[0].lower() == "stop":
                return None
            try:
                stream = _parse_stream(args, self.rate)
            except MocapkitError as exc:
                writer.write(rt.text_packet(rt.ERROR, str(exc)))
                return None
            return asyncio.get_running_loop().create_task(self._stream(writer, stream))
        if verb == "getstate":
            # QTM answers with its last state change
            state = (
                rt.EVENT_CONNECTED
                if streaming is None
                else rt.EVENT_RT_FROM_FILE_STOPPED
                if streaming.done()
                else rt.EVENT_RT_FROM_FILE_STARTED
            )
            writer.write(rt.event_packet(state))
            return streaming
        if verb == "getcurrentframe":
            try:
                comps = _parse_components(args)
            except MocapkitError as exc:
                writer.write(rt.text_packet(rt.ERROR, str(exc)))
                return streaming
            writer.write(self._frame_packet(0, 0, comps))
            return streaming
        writer.write(self._answer(verb, args))
        return streaming

    def _answer(self, verb: str, args: list[str]) -> bytes:
        """The packet answering a command that starts no stream."""
        if verb == "version":
            if len(args) == 1 and _supported_version(args[0]):
                return rt.text_packet(rt.COMMAND, f"Version set to {args[0]}")
            return rt.text_packet(rt.ERROR, "Version NOT supported")
        if verb == "qtmversion":
            from mocapkit import __version__

            return rt.text_packet(rt.COMMAND, f"QTM Version is mocapkit replay {__version__}")
        if verb == "byteorder":
            return rt.text_packet(rt.COMMAND, "Byte order is little endian")
        if verb == "getparameters":
            known = {"all", "general", "3d"}
            if not args or not all(a.lower() in known for a in args):
                return rt.text_packet(
                    rt.ERROR, "mocapkit replay has only the general and 3d parameters"
                )
            return rt.text_packet(
                rt.XML, rt.parameters_xml(args, self.rate, self.labels, self.n_frames)
            )
        if verb == "takecontrol":
            return rt.text_packet(rt.COMMAND, "You are now master")
        if verb == "releasecontrol":
            return rt.text_packet(rt.COMMAND, "You are now a regular client")
        if verb in (
            "new",
            "close",
            "start",
            "stop",
            "load",
            "save",
            "trig",
            "setqtmevent",
            "calibrate",
            "setparameters",
            "getcapturec3d",
            "getcaptureqtm",
            "led",
        ):
            return rt.text_packet(rt.ERROR, f"{verb} is not supported by mocapkit replay")
        return rt.text_packet(rt.ERROR, "Parse error")

    async def _stream(self, writer: asyncio.StreamWriter, stream: _Stream) -> None:
        """Send the frames at the rate, then the end of the data."""
        loop = asyncio.get_running_loop()
        t0, period, n = loop.time(), 1.0 / self.rate, 0
        try:
            while True:
                for f in range(self.n_frames):
                    delay = t0 + n * period - loop.time()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    if n % stream.every == 0:
                        writer.write(self._frame_packet(f, n, stream.components))
                        if writer.transport.get_write_buffer_size() > WRITE_LIMIT:
                            await writer.drain()
                    n += 1
                if not self.loop or self.n_frames == 0:
                    break
            writer.write(rt.packet(rt.NO_MORE_DATA, b""))
            writer.write(rt.event_packet(rt.EVENT_RT_FROM_FILE_STOPPED))
            await writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass

    def _frame_packet(self, f: int, n: int, components: list[int]) -> bytes:
        """Data packet of capture frame ``f`` sent as the ``n``-th frame of the stream."""
        parts = []
        rows = (
            slice(self.seq.offsets[f], self.seq.offsets[f + 1]) if self.n_frames else slice(0, 0)
        )
        for kind in components:
            if kind in (rt.C3D, rt.C3D_RES):
                pts = self._labeled[f] if self.n_frames else np.empty((0, 3))
                parts.append(rt.component_3d(kind, pts))
            else:
                parts.append(rt.component_3d(kind, self.seq.points[rows], self._ids[rows]))
        timestamp = round(n * 1e6 / self.rate)
        return rt.data_packet(timestamp, self.seq.first_frame + n, parts)


def measured(trial: Trial) -> Trial:
    """The trial's channels that a capture system measures: its real markers and its
    unlabeled trajectories, not the model outputs (angles, forces, bones, joint
    centres) that processing software writes beside them."""
    keep = set(raw_marker_columns(trial)) | set(np.flatnonzero(trial.unlabeled).tolist())
    if len(keep) == trial.n_markers:
        return trial
    cols = sorted(keep)
    out = trial.copy()
    out.positions = trial.positions[:, cols]
    out.labels = [trial.labels[k] for k in cols]
    out.residuals = out.filled = None
    return out


def _supported_version(text: str) -> bool:
    major, _, minor = text.partition(".")
    return major == "1" and minor.isdigit() and int(minor) >= 8


def _parse_components(words: list[str]) -> list[int]:
    if not words:
        raise MocapkitError("No components given")
    out = []
    for w in words:
        kind = rt.COMPONENTS.get(w.lower())
        if kind is None:
            raise MocapkitError(
                f"Unknown component {w}: mocapkit replay sends "
                "3D, 3DRes, 3DNoLabels and 3DNoLabelsRes"
            )
        out.append(kind)
    return out


def _parse_stream(args: list[str], rate: float) -> _Stream:
    """``streamframes FRAMES COMPONENTS...`` (FRAMES: ``allframes``, ``frequency:n`` or
    ``frequencydivisor:n``; ``udp:...`` is refused)."""
    words = [a for a in args if not a.lower().startswith("udp")]
    if len(words) != len(args):
        raise MocapkitError("UDP streaming is not supported by mocapkit replay")
    if not words:
        raise MocapkitError("streamframes needs a frame selection and components")
    sel, _, value = words[0].lower().partition(":")
    every = 1
    try:
        if sel == "frequency":
            every = max(1, round(rate / float(value)))
        elif sel == "frequencydivisor":
            every = max(1, int(value))
        elif sel != "allframes":
            raise MocapkitError(f"Unknown frame selection {words[0]}")
    except (ValueError, ZeroDivisionError):
        raise MocapkitError(f"Bad frame selection {words[0]}") from None
    return _Stream(_parse_components(words[1:]), every)
