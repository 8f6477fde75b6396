"""C3D through ezc3d. Writing starts from the original file, so analog channels, events,
force plates and every parameter mocapkit did not change are kept."""

from __future__ import annotations

import json
from pathlib import Path

import ezc3d
import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.io._atomic import atomic_path
from mocapkit.io._sidecar import apply_filled_runs, filled_runs
from mocapkit.trial import Trial

_CHUNK = 255  # a C3D string parameter holds at most 255 characters per entry
_MAX_LABELS = 255  # per LABELS/LABELSn parameter
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _load(path: Path) -> ezc3d.c3d:
    if not path.exists():
        raise InputFileError("no such file", path)
    if path.stat().st_size < 512:
        raise InputFileError("not a C3D file (shorter than one 512-byte block)", path)
    try:
        return ezc3d.c3d(str(path), extract_forceplat_data=False)
    except Exception as exc:  # ezc3d raises bare OSError/RuntimeError with C++ text
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(f"cannot read C3D ({reason})", path) from None


def _header_frames(path: Path) -> int | None:
    """Frame count from the raw 512-byte header (words 4 and 5, 1-based, little-endian).

    ezc3d rewrites its header copy to the frames it managed to read, so a truncated file
    can only be told by the header on disk. ``None`` when the header cannot say (counts past
    65535 live in parameters instead)."""
    with open(path, "rb") as fh:
        head = fh.read(10)
    first, last = int.from_bytes(head[6:8], "little"), int.from_bytes(head[8:10], "little")
    if last >= 65535 or last < first:
        return None
    return last - first + 1


def _check_complete(c: ezc3d.c3d, path: Path) -> None:
    """ezc3d reads a truncated file without complaint, so compare the frames it read with
    the frames the header on disk promises. Some writers (NDI Optotrak) leave a wrong
    header frame count on complete files; those end exactly on a frame boundary, while a
    cut file ends inside a frame."""
    expected = _header_frames(path)
    pts, ana = c["data"]["points"], c["data"]["analogs"]
    got = pts.shape[2]
    if expected is None or got >= expected:
        return
    point = c["parameters"].get("POINT", {})
    start = int(_param(point, "DATA_START", [2])[0])
    word = 4 if _param(point, "SCALE", [-1.0])[0] < 0 else 2
    per_frame = (pts.shape[1] * 4 + ana.shape[1] * (ana.shape[2] // max(got, 1))) * word
    data_bytes = path.stat().st_size - (start - 1) * 512
    if per_frame == 0 or data_bytes != got * per_frame:
        raise InputFileError(f"truncated C3D: {got} of the {expected} frames its header "
                             "promises", path)


def _param(group: dict, name: str, default=None):
    entry = group.get(name)
    if entry is None:
        return default
    value = entry.get("value")
    return default if value is None or len(value) == 0 else value


def _strings(group: dict, base: str, count: int) -> list[str]:
    """LABELS, LABELS2, LABELS3... joined, padded or cut to ``count`` entries."""
    out = list(_param(group, base, []))
    k = 2
    while len(out) < count and f"{base}{k}" in group:
        out += list(_param(group, f"{base}{k}", []))
        k += 1
    out = [str(s).strip() for s in out[:count]]
    return out + [""] * (count - len(out))


def read_c3d(path: str | Path, zeros_as_missing: bool = True) -> Trial:
    """Read the points of a C3D file.

    Labels keep their ``Subject:`` prefixes; units, rate, first frame and residuals come
    from the file. Samples with a negative residual are NaN, and so are samples at exactly
    (0, 0, 0) unless ``zeros_as_missing=False``; their count is logged.
    """
    path = Path(path)
    c = _load(path)
    _check_complete(c, path)
    params = c["parameters"]
    point = params.get("POINT", {})
    pts = c["data"]["points"]  # (4, M, F)
    n_markers, n_frames = pts.shape[1], pts.shape[2]
    if n_frames == 0:
        raise InputFileError("the file holds no frames", path)
    positions = np.ascontiguousarray(np.transpose(pts[:3], (2, 1, 0)), dtype=np.float64)
    residuals = np.ascontiguousarray(c["data"]["meta_points"]["residuals"][0].T)
    positions[residuals < 0] = np.nan
    # Some writers (QTM, Vicon Workstation, Plug-in-Gait) store a missing sample as exactly
    # (0, 0, 0) with a valid residual; a real marker never sits exactly at the origin.
    zeros = (positions == 0).all(axis=2) & zeros_as_missing
    positions[zeros] = np.nan
    if np.isinf(positions).any():
        raise InputFileError("infinite coordinates in POINT data", path)
    labels = _strings(point, "LABELS", n_markers)
    units = _param(point, "UNITS", None)
    rate = float(c["header"]["points"]["frame_rate"] or _param(point, "RATE", [0])[0] or 0)
    if not rate > 0:
        raise InputFileError("POINT:RATE is missing or not positive", path)
    source = {"path": str(path.absolute()), "format": "c3d",
              "units_in_file": units is not None,
              "model_outputs": sorted({s.strip() for g in ("ANGLES", "FORCES", "MOMENTS",
                                                            "POWERS", "SCALARS")
                                       for s in _param(point, g, [])} & set(labels)),
              "n_analog_channels": int(c["data"]["analogs"].shape[1])}
    trial = Trial(positions, labels, rate=rate,
                  units=str(units[0]).strip() if units is not None else "mm",
                  first_frame=int(c["header"]["points"]["first_frame"]) + 1,
                  residuals=residuals, source=source)
    if zeros.any():
        trial.add_log("read", zeros_as_missing=int(zeros.sum()))
    mk = params.get("MOCAPKIT", {})
    if mk:
        first = _param(mk, "FIRST_FRAME", None)
        if first is not None:
            trial.first_frame = int(first[0])
        log_text = "".join(_param(mk, "LOG", []))
        filled_text = "".join(_param(mk, "FILLED", []))
        try:
            trial.log[:0] = json.loads(log_text) if log_text else []
            apply_filled_runs(trial, json.loads(filled_text) if filled_text else [])
        except ValueError:
            pass  # a damaged log loses provenance, not data
    return trial


def _chunks(text: str) -> list[str]:
    return [text[k : k + _CHUNK] for k in range(0, len(text), _CHUNK)] or [""]


def _set(c: ezc3d.c3d, group: str, name: str, value) -> None:
    groups = c["parameters"]
    if group in groups and name in groups[group]:
        groups[group][name]["value"] = value
    else:
        c.add_parameter(group, name, value)


def _set_strings(c: ezc3d.c3d, group: str, base: str, values: list[str]) -> None:
    values = [v if v else " " for v in values]  # ezc3d drops empty strings
    blocks = [values[k : k + _MAX_LABELS] for k in range(0, len(values), _MAX_LABELS)] or [[]]
    for k, block in enumerate(blocks):
        _set(c, group, base if k == 0 else f"{base}{k + 1}", block)
    k = len(blocks) + 1
    while f"{base}{k}" in c["parameters"][group]:
        c["parameters"][group][f"{base}{k}"]["value"] = []
        k += 1


def _base_file(trial: Trial) -> ezc3d.c3d | None:
    src = trial.source
    if src.get("format") != "c3d" or not src.get("path") or not Path(src["path"]).exists():
        return None
    c = ezc3d.c3d(src["path"], extract_forceplat_data=False)
    if c["data"]["points"].shape[2] != trial.n_frames:
        return None  # frames were cut: the analog data no longer lines up
    return c


def _trim_analog_lists(c: ezc3d.c3d) -> None:
    """Per-channel ANALOG lists longer than the channel count (padding some writers leave)
    are cut to it: ezc3d refuses to write them otherwise."""
    analog = c["parameters"].get("ANALOG", {})
    n = c["data"]["analogs"].shape[1]
    for name in ("LABELS", "DESCRIPTIONS", "SCALE", "OFFSET", "UNITS"):
        entry = analog.get(name)
        if entry is not None and len(entry["value"]) > n:
            entry["value"] = entry["value"][:n]


def write_c3d(trial: Trial, path: str | Path) -> None:
    """Write a trial as C3D, keeping everything of its source file it did not change."""
    path = Path(path)
    if np.nanmax(np.abs(trial.positions), initial=0.0) > _FLOAT32_MAX:
        raise MocapkitError("coordinates beyond the float32 range of C3D", path)
    base = _base_file(trial)
    c = base if base is not None else ezc3d.c3d()
    old_labels = None
    if base is not None:
        old_labels = _strings(c["parameters"]["POINT"], "LABELS", c["data"]["points"].shape[1])
    n_f, n_m = trial.n_frames, trial.n_markers
    missing = trial.missing
    points = np.ones((4, n_m, n_f))
    points[:3] = np.transpose(trial.positions, (2, 1, 0))
    points[:3, missing.T] = np.nan
    if trial.residuals is not None:
        residuals = trial.residuals.T.copy()
    else:
        residuals = np.zeros((n_m, n_f))
    observed = ~missing.T
    residuals[~observed] = -1.0
    # an observed sample must not carry a "missing" residual; a filled one has none
    residuals[observed & ((residuals < 0) | trial.filled.T)] = 0.0
    same_layout = old_labels == trial.labels
    if same_layout:
        masks = c["data"]["meta_points"]["camera_masks"]
        descriptions = _strings(c["parameters"]["POINT"], "DESCRIPTIONS", n_m)
    else:
        masks = np.zeros((7, n_m, n_f), dtype=bool)
        old = dict(zip(old_labels or [], _strings(c["parameters"]["POINT"], "DESCRIPTIONS",
                                                   len(old_labels or [])), strict=True))
        descriptions = [old.get(s, "") for s in trial.labels]
    _set_strings(c, "POINT", "LABELS", trial.labels)
    _set_strings(c, "POINT", "DESCRIPTIONS", descriptions)
    _set(c, "POINT", "UNITS", [trial.units or "mm"])
    _set(c, "POINT", "RATE", [float(trial.rate)])
    c["data"]["points"] = points
    c["data"]["meta_points"] = {"residuals": residuals[None], "camera_masks": masks}
    # The C3D header counts frames from 1; a trial starting at frame 0 keeps its number in
    # MOCAPKIT:FIRST_FRAME.
    c["header"]["points"]["first_frame"] = max(trial.first_frame - 1, 0)
    _set(c, "MOCAPKIT", "FIRST_FRAME", [int(trial.first_frame)])
    _trim_analog_lists(c)
    _set(c, "MOCAPKIT", "LOG", _chunks(json.dumps(trial.log, separators=(",", ":"))))
    _set(c, "MOCAPKIT", "FILLED", _chunks(json.dumps(filled_runs(trial.filled),
                                                     separators=(",", ":"))))
    with atomic_path(path) as tmp:
        try:
            c.write(str(tmp))
        except Exception as exc:
            raise MocapkitError(f"cannot write C3D ({exc})", path) from None
