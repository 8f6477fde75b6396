"""Helpers of the live tests: what a replay server sends, and the batch labeling live
must equal."""

from __future__ import annotations

import numpy as np

from mocapkit.track import label
from mocapkit.trial import PointCloudSequence

PIG_GHOSTS = "btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF.c3d"  # 9 real unlabeled


def wire_sequence(server) -> PointCloudSequence:
    """The frames a replay server sends, as a client receives them (float32, mm)."""
    seq = server.seq
    pts = seq.points.astype(np.float32).astype(np.float64)
    return PointCloudSequence(
        pts, seq.offsets, rate=server.rate, units="mm", first_frame=seq.first_frame
    )


def forward_only(seq: PointCloudSequence, templates):
    """Batch labeling of the same frames, forward only: what the streaming labeler
    gives (no backward pass, no repairs that need later frames, no calibration)."""
    return label(seq, templates, backward=False, repair=False, fragments=False, adapt=False)
