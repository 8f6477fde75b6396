"""Frames as they arrive, the bounded queue between a source and the labeler, and
latency statistics."""

from __future__ import annotations

import threading
import time
from array import array
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError

DEFAULT_QUEUE = 32  # frames waiting for the labeler at most, when no rate says more
# seconds of frames that may wait for the labeler in a live session: the slowest frames
# (a full identification with ghosts, ~0.1-0.2 s on a busy machine) pass without drops
DEFAULT_QUEUE_SECONDS = 0.5


class LiveError(MocapkitError):
    """A capture system that cannot be reached, is lost, or sends what cannot be used."""


@dataclass
class Frame:
    """One frame of unlabeled points from a capture system.

    Attributes
    ----------
    number : int
        The source's frame number.
    time : float
        The source's time stamp, in seconds.
    points : (N, 3) ndarray of float64
        The frame's points (finite), in the source's units.
    ids : (N,) ndarray of int64
        The source's trajectory id of each point (QTM keeps it while it follows the
        point), -1 where it gives none.
    received : float
        ``time.perf_counter()`` when the packet arrived.
    delivered : float or None
        ``time.perf_counter()`` when the frame's labels went out (the labeler's, or the
        interim labels of :class:`~mocapkit.live.Interim`); ``None`` until then.
    interim : (N,) ndarray of int64 or None
        The interim labels given to the frame, if any.
    """

    number: int
    time: float
    points: np.ndarray
    ids: np.ndarray
    received: float = field(default_factory=time.perf_counter)
    delivered: float | None = field(default=None, repr=False)
    interim: np.ndarray | None = field(default=None, repr=False)
    # (for Interim: the frame's place in arrival order, and since which frame each of
    # its ids has been in every frame)
    seq: int = field(default=-1, repr=False)
    since: np.ndarray | None = field(default=None, repr=False)


class FrameQueue:
    """A bounded, thread-safe queue of frames that drops the oldest when full.

    A source thread puts frames in; the labeler takes them out. When the labeler falls
    behind, the oldest frame waiting is dropped (and counted, and kept in
    :attr:`dropped_frames` when ``keep_dropped``), so the labeler always works on the
    newest data and the wait is bounded.

    Parameters
    ----------
    maxlen : int
        Frames waiting at most.
    keep_dropped : bool
        Keep the dropped frames (their points still go to the recorded output).
    on_put : callable, optional
        Called with each frame put, in the putting thread, before it is queued.
    """

    def __init__(self, maxlen: int = DEFAULT_QUEUE, keep_dropped: bool = False, on_put=None):
        if maxlen < 1:
            raise MocapkitError(f"queue length must be at least 1, got {maxlen}")
        self._items: deque[Frame] = deque()
        self._cond = threading.Condition()
        self.maxlen = int(maxlen)
        self.keep_dropped = keep_dropped
        self.on_put = on_put
        self.received = 0
        self.dropped = 0
        self.dropped_frames: list[Frame] = []
        self.closed = False
        self.reason: str | None = None
        self.error: str | None = None

    def put(self, frame: Frame) -> None:
        """Add a frame, dropping the oldest waiting one if the queue is full."""
        if self.on_put is not None and not self.closed:
            self.on_put(frame)
        with self._cond:
            if self.closed:
                return
            self.received += 1
            if len(self._items) >= self.maxlen:
                old = self._items.popleft()
                self.dropped += 1
                if self.keep_dropped:
                    self.dropped_frames.append(old)
            self._items.append(frame)
            self._cond.notify()

    def get(self, timeout: float | None = None) -> Frame | None:
        """The oldest waiting frame; ``None`` when none came within ``timeout`` seconds or
        the queue is closed and empty."""
        with self._cond:
            if not self._items and not self.closed:
                self._cond.wait(timeout)
            return self._items.popleft() if self._items else None

    def close(self, reason: str = "end_of_stream", error: str | None = None) -> None:
        """No more frames will come: the stream ended (``reason``), or failed (``error``,
        one line for the user). The first call wins."""
        with self._cond:
            if not self.closed:
                self.closed, self.reason, self.error = True, reason, error
            self._cond.notify_all()

    @property
    def finished(self) -> bool:
        """Closed and nothing left to take."""
        with self._cond:
            return self.closed and not self._items

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class LatencyStats:
    """Seconds from packet received to labeled frame ready, frame after frame."""

    def __init__(self):
        self._values = array("d")

    def add(self, seconds: float) -> None:
        self._values.append(seconds)

    def __len__(self) -> int:
        return len(self._values)

    def summary(self) -> dict:
        """``p50``, ``p95``, ``p99``, ``max`` and ``mean`` in milliseconds (``None``
        without frames), and ``frames``."""
        v = np.frombuffer(self._values, dtype=np.float64) * 1000.0
        if v.size == 0:
            return {"frames": 0, "p50": None, "p95": None, "p99": None, "max": None, "mean": None}
        p50, p95, p99 = np.percentile(v, [50, 95, 99])
        return {
            "frames": int(v.size),
            "p50": float(p50),
            "p95": float(p95),
            "p99": float(p99),
            "max": float(v.max()),
            "mean": float(v.mean()),
        }
