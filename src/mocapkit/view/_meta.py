"""What the viewer and the report need of a file beyond its :class:`~mocapkit.Trial`: the
capture's up axis (C3D ``POINT:X_SCREEN``/``Y_SCREEN``) and any per-frame label confidence
or link template that mocapkit wrote into the ``MOCAPKIT`` parameter group."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.io import read_c3d_parameters
from mocapkit.trial import Trial

AXES = {"+x": (0, 1), "-x": (0, -1), "+y": (1, 1), "-y": (1, -1), "+z": (2, 1), "-z": (2, -1)}


@dataclass(frozen=True)
class UpAxis:
    """The world axis drawn upwards: ``axis`` 0/1/2 for X/Y/Z, ``sign`` +1 or -1, and where
    the choice came from (``"--up"``, ``"Y_SCREEN"``, ``"guessed"``)."""

    axis: int
    sign: int
    origin: str

    @property
    def name(self) -> str:
        return ("+" if self.sign > 0 else "-") + "XYZ"[self.axis]


def parse_axis(text: str) -> tuple[int, int]:
    """``"+Z"``, ``"-y"`` or ``"z"`` as ``(axis, sign)``."""
    key = str(text).strip().lower()
    key = key if key[:1] in "+-" else "+" + key
    if key not in AXES:
        raise MocapkitError(f"up axis must be one of x, y, z with an optional sign, got {text!r}")
    return AXES[key]


@dataclass(frozen=True)
class FileMeta:
    """Parameters read from a C3D file: screen axes and the ``MOCAPKIT`` group's entries
    (each as the list of values ezc3d gives)."""

    y_screen: str | None = None
    x_screen: str | None = None
    mocapkit: dict | None = None


def read_file_meta(path: str | Path | None) -> FileMeta:
    """The screen axes and ``MOCAPKIT`` group of a C3D file (nothing for other formats)."""
    if path is None or Path(path).suffix.lower() != ".c3d" or not Path(path).exists():
        return FileMeta()
    try:  # checked as the reader checks: a file that would crash ezc3d is refused
        params = read_c3d_parameters(path)
    except MocapkitError:  # the trial was read already: an unreadable header loses only axes
        return FileMeta()
    point = params.get("POINT", {})

    def first(name):
        value = point.get(name, {}).get("value")
        return str(value[0]).strip() if value is not None and len(value) else None

    mk = {
        k: list(v.get("value", []))
        for k, v in params.get("MOCAPKIT", {}).items()
        if isinstance(v, dict) and "value" in v
    }
    return FileMeta(y_screen=first("Y_SCREEN"), x_screen=first("X_SCREEN"), mocapkit=mk)


def guess_up(positions: np.ndarray) -> int:
    """The axis along which a frame's markers spread most, in the median frame: a standing
    or walking body is taller than it is wide. ``positions`` is ``(F, M, 3)``."""
    x = positions[:: max(1, len(positions) // 200)]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        extent = np.nanmax(x, axis=1) - np.nanmin(x, axis=1)  # (F', 3)
        spread = np.nanmedian(extent, axis=0)
    return int(np.nanargmax(spread)) if np.isfinite(spread).any() else 2


def up_axis(trial: Trial, meta: FileMeta, up: str | None = None) -> UpAxis:
    """The up axis: ``up`` if given, else the C3D's ``Y_SCREEN``, else a guess."""
    if up is not None:
        return UpAxis(*parse_axis(up), "--up")
    if meta.y_screen:
        try:
            return UpAxis(*parse_axis(meta.y_screen), "Y_SCREEN")
        except MocapkitError:
            pass
    return UpAxis(guess_up(trial.positions), 1, "guessed")


def frame_confidence(trial: Trial, meta: FileMeta) -> np.ndarray | None:
    """(F,) per-frame label confidence, 0-1, where the labeler stored one
    (``MOCAPKIT:CONFIDENCE``, numbers or JSON text), else None."""
    raw = (meta.mocapkit or {}).get("CONFIDENCE")
    if not raw:
        return None
    try:
        values = json.loads("".join(raw)) if isinstance(raw[0], str) else list(raw)
        conf = np.asarray(values, dtype=np.float64).reshape(-1)
    except (ValueError, TypeError):
        return None
    return conf if conf.size == trial.n_frames else None
