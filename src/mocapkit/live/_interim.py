"""Interim labels: a frame the labeler has not labeled within a deadline (it is busy with
an identification, tens of ms) goes out at once labeled by the source's trajectory ids,
each id keeping the marker the labeler last gave it."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from mocapkit.live._queue import Frame, LatencyStats

DEFAULT_INTERIM = 0.001  # seconds a frame waits for the labeler before interim labels


class Interim:
    """Deliver frames the labeler is late with, labeled by trajectory continuity.

    The capture system keeps a trajectory id on a point while it follows it (QTM's
    unidentified trajectories, NatNet's marker ids). After each frame the labeler
    labels, :meth:`labeled` keeps which marker each id was; a frame whose labels are
    not out ``after`` seconds after it arrived gets those for the ids present in every
    frame since (an id the labeler has not labeled, a new one, one that went away in
    between or -1 stays unlabeled: a system may give a freed id to another point), and
    is handed to ``deliver`` from this object's thread, unless none of its ids has a
    label (then it waits for the labeler). A frame that comes while the labeler has been
    busy longer than ``after``, or with another frame already waiting, gets them at once
    (from the source's thread). The labeler still labels every frame it
    gets; its labels are the recorded ones, and no frame is delivered twice (see
    :meth:`claim`).

    Parameters
    ----------
    after : float
        Seconds a frame waits for the labeler.
    deliver : callable
        ``deliver(frame, labels)``, called once for each interim frame.
    latency : LatencyStats
        Gets, for each interim frame, the seconds from packet received to its labels out.
    """

    def __init__(
        self, after: float, deliver: Callable[[Frame, np.ndarray], None], latency: LatencyStats
    ):
        self.after, self.deliver, self.latency = float(after), deliver, latency
        self._cond = threading.Condition()
        self._pending: deque[Frame] = deque()
        self._closed = False
        # sorted ids the labeler labeled last, the slot of each, and the frame (seq)
        self._map = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), -1)
        self._seq = 0  # frames added
        self._runs: dict[int, int] = {}  # id -> first frame of its current run
        self._busy: tuple[int, float] | None = None  # the labeler's frame (seq), since
        self.frames = 0  # frames delivered with interim labels
        self._thread = threading.Thread(target=self._run, name="mocapkit-interim", daemon=True)

    def start(self) -> Interim:
        self._thread.start()
        return self

    def add(self, frame: Frame) -> None:
        """A frame arrived (from the source's thread)."""
        run, seq = self._runs, self._seq
        ids = frame.ids.tolist()
        # (the runs of the last frame's ids only: one missing there starts a new run)
        self._runs = {i: run.get(i, seq) for i in ids}
        frame.seq, frame.since = seq, np.array([self._runs[i] for i in ids], np.int64)
        busy = self._busy
        late = busy is not None and (
            seq - busy[0] > 1 or time.perf_counter() - busy[1] > self.after
        )
        with self._cond:
            self._seq = seq + 1
            if not (late and self._label(frame)):
                self._pending.append(frame)
                if len(self._pending) == 1:  # (else it waits for an earlier deadline)
                    self._cond.notify()
                return
        self._delivered(frame)

    def begin(self, frame: Frame) -> None:
        """The labeler starts on ``frame``."""
        self._busy = (frame.seq, time.perf_counter())

    def claim(self, frame: Frame, ready: float) -> bool:
        """The labeler labeled ``frame`` at ``ready``: whether its labels are the ones
        to deliver (False when interim labels went out first)."""
        self._busy = None
        with self._cond:
            if frame.delivered is not None:
                return False
            frame.delivered = ready
            return True

    def labeled(self, frame: Frame, labels: np.ndarray) -> None:
        """The labeler's labels of the last frame it labeled."""
        keep = (labels >= 0) & (frame.ids >= 0)
        ids, slots = frame.ids[keep], labels[keep]
        order = np.argsort(ids, kind="stable")
        self._map = (ids[order], slots[order], frame.seq)  # (replaced at once)

    def labels_of(self, frame: Frame) -> np.ndarray:
        """(N,) interim labels of a frame's points (-1: none)."""
        known, slots, seq = self._map
        ids = frame.ids
        out = np.full(ids.size, -1, dtype=np.int64)
        if known.size == 0 or ids.size == 0 or frame.since is None:
            return out
        at = np.minimum(np.searchsorted(known, ids), known.size - 1)
        hit = (known[at] == ids) & (ids >= 0) & (frame.since <= seq)
        if np.unique(ids[hit]).size == np.count_nonzero(hit):  # ids must not repeat
            out[hit] = slots[at[hit]]
        return out

    def close(self) -> None:
        """Stop; frames still waiting are left to the labeler."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=5)

    def _next_due(self) -> Frame | None:
        """The next frame whose deadline passed undelivered, interim-labeled (None when
        closed). Called with the lock held."""
        while not self._closed:
            if not self._pending:
                self._cond.wait()
                continue
            frame = self._pending[0]
            if frame.delivered is not None:
                self._pending.popleft()
                continue
            wait = frame.received + self.after - time.perf_counter()
            if wait > 0:
                self._cond.wait(wait)
                continue
            self._pending.popleft()
            if self._label(frame):
                return frame
        return None

    def _label(self, frame: Frame) -> bool:
        """Give ``frame`` its interim labels, if it has any (with the lock held)."""
        labels = self.labels_of(frame)
        if not (labels >= 0).any():  # it waits for the labeler: nothing to give
            return False
        frame.interim = labels
        frame.delivered = time.perf_counter()
        self.frames += 1
        self.latency.add(frame.delivered - frame.received)
        return True

    def _delivered(self, frame: Frame) -> None:
        self.deliver(frame, frame.interim)

    def _run(self) -> None:
        while True:
            with self._cond:
                frame = self._next_due()
            if frame is None:
                return
            self._delivered(frame)
