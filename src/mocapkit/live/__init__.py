"""Live labeling: frames from a running capture system labeled as they arrive.

A :class:`Source` (``qtm://`` through Qualisys' ``qtm-rt`` client, ``natnet://`` for
OptiTrack Motive, ``file://`` paced at its rate; :func:`open_source` picks one from a
URL) puts frames into a bounded :class:`FrameQueue` that drops the oldest when the
labeler falls behind; :func:`run_live` labels each with :class:`mocapkit.track.Labeler`
(the same labels as ``label(..., backward=False, repair=False, fragments=False)`` of the
same frames), measures the latency from packet received to labeled frame ready (a frame
the labeler is late with goes out labeled by the source's trajectory ids:
:class:`Interim`), publishes each frame to websocket clients (:class:`Publisher`) and
records the stream (:meth:`LiveResult.to_trial`). :class:`ReplayServer` (``mocapkit
replay``) serves a recorded capture over QTM's real-time protocol, and
:class:`NatNetReplayServer` over NatNet, to test without a system.
"""

from mocapkit.live._interim import DEFAULT_INTERIM, Interim
from mocapkit.live._lsl import LslOutlet, LslSource
from mocapkit.live._natnet import NatNetSource
from mocapkit.live._natreplay import NatNetReplayServer
from mocapkit.live._publish import Publisher, frame_message
from mocapkit.live._qtm import QtmSource
from mocapkit.live._queue import (
    DEFAULT_QUEUE,
    DEFAULT_QUEUE_SECONDS,
    Frame,
    FrameQueue,
    LatencyStats,
    LiveError,
)
from mocapkit.live._replay import ReplayServer
from mocapkit.live._session import LiveResult, run_live
from mocapkit.live._source import FileSource, Source, SourceInfo, open_source

__all__ = [
    "DEFAULT_INTERIM",
    "DEFAULT_QUEUE",
    "DEFAULT_QUEUE_SECONDS",
    "FileSource",
    "Frame",
    "FrameQueue",
    "Interim",
    "LatencyStats",
    "LiveError",
    "LiveResult",
    "LslOutlet",
    "LslSource",
    "NatNetReplayServer",
    "NatNetSource",
    "Publisher",
    "QtmSource",
    "ReplayServer",
    "Source",
    "SourceInfo",
    "frame_message",
    "open_source",
    "run_live",
]
