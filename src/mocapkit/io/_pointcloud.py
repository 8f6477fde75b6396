"""Raw point clouds as text: one frame per line of x y z triplets, in varying number,
padded with empty or NaN cells (the format of the seed's ``8Board1.txt``), or CSV."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError
from mocapkit.io._atomic import atomic_path
from mocapkit.trial import MAX_COORDINATE, PointCloudSequence

MAX_POINTS_PER_FRAME = 10_000  # beyond this a line is an absurd frame, not a capture


def read_pointcloud(
    path: str | Path, rate: float = 100.0, units: str = "mm"
) -> PointCloudSequence:
    """Read a point-cloud text file (``.txt`` tab/space separated, ``.csv`` commas).

    The text holds neither rate nor units, so they are arguments.
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError("no such file", path)
    sep = "," if path.suffix.lower() == ".csv" else None
    frames = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for k, line in enumerate(fh, start=1):
            if sep is None:
                cells = line.replace(",", " ").split()
            else:
                cells = [c.strip() for c in line.split(",")]
            cells = [c for c in cells if c != ""]
            if not cells:
                frames.append(np.empty((0, 3)))
                continue
            try:
                vals = np.array([float(c) for c in cells])
            except ValueError:
                if k == 1:  # a header row of names
                    continue
                raise InputFileError(f"line {k}: a cell is not a number", path) from None
            if vals.size % 3:
                raise InputFileError(f"line {k}: {vals.size} numbers are not x y z triplets", path)
            if vals.size // 3 > MAX_POINTS_PER_FRAME:
                raise InputFileError(
                    f"line {k}: absurd frame of {vals.size // 3} points "
                    f"(limit {MAX_POINTS_PER_FRAME})",
                    path,
                )
            pts = vals.reshape(-1, 3)
            if np.isinf(pts).any():
                raise InputFileError(f"line {k}: infinite coordinate", path)
            if (np.abs(pts) > MAX_COORDINATE).any():
                raise InputFileError(
                    f"line {k}: absurd coordinate (beyond {MAX_COORDINATE:g})", path
                )
            frames.append(pts)
    if not any(len(f) for f in frames):
        raise InputFileError("the file holds no points", path)
    seq = PointCloudSequence.from_frames(frames, rate=rate, units=units)
    seq.source = {"path": str(path.absolute()), "format": "pointcloud"}
    return seq


def write_pointcloud(seq: PointCloudSequence, path: str | Path) -> None:
    """Write one frame per line; tab-separated for ``.txt``, commas for ``.csv``."""
    path = Path(path)
    sep = "," if path.suffix.lower() == ".csv" else "\t"
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            for pts in seq:
                fh.write(sep.join(repr(float(v)) for v in pts.reshape(-1).tolist()) + "\n")
