"""The data model: labeled trajectories (:class:`Trial`) and raw point clouds
(:class:`PointCloudSequence`).

Arrays follow one convention everywhere: ``(n_frames, n_markers, 3)`` float64,
C-contiguous, NaN for a missing sample, in the units of the file.
"""

from __future__ import annotations

import copy as _copy
import datetime as _dt
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError

_UNLABELED = re.compile(r"^\s*$|^\*\d*$|^\d+$|^(unlabeled|unlabelled|unnamed)[\s_-]*\d*$", re.I)


def is_unlabeled(label: str) -> bool:
    """Whether a trajectory name marks an unlabeled trajectory.

    Capture software names them ``*12`` (Vicon, Cortex), leaves them blank, or numbers them
    (``0001`` in Qualisys exports).
    """
    return bool(_UNLABELED.match(label))


def split_subject(label: str) -> tuple[str, str]:
    """Split ``"Subject:Marker"`` into ``("Subject", "Marker")``; no prefix gives ``""``."""
    subject, sep, marker = label.rpartition(":")
    return (subject, marker) if sep else ("", label)


def log_entry(step: str, **params) -> dict:
    """One processing-log record: what was done, with which parameters, and when."""
    from mocapkit import __version__

    return {
        "step": step,
        "params": params,
        "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "mocapkit": __version__,
    }


MIN_RATE, MAX_RATE = 1e-3, 1e6  # Hz
MAX_FRAME_NUMBER = 2**31 - 1
MAX_COORDINATE = 1e12  # a million km in mm: anything larger is no position


def _float_array(values, what: str) -> np.ndarray:
    """A C-contiguous float64 array of real numbers, or :class:`MocapkitError`."""
    arr = np.asarray(values)
    if arr.dtype.kind == "c":
        raise MocapkitError(f"{what} must be real numbers, got a complex array")
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise MocapkitError(f"{what} must be numbers, got an array of {arr.dtype}") from None
    return np.ascontiguousarray(arr, dtype=np.float64)


def _check_rate(rate: float) -> float:
    try:
        rate = float(rate)
    except (TypeError, ValueError):
        raise MocapkitError(f"frame rate must be a number, got {rate!r}") from None
    # C3D stores the rate as float32; beyond these bounds it is no capture rate.
    if not np.isfinite(rate) or not MIN_RATE <= rate <= MAX_RATE:
        raise MocapkitError(
            f"frame rate must be between {MIN_RATE:g} and {MAX_RATE:g} Hz, got {rate:g}"
        )
    return rate


@dataclass(eq=False)
class Trial:
    """Labeled (or unlabeled) marker trajectories of one capture.

    Parameters
    ----------
    positions : (F, M, 3) array_like
        Marker coordinates, NaN where a marker is missing. Stored as C-contiguous float64.
    labels : sequence of str
        One name per marker, as in the file (subject prefixes kept).
    rate : float
        Frames per second.
    units : str
        Length unit as stored in the file (``"mm"``, ``"m"``...); never converted silently.
    first_frame : int
        Number of the first frame, as the file counts it (1 in most C3D files).
    residuals : (F, M) array_like, optional
        Reconstruction residuals; negative where a sample is missing.
    filled : (F, M) array_like of bool, optional
        True where a sample was filled by mocapkit rather than observed.
    log : list of dict
        Processing provenance; each step appends one :func:`log_entry`.
    source : dict
        What the reader knew of the file (path, format, header fields) so that writers can
        keep what mocapkit did not change.
    fill_sigma : (F, M) array_like, optional
        Stated 1-sigma uncertainty (isotropic, per coordinate, in ``units``) of each filled
        sample, NaN where none is stated (observed samples); None when no fill stated one.
    """

    positions: np.ndarray
    labels: list[str]
    rate: float = 100.0
    units: str = "mm"
    first_frame: int = 1
    residuals: np.ndarray | None = None
    filled: np.ndarray | None = None
    log: list[dict] = field(default_factory=list)
    source: dict = field(default_factory=dict)
    fill_sigma: np.ndarray | None = None

    def __post_init__(self):
        pos = _float_array(self.positions, "positions")
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise MocapkitError(
                f"positions must have shape (n_frames, n_markers, 3), got {pos.shape}"
            )
        absurd = np.abs(pos) > MAX_COORDINATE  # NaN compares False: missing is fine
        if absurd.any():
            f, m, _ = np.argwhere(absurd)[0]
            raise MocapkitError(
                f"{'infinite' if np.isinf(pos[f, m]).any() else 'absurd'} "
                f"coordinate at frame {f}, marker {m}"
            )
        self.positions = pos
        self.labels = [str(s) for s in self.labels]
        if len(self.labels) != pos.shape[1]:
            raise MocapkitError(f"{len(self.labels)} labels for {pos.shape[1]} markers")
        self.rate = _check_rate(self.rate)
        self.units = str(self.units).strip()
        try:
            first = float(self.first_frame)
        except (TypeError, ValueError):
            raise MocapkitError(
                f"first frame must be a number, got {self.first_frame!r}"
            ) from None
        if not np.isfinite(first) or abs(first) > MAX_FRAME_NUMBER:
            raise MocapkitError(f"first frame number {first:g} is absurd")
        self.first_frame = int(self.first_frame)
        shape2 = pos.shape[:2]
        if self.residuals is not None:
            self.residuals = _float_array(self.residuals, "residuals")
            if self.residuals.shape != shape2:
                raise MocapkitError(
                    f"residuals must have shape {shape2}, got {self.residuals.shape}"
                )
        if self.filled is None:
            self.filled = np.zeros(shape2, dtype=bool)
        else:
            self.filled = np.ascontiguousarray(_float_array(self.filled, "filled") != 0)
            if self.filled.shape != shape2:
                raise MocapkitError(f"filled must have shape {shape2}, got {self.filled.shape}")
        if self.fill_sigma is not None:
            self.fill_sigma = _float_array(self.fill_sigma, "fill_sigma")
            if self.fill_sigma.shape != shape2:
                raise MocapkitError(
                    f"fill_sigma must have shape {shape2}, got {self.fill_sigma.shape}"
                )

    # -- shape and time -------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return max(self.n_frames - 1, 0) / self.rate

    @property
    def times(self) -> np.ndarray:
        """(F,) time of each frame in seconds, 0 at the first frame."""
        return np.arange(self.n_frames) / self.rate

    @property
    def missing(self) -> np.ndarray:
        """(F, M) bool, True where a sample is missing."""
        return np.isnan(self.positions).any(axis=2)

    # -- labels ---------------------------------------------------------------------
    @property
    def unlabeled(self) -> np.ndarray:
        """(M,) bool, True for unlabeled trajectories (``*12``, blank or numeric names).

        Kept (read-only) until the labels change: callers index it once per column, which
        recomputed over every label would be quadratic (minutes on 20,000-point frames).
        """
        cache = self.__dict__.get("_unlabeled_cache")
        if cache is not None and cache[0] is self.labels and cache[1] == self.labels:
            return cache[2]
        flags = np.array([is_unlabeled(split_subject(s)[1]) for s in self.labels], dtype=bool)
        flags.setflags(write=False)
        self.__dict__["_unlabeled_cache"] = (self.labels, list(self.labels), flags)
        return flags

    @property
    def stripped_labels(self) -> list[str]:
        """Labels without their ``Subject:`` prefix."""
        return [split_subject(s)[1] for s in self.labels]

    @property
    def subjects(self) -> list[str]:
        """Subject prefixes in order of first appearance (``""`` for unprefixed labels)."""
        return list(dict.fromkeys(split_subject(s)[0] for s in self.labels))

    def index(self, label: str) -> int:
        """Column of a marker, by full or stripped label."""
        if label in self.labels:
            return self.labels.index(label)
        stripped = self.stripped_labels
        if stripped.count(label) == 1:
            return stripped.index(label)
        raise MocapkitError(
            f"no marker named {label!r}"
            if label not in stripped
            else f"marker name {label!r} is ambiguous: use Subject:{label}"
        )

    def marker(self, label: str) -> np.ndarray:
        """(F, 3) trajectory of one marker (a view)."""
        return self.positions[:, self.index(label)]

    # -- derived trials ---------------------------------------------------------------
    def copy(self) -> Trial:
        """A deep copy."""
        return _copy.deepcopy(self)

    def select(self, labels: Iterable[str]) -> Trial:
        """A new trial with only the given markers, in the given order."""
        cols = [self.index(s) for s in labels]
        out = self.copy()
        out.positions = np.ascontiguousarray(self.positions[:, cols])
        out.labels = [self.labels[c] for c in cols]
        out.residuals = None if self.residuals is None else self.residuals[:, cols].copy()
        out.filled = self.filled[:, cols].copy()
        if self.fill_sigma is not None:
            out.fill_sigma = self.fill_sigma[:, cols].copy()
        out.log.append(log_entry("select", labels=out.labels))
        return out

    def add_log(self, step: str, **params) -> None:
        """Append one step to the processing log."""
        self.log.append(log_entry(step, **params))

    def __repr__(self) -> str:
        return (
            f"Trial({self.n_frames} frames x {self.n_markers} markers, {self.rate:g} Hz, "
            f"{self.units!r})"
        )


@dataclass(eq=False)
class PointCloudSequence:
    """Unlabeled points of each frame, in varying number.

    Parameters
    ----------
    points : (N, 3) array_like
        The points of all frames, frame after frame.
    offsets : (F + 1,) array_like of int
        Frame ``f`` holds ``points[offsets[f]:offsets[f + 1]]``.
    rate, units, first_frame, log, source
        As in :class:`Trial`.
    """

    points: np.ndarray
    offsets: np.ndarray
    rate: float = 100.0
    units: str = "mm"
    first_frame: int = 1
    log: list[dict] = field(default_factory=list)
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        pts = _float_array(self.points, "points")
        if pts.size % 3:
            raise MocapkitError(f"points must be x y z triplets, got {pts.size} numbers")
        pts = pts.reshape(-1, 3)
        off = _float_array(self.offsets, "offsets")
        if (off != np.round(off)).any():
            raise MocapkitError("offsets must be integers")
        off = np.ascontiguousarray(off, dtype=np.int64).reshape(-1)
        if off.size < 1 or off[0] != 0 or off[-1] != len(pts) or (np.diff(off) < 0).any():
            raise MocapkitError("offsets must rise from 0 to the number of points")
        if not np.isfinite(pts).all():
            raise MocapkitError("point clouds hold only finite points; drop missing ones")
        self.points, self.offsets = pts, off
        self.rate = _check_rate(self.rate)

    @classmethod
    def from_frames(cls, frames: Sequence[np.ndarray], **kwargs) -> PointCloudSequence:
        """Build from a list of ``(n_f, 3)`` arrays; rows with NaN are dropped."""
        kept = [np.asarray(f, dtype=np.float64).reshape(-1, 3) for f in frames]
        kept = [f[np.isfinite(f).all(axis=1)] for f in kept]
        counts = np.array([len(f) for f in kept], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        points = np.concatenate(kept) if kept else np.empty((0, 3))
        return cls(points, offsets, **kwargs)

    @classmethod
    def from_trial(cls, trial: Trial, held: Sequence[int] = ()) -> PointCloudSequence:
        """Every observed sample of a trial, frame by frame, labels dropped.

        ``source["channel"]`` keeps, for each point, the trial column it came from;
        the columns ``held`` (a model's outputs: no camera saw them) are left out and
        listed in ``source["held"]``.
        """
        observed = ~trial.missing
        held = [int(c) for c in held]
        observed[:, held] = False
        counts = observed.sum(axis=1)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        points = trial.positions[observed]
        channel = np.nonzero(observed)[1]
        return cls(
            points,
            offsets,
            rate=trial.rate,
            units=trial.units,
            first_frame=trial.first_frame,
            log=list(trial.log),
            source={"channel": channel, "labels": list(trial.labels), "held": held},
        )

    @property
    def n_frames(self) -> int:
        return self.offsets.size - 1

    @property
    def counts(self) -> np.ndarray:
        """(F,) number of points in each frame."""
        return np.diff(self.offsets)

    def frame(self, f: int) -> np.ndarray:
        """(n_f, 3) points of frame ``f`` (a view)."""
        return self.points[self.offsets[f] : self.offsets[f + 1]]

    def __len__(self) -> int:
        return self.n_frames

    def __iter__(self):
        for f in range(self.n_frames):
            yield self.frame(f)

    def to_trial(self) -> Trial:
        """A trial whose channel ``k`` holds the ``k``-th point of every frame, unlabeled."""
        width = int(self.counts.max()) if self.n_frames else 0
        pos = np.full((self.n_frames, width, 3), np.nan)
        frame_of = np.repeat(np.arange(self.n_frames), self.counts)
        slot = np.arange(len(self.points)) - self.offsets[frame_of]
        pos[frame_of, slot] = self.points
        return Trial(
            pos,
            [f"*{k}" for k in range(width)],
            rate=self.rate,
            units=self.units,
            first_frame=self.first_frame,
            log=list(self.log),
            source={k: v for k, v in self.source.items() if k != "channel"},
        )

    def __repr__(self) -> str:
        return f"PointCloudSequence({self.n_frames} frames, {len(self.points)} points)"
