"""Where live frames come from: the :class:`Source` interface, a paced file source, and
:func:`open_source` for ``qtm://``, ``natnet://``, ``file://`` URLs."""

from __future__ import annotations

import abc
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np

from mocapkit.live._queue import Frame, FrameQueue, LiveError
from mocapkit.trial import PointCloudSequence


@dataclass
class SourceInfo:
    """What a source says about its stream once connected.

    Attributes
    ----------
    rate : float
        Frames per second.
    units : str
        Length unit of the points.
    labels : list of str
        Names the system gives its labeled trajectories (unused by labeling).
    description : str
        The source in words, for messages.
    """

    rate: float
    units: str = "mm"
    labels: list[str] = field(default_factory=list)
    description: str = ""


class Source(abc.ABC):
    """A running capture that delivers unlabeled frames.

    :meth:`open` connects and returns the stream's :class:`SourceInfo`; :meth:`start`
    then delivers frames into a :class:`FrameQueue` from a background thread until the
    stream ends, when it closes the queue (with an error line if the stream was lost);
    :meth:`stop` ends it early. A source is used once.
    """

    url: str = ""

    @abc.abstractmethod
    def open(self) -> SourceInfo:
        """Connect; raises :class:`LiveError` when the source cannot be used."""

    @abc.abstractmethod
    def start(self, sink: FrameQueue) -> None:
        """Deliver frames into ``sink`` from a background thread."""

    @abc.abstractmethod
    def stop(self) -> None:
        """End the stream and release the connection (safe to call more than once)."""

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class FileSource(Source):
    """A recorded capture played at its rate (``file://PATH``).

    Parameters
    ----------
    data : str, path, Trial or PointCloudSequence
        The capture (a file is read on :meth:`open`).
    rate : float, optional
        Frames per second (default: the capture's; required for point-cloud text).
    speed : float
        Playback speed: 2 plays twice as fast, 0 as fast as the labeler takes frames (no
        frame is dropped then).
    """

    def __init__(self, data, *, rate: float | None = None, speed: float = 1.0):
        self.data, self.rate, self.speed = data, rate, float(speed)
        self.url = f"file://{data}" if isinstance(data, str | Path) else "file://<memory>"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._seq: PointCloudSequence | None = None
        self._ids: np.ndarray | None = None

    def open(self) -> SourceInfo:
        data = self.data
        if isinstance(data, str | Path):
            from mocapkit.io import read

            path = Path(data)
            if path.suffix.lower() in (".txt", ".csv") and self.rate is None:
                raise LiveError(
                    "a point-cloud text file has no frame rate: give one (file://PATH?rate=HZ)",
                    path,
                )
            data = read(path, rate=self.rate or 100.0)
        seq = data if isinstance(data, PointCloudSequence) else PointCloudSequence.from_trial(data)
        rate = float(self.rate or seq.rate)
        within = np.arange(len(seq.points)) - np.repeat(seq.offsets[:-1], seq.counts)
        channel = seq.source.get("channel")
        self._ids = np.asarray(within if channel is None else channel, dtype=np.int64)
        self._seq, self.rate = seq, rate
        return SourceInfo(rate, seq.units, [], self.url)

    def start(self, sink: FrameQueue) -> None:
        if self._seq is None:
            self.open()
        self._thread = threading.Thread(
            target=self._run, args=(sink,), name="mocapkit-file-source", daemon=True
        )
        self._thread.start()

    def _run(self, sink: FrameQueue) -> None:
        seq, period = self._seq, 1.0 / self.rate
        t0 = time.perf_counter()
        for f in range(seq.n_frames):
            if self._stop.is_set():
                break
            if self.speed > 0:
                delay = t0 + f * period / self.speed - time.perf_counter()
                if delay > 0 and self._stop.wait(delay):
                    break
            else:
                while len(sink) and not self._stop.is_set():
                    time.sleep(0.0002)  # as fast as the labeler takes them
            rows = slice(seq.offsets[f], seq.offsets[f + 1])
            sink.put(Frame(seq.first_frame + f, f * period, seq.points[rows], self._ids[rows]))
        sink.close("end_of_stream")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)


def open_source(url: str, *, timeout: float = 5.0) -> Source:
    """The :class:`Source` of a URL.

    ``qtm://HOST[:PORT][?component=3dnolabels|3dnolabelsres]``: Qualisys Track Manager's
    real-time protocol (port 22223 by default). ``natnet://HOST[:PORT][?rate=HZ]``:
    OptiTrack Motive's NatNet stream (command port 1510 by default).
    ``lsl://NAME[?rate=HZ&units=mm]``: a Lab Streaming Layer stream of x, y, z channels.
    ``file://PATH[?rate=HZ&speed=X]``: a recorded capture paced at its rate. A plain
    path is taken as ``file://``.
    """
    parts = urlsplit(url)
    query = dict(q.split("=", 1) if "=" in q else (q, "") for q in parts.query.split("&") if q)
    scheme = parts.scheme.lower()
    if scheme == "qtm":
        from mocapkit.live._qtm import QtmSource

        host, port = _host_port(parts, url, "qtm://HOST[:PORT]")
        return QtmSource(
            host,
            port,
            component=query.pop("component", "3dnolabels"),
            timeout=timeout,
            **_no_more(query, url),
        )
    if scheme == "file" or (scheme == "" and parts.path):
        path = unquote(parts.netloc + parts.path) if scheme else url
        try:
            rate = float(query.pop("rate")) if "rate" in query else None
            speed = float(query.pop("speed", 1.0))
        except ValueError:
            raise LiveError(f"rate and speed of {url!r} must be numbers") from None
        _no_more(query, url)
        if not Path(path).is_file():
            raise LiveError("no such file", path)
        return FileSource(path, rate=rate, speed=speed)
    if scheme == "natnet":
        from mocapkit.live._natnet import NatNetSource

        host, port = _host_port(parts, url, "natnet://HOST[:PORT]")
        try:
            rate = float(query.pop("rate")) if "rate" in query else None
        except ValueError:
            raise LiveError(f"the rate of {url!r} must be a number") from None
        _no_more(query, url)
        return NatNetSource(host, port, rate=rate, timeout=timeout)
    if scheme == "lsl":
        from mocapkit.live._lsl import LslSource

        name = unquote(parts.netloc + parts.path)
        if not name:
            raise LiveError(f"no stream name in {url!r} (lsl://NAME)")
        try:
            rate = float(query.pop("rate")) if "rate" in query else None
        except ValueError:
            raise LiveError(f"the rate of {url!r} must be a number") from None
        units = query.pop("units", None)
        _no_more(query, url)
        return LslSource(name, rate=rate, units=units, timeout=timeout)
    raise LiveError(
        f"unknown source {url!r}: use qtm://HOST[:PORT], "
        "natnet://HOST[:PORT], lsl://NAME or file://PATH"
    )


def _host_port(parts, url: str, form: str) -> tuple[str, int | None]:
    if not parts.hostname:
        raise LiveError(f"no host in {url!r} ({form})")
    try:
        return parts.hostname, parts.port
    except ValueError:
        raise LiveError(f"bad port in {url!r}") from None


def _no_more(query: dict, url: str) -> dict:
    if query:
        raise LiveError(f"unknown option {next(iter(query))!r} in {url!r}")
    return {}
