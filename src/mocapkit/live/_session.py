"""The live loop: frames from a source through a bounded queue into the streaming
labeler, each labeled frame published and recorded."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.live._interim import DEFAULT_INTERIM, Interim
from mocapkit.live._publish import Publisher, frame_message
from mocapkit.live._queue import DEFAULT_QUEUE_SECONDS, Frame, FrameQueue, LatencyStats
from mocapkit.live._source import Source, SourceInfo
from mocapkit.template.model import Template
from mocapkit.track import Labeler, LabelResult, scaled_template, unit_scale
from mocapkit.trial import PointCloudSequence, Trial

MAX_FILLED_GAP = 10.0  # seconds: longer runs of missing frame numbers are not filled in
# seconds a thread holds Python's lock before another may run (default 5 ms): the
# source's and the interim thread's work must not wait behind the labeler's
SWITCH_INTERVAL = 0.0002


@dataclass
class _Record:
    """One frame as recorded for the output (labels -1 for a dropped frame)."""

    frame: Frame
    labels: np.ndarray
    flags: list[str]


@dataclass
class LiveResult:
    """What a live session did.

    Attributes
    ----------
    info : SourceInfo
    names : list of str
        Label of each slot (template marker of one instance).
    instances : list of (M,) ndarray of int
        Slots of each instance.
    templates : list of Template
        The templates used, in the source's units.
    reason : str
        Why it ended: ``end_of_stream``, ``frames`` (``max_frames`` reached),
        ``interrupted`` (Ctrl-C), ``lost`` or ``error``.
    error : str or None
        One line saying what went wrong (``lost``, ``error``).
    frames_received, frames_dropped, frames_labeled, frames_rejected : int
        Frames the source sent, dropped by the queue because the labeler was behind,
        labeled, and refused by the labeler (absurd frames: labeled as nothing).
    latency : LatencyStats
        Packet received to the frame's labels out: the labeler's, or interim labels
        when the labeler was later than the deadline (:class:`Interim`).
    exact_latency : LatencyStats
        Packet received to the labeler's labels ready, for every frame it labeled.
    labeling : LatencyStats
        The labeler's part of it (``push``); the rest is the wait in the queue and the
        hand-over between threads.
    frames_interim : int
        Frames delivered with interim labels.
    interim_labels, interim_agreed, interim_other, interim_exact : int
        In the interim frames the labeler labeled later: the points given an interim
        label, those the labeler then gave the same label, those it gave another, and
        the points it labeled.
    stats : dict
        The labeler's statistics.
    """

    info: SourceInfo
    names: list[str]
    instances: list[np.ndarray]
    templates: list[Template]
    reason: str = "end_of_stream"
    error: str | None = None
    frames_received: int = 0
    frames_dropped: int = 0
    frames_labeled: int = 0
    frames_rejected: int = 0
    frames_whole: int = 0  # frames with every marker of every instance labeled
    points: int = 0
    labeled_points: int = 0
    seconds: float = 0.0
    published: int = 0
    publish_skipped: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)
    exact_latency: LatencyStats = field(default_factory=LatencyStats)
    labeling: LatencyStats = field(default_factory=LatencyStats)
    frames_interim: int = 0
    interim_labels: int = 0
    interim_other: int = 0
    interim_agreed: int = 0
    interim_exact: int = 0
    stats: dict = field(default_factory=dict)
    records: list[_Record] | None = None

    @property
    def rf(self) -> float:
        """Fraction of labeled frames with every marker of every instance labeled."""
        return self.frames_whole / self.frames_labeled if self.frames_labeled else 0.0

    def label_result(self) -> LabelResult:
        """The recorded stream as a :class:`~mocapkit.track.LabelResult` (frames dropped
        by the queue hold their points, unlabeled; missing frame numbers are empty
        frames). Needs ``record=True``."""
        if self.records is None:
            raise MocapkitError("the session did not record its frames")
        recs = self._in_order()
        pts = [r.frame.points for r in recs]
        ids = np.concatenate([r.frame.ids for r in recs]) if recs else np.empty(0, int)
        counts = [len(p) for p in pts]
        seq = PointCloudSequence(
            np.concatenate(pts) if pts else np.empty((0, 3)),
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            rate=self.info.rate,
            units=self.info.units,
            first_frame=recs[0].frame.number if recs else 1,
            source=_channels(ids, counts),
        )
        labels = np.concatenate([r.labels for r in recs]) if recs else np.empty(0, int)
        return LabelResult(
            names=self.names,
            instances=self.instances,
            sequence=seq,
            labels=labels.astype(np.int64),
            flags=[r.flags for r in recs],
            seconds=self.seconds,
            stats=dict(self.stats),
            templates=self.templates,
        )

    def _in_order(self) -> list[_Record]:
        """Records in arrival order, empty frames standing in for missing numbers."""
        recs = sorted(self.records, key=lambda r: r.frame.received)
        out: list[_Record] = []
        longest = MAX_FILLED_GAP * self.info.rate
        empty = np.empty((0, 3))
        for r in recs:
            if out:
                last = out[-1].frame
                gap = r.frame.number - last.number - 1
                for k in range(gap if 0 < gap <= longest else 0):
                    f = Frame(
                        last.number + k + 1,
                        last.time + (k + 1) / self.info.rate,
                        empty,
                        np.empty(0, np.int64),
                        last.received,
                    )
                    out.append(_Record(f, np.empty(0, np.int64), ["missing"]))
            out.append(r)
        return out

    def to_trial(self) -> Trial:
        """Labeled trajectories, then every unlabeled point by its source trajectory id."""
        out = self.label_result().to_trial()
        out.add_log(
            "live",
            source=self.info.description,
            rate=self.info.rate,
            templates=[t.name for t in self.templates],
            frames_received=self.frames_received,
            frames_dropped=self.frames_dropped,
            end=self.reason,
        )
        return out

    def report(self) -> dict:
        """JSON-ready summary: frames, drops, latency (ms), labeling, the labeler's
        statistics."""
        return {
            "source": self.info.description,
            "rate": self.info.rate,
            "units": self.info.units,
            "end": self.reason,
            "error": self.error,
            "frames_received": self.frames_received,
            "frames_dropped": self.frames_dropped,
            "frames_labeled": self.frames_labeled,
            "frames_rejected": self.frames_rejected,
            "latency_ms": self.latency.summary(),
            "exact_latency_ms": self.exact_latency.summary(),
            "labeling_ms": self.labeling.summary(),
            "frames_interim": self.frames_interim,
            "interim": {
                "labels": self.interim_labels,
                "agreed": self.interim_agreed,
                "other_label": self.interim_other,
                "labeler_labels": self.interim_exact,
            },
            "points": self.points,
            "labeled_points": self.labeled_points,
            "rf": self.rf,
            "seconds": self.seconds,
            "published": self.published,
            "publish_skipped": self.publish_skipped,
            "labeler": dict(self.stats),
        }


def _channels(ids: np.ndarray, counts: list[int]) -> dict:
    """The ``channel``/``labels`` source entries that make each trajectory id one
    unlabeled column of the output (none when an id is missing or repeats in a frame)."""
    if ids.size == 0 or (ids < 0).any():
        return {}
    frame_of = np.repeat(np.arange(len(counts)), counts)
    pairs = np.unique(np.stack([frame_of, ids]), axis=1)
    if pairs.shape[1] != ids.size:
        return {}
    uniq, channel = np.unique(ids, return_inverse=True)
    return {"channel": channel, "labels": [f"*{i}" for i in uniq.tolist()]}


class _Loop:
    """The labeling loop's state (one frame at a time)."""

    def __init__(
        self, labeler: Labeler, result: LiveResult, record: bool, publisher: Publisher | None
    ):
        self.labeler, self.result, self.publisher = labeler, result, publisher
        self.record = record
        self.interim: Interim | None = None
        self.outlet = None  # an LslOutlet
        self.dropped = 0  # frames the queue dropped so far (for the messages)
        self.prev = np.zeros(labeler.n_slots, dtype=bool)
        self.n_slots = labeler.n_slots

    def frame(self, frame: Frame, dropped: int) -> None:
        res = self.result
        if self.interim is not None:
            self.interim.begin(frame)
        start = time.perf_counter()
        try:
            labels = self.labeler.push(frame.points)
            flags = sorted(self.labeler.flags)
        except MocapkitError:  # an absurd frame (thousands of points): nothing labeled
            labels = np.full(len(frame.points), -1, dtype=np.int64)
            flags = ["rejected"]
            res.frames_rejected += 1
        ready = time.perf_counter()
        res.exact_latency.add(ready - frame.received)
        res.labeling.add(ready - start)
        res.frames_labeled += 1
        first = self.interim is None or self.interim.claim(frame, ready)
        if first:
            res.latency.add(ready - frame.received)
        else:
            self._compare(frame.interim, labels)
        if self.interim is not None:
            self.interim.labeled(frame, labels)
        now = np.zeros(self.n_slots, dtype=bool)
        now[labels[labels >= 0]] = True
        n_labeled = int(np.count_nonzero(now))
        res.points += len(labels)
        res.labeled_points += n_labeled
        res.frames_whole += n_labeled == self.n_slots
        if self.record:
            res.records.append(_Record(frame, labels, flags))
        if self.outlet is not None and first:
            self.outlet.push(frame.points, labels)
        if self.publisher is not None and first:
            self.publisher.publish(
                frame_message(
                    frame.number,
                    frame.time,
                    self.labeler.names,
                    frame.points,
                    labels,
                    frame.ids,
                    now & ~self.prev,
                    dropped,
                )
            )
        self.prev = now

    def _compare(self, interim: np.ndarray, labels: np.ndarray) -> None:
        """Count how the interim labels of a frame compare with the labeler's."""
        res = self.result
        given = interim >= 0
        res.interim_labels += int(np.count_nonzero(given))
        res.interim_agreed += int(np.count_nonzero(given & (interim == labels)))
        res.interim_other += int(np.count_nonzero(given & (labels >= 0) & (interim != labels)))
        res.interim_exact += int(np.count_nonzero(labels >= 0))

    def deliver(self, frame: Frame, labels: np.ndarray) -> None:
        """Publish a frame with interim labels (from the :class:`Interim` thread)."""
        if self.outlet is not None:
            self.outlet.push(frame.points, labels)
        if self.publisher is not None:
            self.publisher.publish(
                frame_message(
                    frame.number,
                    frame.time,
                    self.labeler.names,
                    frame.points,
                    labels,
                    frame.ids,
                    np.zeros(self.n_slots, dtype=bool),
                    self.dropped,
                    interim=True,
                )
            )


def run_live(
    source: Source,
    templates: Sequence[Template],
    instances=1,
    *,
    max_frames: int | None = None,
    publisher: Publisher | None = None,
    queue_size: int | None = None,
    record: bool = True,
    interim: float | None = DEFAULT_INTERIM,
    lsl: str | None = None,
    **options,
) -> LiveResult:
    """Label a live stream frame by frame until it ends.

    The source is opened here; its frames wait in a :class:`FrameQueue` of
    ``queue_size`` (the oldest dropped when the labeler falls behind) and each goes
    through :class:`mocapkit.track.Labeler` (``push``), built as
    ``label(..., backward=False)`` builds its forward pass: templates in the source's
    units, ``instances`` copies, the source's rate. Ctrl-C ends the session normally.
    A frame the labeler has not labeled ``interim`` seconds after it arrived (it is busy
    identifying) goes out labeled by the source's trajectory ids (:class:`Interim`); the
    labeler's labels are still the recorded ones.

    Parameters
    ----------
    source : Source
    templates : list of Template
    instances : int or list of int
    max_frames : int, optional
        Stop after labeling this many frames.
    publisher : Publisher, optional
        Started; each labeled frame is published to it (:func:`frame_message`).
    queue_size : int, optional
        Frames waiting for the labeler at most (default: half a second of frames, 8 at
        least).
    record : bool
        Keep every frame for :meth:`LiveResult.to_trial` (off: counts only).
    interim : float or None
        Deadline in seconds for interim labels (default 1 ms; ``None`` or 0: every
        frame waits for the labeler).
    lsl : str, optional
        Also publish each labeled frame as this Lab Streaming Layer stream
        (:class:`~mocapkit.live.LslOutlet`; needs ``pylsl``).
    **options
        Passed to :class:`~mocapkit.track.Labeler` (``model``, ``acceleration``,
        ``identify_options``...).

    Returns
    -------
    LiveResult
        Also when the connection was lost (``reason``, ``error``).
    """
    info = source.open()
    try:
        templates = [scaled_template(t, info.units) for t in templates]
        labeler = Labeler(templates, instances, rate=info.rate, units=info.units, **options)
    except BaseException:
        source.stop()
        raise
    _warm_up(templates, instances, info, options)
    result = LiveResult(
        info,
        list(labeler.names),
        [i.slots for i in labeler.instances],
        templates,
        records=[] if record else None,
    )
    if queue_size is None:
        queue_size = max(8, round(DEFAULT_QUEUE_SECONDS * info.rate))
    loop = _Loop(labeler, result, record, publisher)
    if lsl:
        from mocapkit.live._lsl import LslOutlet

        try:
            loop.outlet = LslOutlet(lsl, list(labeler.names), info.rate, info.units)
        except BaseException:
            source.stop()
            raise
    if interim:
        loop.interim = Interim(interim, loop.deliver, result.latency)
    try:
        queue = FrameQueue(
            queue_size, keep_dropped=record, on_put=loop.interim.add if loop.interim else None
        )
    except BaseException:
        source.stop()
        raise
    switch = sys.getswitchinterval()
    sys.setswitchinterval(min(switch, SWITCH_INTERVAL))
    t0 = time.perf_counter()
    try:
        if loop.interim is not None:
            loop.interim.start()
        source.start(queue)
        result.reason = _consume(queue, loop, max_frames)
    except KeyboardInterrupt:
        result.reason = "interrupted"
    finally:
        source.stop()
        if loop.interim is not None:
            loop.interim.close()
        if loop.outlet is not None:  # its consumers get the last frames before it goes
            loop.outlet.close()
        sys.setswitchinterval(switch)
    result.seconds = time.perf_counter() - t0
    result.frames_interim = loop.interim.frames if loop.interim else 0
    if result.reason not in ("frames", "interrupted"):
        result.reason, result.error = queue.reason or "end_of_stream", queue.error
    result.frames_received, result.frames_dropped = queue.received, queue.dropped
    if record:
        result.records += [
            _Record(f, np.full(len(f.points), -1, dtype=np.int64), ["dropped"])
            for f in queue.dropped_frames
        ]
    result.stats = dict(labeler.stats)
    if publisher is not None:
        result.published, result.publish_skipped = publisher.sent, publisher.skipped
    return result


def _warm_up(templates: list[Template], instances, info: SourceInfo, options: dict) -> None:
    """Label one made-up frame with a throwaway labeler before the stream starts: the
    first identification loads and compiles what it needs (a quarter second), which
    would otherwise delay the first live frames."""
    frames = []
    for t in templates:
        if t.reference is not None:
            frames.append(np.asarray(t.reference, dtype=np.float64))
    if not frames:  # points spread as a body's would be
        rng = np.random.default_rng(0)
        size = unit_scale(info.units)  # a metre
        n = sum(t.n_markers for t in templates)
        frames.append(rng.uniform(0.0, size, size=(n, 3)))
    try:
        Labeler(templates, instances, rate=info.rate, units=info.units, **options).push(
            np.concatenate(frames)
        )
    except MocapkitError:
        pass


def _consume(queue: FrameQueue, loop: _Loop, max_frames: int | None) -> str:
    """Label frames until the queue is finished or ``max_frames`` are labeled."""
    while True:
        frame = queue.get(timeout=0.25)
        if frame is None:
            if queue.finished:
                return queue.reason or "end_of_stream"
            continue
        loop.dropped = queue.dropped
        loop.frame(frame, queue.dropped)
        if max_frames is not None and loop.result.frames_labeled >= max_frames:
            return "frames"
