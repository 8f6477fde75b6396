"""Reading and writing motion capture files, chosen by suffix.

===========  ==========================================
``.c3d``     C3D, through ezc3d; lossless rewrite
``.trc``     Motion Analysis / OpenSim TRC
``.txt``     point cloud, one frame per line (tabs or spaces)
``.csv``     point cloud, one frame per line (commas)
===========  ==========================================
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.io._atomic import atomic_path, check_not_input, check_output_path
from mocapkit.io._c3d import read_c3d, read_c3d_parameters, write_c3d
from mocapkit.io._pointcloud import read_pointcloud, write_pointcloud
from mocapkit.io._trc import read_trc, write_trc
from mocapkit.trial import MAX_COORDINATE, PointCloudSequence, Trial

__all__ = [
    "POINTCLOUD_SUFFIXES",
    "atomic_path",
    "check_output_path",
    "read",
    "read_c3d",
    "read_c3d_parameters",
    "read_frames",
    "read_pointcloud",
    "read_trc",
    "require_rate",
    "write",
    "write_c3d",
    "write_pointcloud",
    "write_trc",
]

POINTCLOUD_SUFFIXES = (".txt", ".csv")


def _suffix(path: Path) -> str:
    return path.suffix.lower()


def read(path: str | os.PathLike, *, rate: float | None = 100.0, units: str = "mm") -> Trial:
    """Read any supported file as a :class:`~mocapkit.Trial`.

    A point-cloud text file becomes a trial of unlabeled channels; ``rate`` and ``units``
    apply to it alone, since the text stores neither (``rate=None`` refuses such a file:
    what the command line does without ``--rate``).
    """
    path = Path(path)
    rate = require_rate(path, rate)
    try:
        trial = _read(path, rate, units)
    except InputFileError:
        raise
    except MocapkitError as exc:  # a check of the data model: say which file broke it
        raise InputFileError(exc.reason, path) from None
    except OSError as exc:
        raise InputFileError(f"cannot read ({exc.strerror or exc})", path) from None
    if trial.n_markers == 0:
        raise InputFileError("holds no marker points", path)
    return trial


def _read(path: Path, rate: float, units: str) -> Trial:
    suffix = _suffix(path)
    if path.is_dir():
        raise InputFileError("is a folder, not a file", path)
    if suffix == ".c3d":
        return read_c3d(path)
    if suffix == ".trc":
        return read_trc(path)
    if suffix in POINTCLOUD_SUFFIXES:
        return read_pointcloud(path, rate=rate, units=units).to_trial()
    raise InputFileError(f"unknown file type {path.suffix!r} (use .c3d, .trc, .txt or .csv)", path)


def require_rate(path: str | os.PathLike, rate: float | None) -> float:
    """The frame rate to read ``path`` with: a point-cloud text stores none, so one must
    be given (tracking at a guessed rate loses markers); other files carry theirs.

    Raises
    ------
    InputFileError
        A point-cloud text without ``rate``.
    """
    if rate is None:
        if _suffix(Path(path)) in POINTCLOUD_SUFFIXES:
            raise InputFileError(
                "a point-cloud text holds no frame rate: give it with --rate HZ", path
            )
        return 100.0  # unused: the file has its own
    return float(rate)


def read_frames(
    path: str | os.PathLike, *, rate: float | None = 100.0, units: str = "mm"
) -> PointCloudSequence:
    """Read any supported file as unlabeled points per frame (``rate`` as in :func:`read`)."""
    path = Path(path)
    rate = require_rate(path, rate)
    if _suffix(path) in POINTCLOUD_SUFFIXES:
        return read_pointcloud(path, rate=rate, units=units)
    return PointCloudSequence.from_trial(read(path))


def _check_trial(trial: Trial, path: Path) -> None:
    """What no reader would take back is refused before writing: no frames, no markers,
    coordinates changed to infinity or beyond any position, labels that are not text."""
    pos = trial.positions
    if (
        not isinstance(pos, np.ndarray)
        or pos.ndim != 3
        or pos.shape[2] != 3
        or pos.dtype.kind != "f"
    ):
        raise MocapkitError("trial positions must be a float (frames, markers, 3) array", path)
    if trial.n_frames == 0 or trial.n_markers == 0:
        raise MocapkitError(
            f"nothing to write: {trial.n_frames} frames of {trial.n_markers} markers", path
        )
    if len(trial.labels) != trial.n_markers:
        raise MocapkitError(f"{len(trial.labels)} labels for {trial.n_markers} markers", path)
    absurd = np.abs(pos) > MAX_COORDINATE  # NaN compares False
    if absurd.any():
        f, m, _ = np.argwhere(absurd)[0]
        raise MocapkitError(
            f"{'infinite' if np.isinf(pos[f, m]).any() else 'absurd'} "
            f"coordinate at frame {f}, marker {m} ({trial.labels[m]!r})",
            path,
        )
    for k, label in enumerate(trial.labels, start=1):
        if not isinstance(label, str):
            raise MocapkitError(f"label {k} is not text", path)
        try:
            label.encode("utf-8")
        except UnicodeEncodeError:
            raise MocapkitError(f"label {k} ({label!r}) is not valid text", path) from None


def write(data: Trial | PointCloudSequence, path: str | os.PathLike, *, nan: bool = False) -> None:
    """Write a trial (or point cloud) to a file chosen by suffix, atomically.

    ``nan=True`` writes missing TRC cells as ``NaN`` instead of blank.
    """
    path = Path(path)
    suffix = _suffix(path)
    if not isinstance(data, Trial | PointCloudSequence):
        raise MocapkitError(
            f"can only write a Trial or a PointCloudSequence, not {type(data).__name__}", path
        )
    check_not_input(path, data.source)
    check_output_path(path)
    if suffix in POINTCLOUD_SUFFIXES:
        seq = data if isinstance(data, PointCloudSequence) else PointCloudSequence.from_trial(data)
        return write_pointcloud(seq, path)
    trial = data.to_trial() if isinstance(data, PointCloudSequence) else data
    _check_trial(trial, path)
    if suffix == ".c3d":
        return write_c3d(trial, path)
    if suffix == ".trc":
        return write_trc(trial, path, nan=nan)
    raise MocapkitError(
        f"unknown output type {path.suffix!r} (use .c3d, .trc, .txt or .csv)", path
    )
