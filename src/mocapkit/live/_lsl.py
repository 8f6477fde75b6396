"""Lab Streaming Layer (``pylsl``, the optional ``mocapkit[lsl]`` extra): ``lsl://NAME``
reads a motion-capture stream, :class:`LslOutlet` publishes the labeled markers.

An LSL stream has a fixed number of channels: a capture is ``3 K`` of them, the x, y and z
of K points (NaN where a point is not seen), so each point's place is its trajectory id.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from mocapkit.live._queue import Frame, FrameQueue, LiveError
from mocapkit.live._source import Source, SourceInfo

# seconds a closing outlet with consumers waits: liblsl sends from its own thread, and an
# outlet destroyed at once cut off the last frame or two it had been given
LINGER = 0.5

UNITS = {
    "mm": "mm",
    "millimeters": "mm",
    "millimetres": "mm",
    "cm": "cm",
    "centimeters": "cm",
    "m": "m",
    "meters": "m",
    "metres": "m",
}


def _pylsl():
    try:
        import pylsl
    except ImportError:
        raise LiveError("lsl needs the pylsl package: pip install 'mocapkit[lsl]'") from None
    except OSError as exc:  # its liblsl could not be loaded
        raise LiveError(f"pylsl cannot load liblsl ({exc})") from None
    return pylsl


class LslSource(Source):
    """Points of an LSL stream found by name (``lsl://NAME[?rate=HZ&units=mm]``).

    Parameters
    ----------
    name : str
        The stream's name.
    rate : float, optional
        Frames per second (default: the stream's nominal rate).
    units : str, optional
        Length unit (default: the unit of the stream's first channel in its description,
        else mm).
    timeout : float
        Seconds to look for the stream and to open it.
    """

    def __init__(
        self,
        name: str,
        *,
        rate: float | None = None,
        units: str | None = None,
        timeout: float = 5.0,
    ):
        self.name, self.rate, self.units, self.timeout = name, rate, units, float(timeout)
        self.url = f"lsl://{name}"
        self._inlet = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def open(self) -> SourceInfo:
        pylsl = _pylsl()
        found = pylsl.resolve_byprop("name", self.name, 1, self.timeout)
        if not found:
            raise LiveError(f"no LSL stream named {self.name!r} within {self.timeout:g} s")
        info = found[0]
        if info.channel_count() % 3 or info.channel_count() == 0:
            raise LiveError(
                f"{self.url} has {info.channel_count()} channels: a capture "
                "stream has x, y, z of each point (3 per point)"
            )
        rate = self.rate or info.nominal_srate()
        if not rate > 0:
            raise LiveError(f"{self.url} has no regular rate: give one (lsl://NAME?rate=HZ)")
        self._inlet = pylsl.StreamInlet(info, max_buflen=1, recover=False)
        try:
            self._inlet.open_stream(timeout=self.timeout)
        except pylsl.TimeoutError:
            raise LiveError(f"{self.url} did not open within {self.timeout:g} s") from None
        self.rate = float(rate)
        units = self.units or _stream_units(self._inlet.info()) or "mm"
        return SourceInfo(self.rate, units, [], f"{self.url} ({info.hostname()})")

    def start(self, sink: FrameQueue) -> None:
        if self._inlet is None:
            self.open()
        self._thread = threading.Thread(
            target=self._run, args=(sink,), name="mocapkit-lsl", daemon=True
        )
        self._thread.start()

    def _run(self, sink: FrameQueue) -> None:
        import time

        pylsl = _pylsl()
        number = 0
        while not self._stop.is_set():
            try:
                sample, stamp = self._inlet.pull_sample(timeout=0.2)
            except pylsl.LostError:
                sink.close("lost", f"lost {self.url} after {sink.received} frames")
                return
            if sample is None:
                continue
            received = time.perf_counter()
            xyz = np.asarray(sample, dtype=np.float64).reshape(-1, 3)
            seen = np.flatnonzero(np.isfinite(xyz).all(axis=1))
            number += 1
            sink.put(Frame(number, stamp, xyz[seen], seen.astype(np.int64), received))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        if self._inlet is not None:
            self._inlet.close_stream()
            self._inlet = None


def _stream_units(info) -> str | None:
    """The unit of the first channel in a stream's description (XDF MoCap meta-data)."""
    unit = info.desc().child("channels").child("channel").child_value("unit")
    return UNITS.get(unit.strip().lower()) if unit else None


class LslOutlet:
    """Publish each labeled frame to LSL: ``3 T`` float32 channels, the x, y, z of every
    labeled marker (``NAME_X``...; NaN while unlabeled), at the source's rate, with the
    XDF MoCap channel description.

    Parameters
    ----------
    name : str
        The stream's name.
    names : list of str
        The labeler's markers.
    rate : float
    units : str
    """

    def __init__(self, name: str, names: list[str], rate: float, units: str):
        pylsl = _pylsl()
        info = pylsl.StreamInfo(
            name, "MoCap", 3 * len(names), rate, pylsl.cf_float32, f"mocapkit-live-{name}"
        )
        channels = info.desc().append_child("channels")
        for marker in names:
            for axis in "XYZ":
                ch = channels.append_child("channel")
                ch.append_child_value("label", f"{marker}_{axis}")
                ch.append_child_value("marker", marker)
                ch.append_child_value("type", f"Position{axis}")
                ch.append_child_value("unit", units)
        self.name, self.n = name, len(names)
        self._outlet = pylsl.StreamOutlet(info)
        self.sent = 0

    def push(self, points: np.ndarray, labels: np.ndarray) -> None:
        """Publish one frame's labeled points."""
        sample = np.full((self.n, 3), np.nan, dtype=np.float32)
        have = labels >= 0
        sample[labels[have]] = points[have]
        self._outlet.push_sample(sample.ravel())
        self.sent += 1

    def close(self) -> None:
        """Stop publishing, once the consumers had :data:`LINGER` to take the last frames."""
        if self._outlet is not None and self._outlet.have_consumers():
            time.sleep(LINGER)
        self._outlet = None
