"""C3D through ezc3d. Writing starts from the original file, so analog channels, events,
force plates and every parameter mocapkit did not change are kept."""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path

import ezc3d
import numpy as np

from mocapkit.errors import InputFileError, MocapkitError, MocapkitWarning
from mocapkit.io._atomic import atomic_path
from mocapkit.io._c3d_check import check_c3d, frame_bytes
from mocapkit.io._c3d_layout import (
    BLOCK,
    HEADER_MAX_FRAME,
    C3DLayoutError,
    Layout,
    data_end,
    ezc3d_frames,
    header_frames,
    is_long,
    parameter_frames,
    readable_long_copy,
)
from mocapkit.io._sidecar import (
    apply_provenance,
    filled_runs,
    parse_json,
    runs_mask,
    sigma_runs,
    warn_damaged,
)
from mocapkit.trial import MAX_FRAME_NUMBER, Trial

_CHUNK = 255  # a C3D string parameter holds at most 255 characters per entry
_MAX_LABELS = 255  # per LABELS/LABELSn parameter
_MAX_PARAM_BYTES = 30_000  # ezc3d links parameters by 16-bit offsets: one must stay smaller
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _load(path: Path) -> ezc3d.c3d:
    if not path.exists():
        raise InputFileError("no such file", path)
    if path.stat().st_size < 512:
        raise InputFileError("not a C3D file (shorter than one 512-byte block)", path)
    lay = check_c3d(path)  # what would crash ezc3d, or be read as wrong data, is refused here
    frames = _long_frames(lay, path) if is_long(lay) else None
    try:
        if frames is None:
            return ezc3d.c3d(str(path), extract_forceplat_data=False)
        return _load_long(path, lay, frames)
    except InputFileError:
        raise
    except Exception as exc:  # ezc3d raises bare OSError/RuntimeError with C++ text
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(f"cannot read C3D ({reason})", path) from None


def _long_frames(lay: Layout, path: Path) -> int | None:
    """The frames of a file too long for its header to count: as many as its parameters
    state (TRIAL:ACTUAL_START/END_FIELD, POINT:LONG_FRAMES, a float POINT:FRAMES), or, where
    none does, as many whole frames as its data holds, less the zero padding that fills the
    last 512-byte block. Data that ends inside a frame short of the stated count is a
    truncated file; data that ends on a frame boundary short of it is read as it is, as for
    a header count (NDI Optotrak writes wrong counts on complete files). ``None`` where the
    header counts the frames (its last frame is not 65535) and the data do not hold the
    more the parameters state: the file is read by its header, as any other."""
    per_frame = frame_bytes(lay)
    at, end = (lay.data_start - 1) * BLOCK, data_end(lay)
    if per_frame == 0:
        raise InputFileError("cannot read C3D (malformed: no points and no analog data)", path)
    held = (end - at) // per_frame
    stated = parameter_frames(lay)
    counted = header_frames(lay)
    if stated is None or stated <= (counted or 0):
        return held - _padding_frames(path, at, end, held, per_frame)
    if held >= stated:
        return stated
    if counted is not None:
        return None
    if (end - at) % per_frame:
        raise InputFileError(
            f"truncated C3D: the data ends inside frame {held + 1} of the {stated} "
            "its parameters promise",
            path,
        )
    return held


def _padding_frames(path: Path, at: int, end: int, held: int, per_frame: int) -> int:
    """Whole frames at the end of the data (bytes ``at`` to ``end``) that are zero bytes
    within its last 512-byte block: the padding writers fill the block with (ezc3d before
    its ROTATION section), not frames. A real frame of zero bytes would have every marker
    at exactly (0, 0, 0), which readers take for missing."""
    if end % BLOCK or held == 0:
        return 0
    tail_at = max(at, end - (BLOCK - 1))
    with open(path, "rb") as fh:
        fh.seek(tail_at)
        tail = fh.read(end - tail_at)
    used = len(tail.rstrip(b"\0"))  # bytes up to the last one that is not zero
    first_free = tail_at + used - at  # where the zero bytes start, from the data's start
    keep = -(-first_free // per_frame)  # frames holding a byte before it
    return max(held - keep, 0)


def _load_long(path: Path, lay: Layout, frames: int) -> ezc3d.c3d:
    """A long file read by ezc3d, ``frames`` frames of it: directly where ezc3d reads that
    many, else from a temporary copy that it reads to the end (see
    :func:`~mocapkit.io._c3d_layout.readable_long_copy`), holding exactly those frames."""
    most = ezc3d_frames(lay)
    if most is None or most >= frames:
        c = ezc3d.c3d(str(path), extract_forceplat_data=False)
    else:
        c = _read_copy(path, lay, frames)
    got = c["data"]["points"].shape[2]
    if got < frames:  # never expected: ezc3d stopped short of what the file holds
        raise InputFileError(f"cannot read C3D (ezc3d read {got} of its {frames} frames)", path)
    _keep_frames(c, frames, lay)
    return c


def _read_copy(path: Path, lay: Layout, frames: int) -> ezc3d.c3d:
    with open(path, "rb") as fh:
        buf = fh.read((lay.data_start - 1) * BLOCK)
        try:
            head, data_start = readable_long_copy(buf, lay)
        except C3DLayoutError as exc:
            raise InputFileError(f"cannot read C3D ({exc})", path) from None
        fd, tmp = tempfile.mkstemp(suffix=".c3d")
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(head)
                fh.seek((lay.data_start - 1) * BLOCK)
                _copy_bytes(fh, out, frames * frame_bytes(lay))
            return ezc3d.c3d(tmp, extract_forceplat_data=False)
        finally:
            os.unlink(tmp)


def _copy_bytes(src, dst, size: int, chunk: int = 16 * 1024 * 1024) -> None:
    while size > 0:
        block = src.read(min(chunk, size))
        if not block:
            return
        dst.write(block)
        size -= len(block)


def _keep_frames(c: ezc3d.c3d, frames: int, lay: Layout) -> None:
    """Cut what ezc3d read to ``frames`` frames (it reads the padding after the last frame
    as frames) and give its header the file's first frame (a copy numbers from 1)."""
    data = c["data"]
    got = data["points"].shape[2]
    if got > frames:
        data["points"] = data["points"][:, :, :frames]
        meta = data["meta_points"]
        for key in ("residuals", "camera_masks"):
            if key in meta and meta[key].ndim == 3:
                meta[key] = meta[key][:, :, :frames]
        for key in ("analogs", "rotations"):
            if key in data and data[key].shape[-1] % got == 0:
                data[key] = data[key][..., : frames * (data[key].shape[-1] // got)]
    first = lay.first_frame - 1 if lay.first_frame else 0  # ezc3d's 0-based first frame
    c["header"]["points"]["first_frame"] = first
    c["header"]["points"]["last_frame"] = first + frames - 1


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
        raise InputFileError(
            f"truncated C3D: {got} of the {expected} frames its header promises", path
        )


def _param(group: dict, name: str, default=None):
    entry = group.get(name)
    if entry is None:
        return default
    value = entry.get("value")
    return default if value is None or len(value) == 0 else value


def _text(value) -> str:
    """A C3D string as text: bytes that are not UTF-8 (which ezc3d hands over as
    surrogate escapes) are read as Latin-1, the usual encoding of old C3D writers."""
    s = str(value)
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        s = s.encode("utf-8", "surrogateescape").decode("latin-1")
    return s


def _strings(group: dict, base: str, count: int | None = None) -> list[str]:
    """LABELS, LABELS2, LABELS3... joined, padded or cut to ``count`` entries (all of them
    when ``count`` is None)."""
    out = list(_param(group, base, []))
    k = 2
    while (count is None or len(out) < count) and f"{base}{k}" in group:
        out += list(_param(group, f"{base}{k}", []))
        k += 1
    if count is None:
        return [_text(s) for s in out]
    out = [_text(s).strip() for s in out[:count]]
    return out + [""] * (count - len(out))


def read_c3d_parameters(path: str | Path) -> dict:
    """The parameter groups of a C3D file as ezc3d gives them, read with the same checks
    as :func:`read_c3d` (a file that would crash ezc3d raises
    :class:`~mocapkit.errors.InputFileError`)."""
    return _load(Path(path))["parameters"]


def read_c3d(path: str | Path, zeros_as_missing: bool = True) -> Trial:
    """Read the points of a C3D file.

    Labels keep their ``Subject:`` prefixes; units, rate, first frame and residuals come
    from the file. Samples with a negative residual are NaN, and so are samples at exactly
    (0, 0, 0) unless ``zeros_as_missing=False`` or the file is mocapkit's and lists them
    in ``MOCAPKIT:ZEROS`` as observed; their count is logged. A file of more frames than
    the header's 16 bits count is read whole, as many frames as its parameters state or,
    where none does, as its data holds.
    """
    path = Path(path)
    c = _load(path)
    _check_complete(c, path)
    positions, residuals, zeros = _positions(c, path, zeros_as_missing)
    trial = _trial(c, positions, residuals, path)
    mk = c["parameters"].get("MOCAPKIT", {})
    kept = _read_mocapkit(trial, mk, zeros, path) if mk else np.zeros_like(zeros)
    dropped = zeros & ~kept
    if dropped.any():
        trial.add_log("read", zeros_as_missing=int(dropped.sum()))
    return trial


def _positions(c: ezc3d.c3d, path: Path, zeros_as_missing: bool):
    pts = c["data"]["points"]  # (4, M, F)
    if pts.shape[2] == 0:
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
    return positions, residuals, zeros


def _trial(c: ezc3d.c3d, positions: np.ndarray, residuals: np.ndarray, path: Path) -> Trial:
    point = c["parameters"].get("POINT", {})
    raw = [str(s) for s in _param(point, "LABELS", [])]
    labels = _strings(point, "LABELS", positions.shape[1])
    if any(_text(s) != s for s in raw):
        warnings.warn(
            f"{path}: POINT:LABELS are not UTF-8; read as Latin-1", MocapkitWarning, stacklevel=3
        )
    units = _param(point, "UNITS", None)
    rate = float(c["header"]["points"]["frame_rate"] or _param(point, "RATE", [0])[0] or 0)
    if not rate > 0:
        raise InputFileError("POINT:RATE is missing or not positive", path)
    source = {
        "path": str(path.absolute()),
        "format": "c3d",
        "units_in_file": units is not None,
        "model_outputs": sorted(
            {
                _text(s).strip()
                for g in ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS")
                for s in _param(point, g, [])
            }
            & set(labels)
        ),
        "n_analog_channels": int(c["data"]["analogs"].shape[1]),
    }
    return Trial(
        positions,
        labels,
        rate=rate,
        units=_text(units[0]).strip() if units is not None else "mm",
        first_frame=int(c["header"]["points"]["first_frame"]) + 1,
        residuals=residuals,
        source=source,
    )


def _first_frame(value) -> int | None:
    """MOCAPKIT:FIRST_FRAME as an integer, or None when it is no sensible frame number."""
    try:
        first = float(np.asarray(value).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        return None
    if not np.isfinite(first) or first != int(first) or abs(first) > MAX_FRAME_NUMBER:
        return None
    return int(first)


def _json_param(mk: dict, name: str, path: Path, problems: list[str]):
    text = "".join(_strings(mk, name))
    if not text:
        return None
    try:
        return parse_json(text)
    except ValueError as exc:
        problems.append(f"MOCAPKIT:{name} is not JSON ({exc})")
        return None


def _read_mocapkit(trial: Trial, mk: dict, zeros: np.ndarray, path: Path) -> np.ndarray:
    """mocapkit's own parameters: the first frame number, the processing log, the filled
    mask and the samples really at (0, 0, 0) (returned as a mask, restored in ``trial``).
    Damage there is warned about, and the data kept."""
    problems: list[str] = []
    if "FIRST_FRAME" in mk:
        first = _first_frame(_param(mk, "FIRST_FRAME", [None]))
        if first is None:
            problems.append("MOCAPKIT:FIRST_FRAME is not a frame number")
        else:
            trial.first_frame = first
    log = _json_param(mk, "LOG", path, problems)
    filled = _json_param(mk, "FILLED", path, problems)
    origin = _json_param(mk, "ZEROS", path, problems)
    sigma = _json_param(mk, "SIGMA", path, problems)
    keep = np.zeros_like(zeros)
    if origin is not None:
        keep, bad = runs_mask(origin, zeros.shape)
        keep &= zeros  # only samples read at exactly (0, 0, 0) come back
        trial.positions[keep] = 0.0
        if bad:
            problems.append("MOCAPKIT:ZEROS is malformed")
    if problems:
        warn_damaged(str(path), "; ".join(problems))
    apply_provenance(trial, log, filled, str(path), sigma)
    return keep


def _chunks(text: str) -> list[str]:
    return [text[k : k + _CHUNK] for k in range(0, len(text), _CHUNK)] or [""]


def _set(c: ezc3d.c3d, group: str, name: str, value) -> None:
    groups = c["parameters"]
    if group in groups and name in groups[group]:
        groups[group][name]["value"] = value
    else:
        c.add_parameter(group, name, value)


def _set_strings(c: ezc3d.c3d, group: str, base: str, values: list[str]) -> None:
    """Strings over BASE, BASE2, BASE3...: at most 255 entries each (a C3D dimension is
    one byte) and small enough for ezc3d's 16-bit parameter offsets."""
    values = [v if v else " " for v in values]  # ezc3d drops empty strings
    width = max((len(v.encode("utf-8")) for v in values), default=1)
    size = max(1, min(_MAX_LABELS, _MAX_PARAM_BYTES // width))
    blocks = [values[k : k + size] for k in range(0, len(values), size)] or [[]]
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
    try:
        c = _load(Path(src["path"]))
    except Exception:  # the source changed since it was read: write without it
        return None
    if c["data"]["points"].shape[2] != trial.n_frames:
        return None  # frames were cut: the analog data no longer lines up
    _fix_text(c)
    return c


def _fix_text(c: ezc3d.c3d) -> None:
    """Text parameters that are not UTF-8 are rewritten as read (Latin-1): ezc3d cannot
    write the surrogate escapes it reads them as."""
    for group in c["parameters"].values():
        if not isinstance(group, dict):
            continue
        for entry in group.values():
            if isinstance(entry, dict) and entry.get("type") == -1:
                values = list(entry.get("value") or [])
                fixed = [_text(v) for v in values]
                if fixed != values:
                    entry["value"] = fixed


def _trim_analog_lists(c: ezc3d.c3d) -> None:
    """Per-channel ANALOG lists longer than the channel count (padding some writers leave)
    are cut to it: ezc3d refuses to write them otherwise."""
    analog = c["parameters"].get("ANALOG", {})
    n = c["data"]["analogs"].shape[1]
    for name in ("LABELS", "DESCRIPTIONS", "SCALE", "OFFSET", "UNITS"):
        entry = analog.get(name)
        if entry is not None and len(entry["value"]) > n:
            entry["value"] = entry["value"][:n]


def _check_writable(trial: Trial, path: Path) -> None:
    """What C3D cannot hold is refused before anything is written."""
    if np.nanmax(np.abs(trial.positions), initial=0.0) > _FLOAT32_MAX:
        raise MocapkitError("coordinates beyond the float32 range of C3D", path)
    for k, label in enumerate(trial.labels, start=1):
        size = len(label.encode("utf-8"))
        if size > _CHUNK:
            raise MocapkitError(
                f"label {k} is {size} bytes long; a C3D label holds at most {_CHUNK}", path
            )
    if len(trial.units.encode("utf-8")) > _CHUNK:
        raise MocapkitError(f"units {trial.units[:20]!r}... are too long for C3D", path)


def _points(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """(4, M, F) points and (M, F) residuals as ezc3d takes them."""
    missing = trial.missing
    points = np.ones((4, trial.n_markers, trial.n_frames))
    points[:3] = np.transpose(trial.positions, (2, 1, 0))
    points[:3, missing.T] = np.nan
    if trial.residuals is not None:
        residuals = trial.residuals.T.copy()
    else:
        residuals = np.zeros((trial.n_markers, trial.n_frames))
    observed = ~missing.T
    residuals[~observed] = -1.0
    # an observed sample must not carry a "missing" residual; a filled one has none
    residuals[observed & ((residuals < 0) | trial.filled.T)] = 0.0
    return points, residuals


def _set_point_parameters(c: ezc3d.c3d, trial: Trial, old_labels) -> np.ndarray:
    """Labels, descriptions, units and rate; returns the camera masks to write."""
    n_m, n_f = trial.n_markers, trial.n_frames
    if old_labels == trial.labels:
        masks = c["data"]["meta_points"]["camera_masks"]
        descriptions = _strings(c["parameters"]["POINT"], "DESCRIPTIONS", n_m)
    else:
        masks = np.zeros((7, n_m, n_f), dtype=bool)
        old = dict(
            zip(
                old_labels or [],
                _strings(c["parameters"]["POINT"], "DESCRIPTIONS", len(old_labels or [])),
                strict=True,
            )
        )
        descriptions = [old.get(s, "") for s in trial.labels]
    _set_strings(c, "POINT", "LABELS", trial.labels)
    _set_strings(c, "POINT", "DESCRIPTIONS", [d[:_CHUNK] for d in descriptions])
    _set(c, "POINT", "UNITS", [trial.units or "mm"])
    _set(c, "POINT", "RATE", [float(trial.rate)])
    return masks


def _set_mocapkit(c: ezc3d.c3d, trial: Trial) -> None:
    """mocapkit's own group: the first frame number, the log, the filled samples and their
    stated sigma, the observed samples at exactly (0, 0, 0), which other readers take for
    missing, and the labeling templates (``source["mocapkit_template"]``, TOML text)."""
    # The C3D header counts frames from 1 in 16 bits; a trial starting at frame 0, or past
    # what the header holds, keeps its number in MOCAPKIT:FIRST_FRAME alone.
    first = trial.first_frame - 1
    fits = 0 <= first and first + trial.n_frames <= 65535
    c["header"]["points"]["first_frame"] = first if fits else 0
    _set(c, "MOCAPKIT", "FIRST_FRAME", [int(trial.first_frame)])
    zeros = (trial.positions == 0).all(axis=2)
    # SIGMA: the stated 1-sigma of filled samples (POINT:UNITS), [marker, start, float16
    # base64] runs; the point residuals keep their C3D meaning
    for name, obj in (
        ("LOG", trial.log),
        ("FILLED", filled_runs(trial.filled)),
        ("ZEROS", filled_runs(zeros)),
        ("SIGMA", sigma_runs(trial)),
    ):
        text = json.dumps(obj, separators=(",", ":"), default=str)
        _set_strings(c, "MOCAPKIT", name, _chunks(text))
    # the templates a labeled trial was labeled with (native TOML), for viewers
    template = trial.source.get("mocapkit_template")
    if isinstance(template, str) and template:
        _set_strings(c, "MOCAPKIT", "TEMPLATE", _chunks(template))


def _set_typed(c: ezc3d.c3d, group: str, name: str, kind: int, values: list) -> None:
    """A parameter of the given C3D type (2 integer, 4 float) whatever the source file
    stored: ezc3d's ``add_parameter`` makes every number a float."""
    groups = c["parameters"]
    if group not in groups:
        c.add_parameter(group, name, [0.0])  # creates the group
    old = groups[group].get(name) or {}
    groups[group][name] = {
        "type": kind,
        "description": old.get("description", ""),
        "is_locked": old.get("is_locked", False),
        "value": np.array(values, dtype=np.int64 if kind == 2 else np.float64),
    }


def _words(value: int) -> list[int]:
    """A 32-bit number as two 16-bit words, low word first, each as the signed value
    ezc3d writes with those bits."""
    return [w - 65536 if w > 32767 else w for w in (value & 0xFFFF, value >> 16)]


def _set_long(c: ezc3d.c3d, trial: Trial) -> None:
    """A trial of more than 65535 frames, more than the header's 16-bit frame numbers
    count: ezc3d writes a header last frame and a POINT:FRAMES of 65535. The true count
    goes in TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD (Vicon; two 16-bit words each, low
    word first; frames 1 to N as the header's first frame says) and POINT:LONG_FRAMES (a
    float, where it holds the count exactly). An empty ROTATION group is left out: with it
    ezc3d reads no more than 65535 frames, without it every frame to the end of the file.
    (A float POINT:FRAMES, which some readers take, is refused by ezc3d 1.7.)"""
    n = trial.n_frames
    if n <= HEADER_MAX_FRAME:
        return
    rotations = c["data"].get("rotations")
    if rotations is None or rotations.ndim < 3 or rotations.shape[2] == 0:
        for mapping, key in ((c["data"], "rotations"), (c["parameters"], "ROTATION")):
            if key in mapping:
                del mapping[key]  # ezc3d's mappings have no pop
    _set_typed(c, "TRIAL", "ACTUAL_START_FIELD", 2, _words(1))
    _set_typed(c, "TRIAL", "ACTUAL_END_FIELD", 2, _words(n))
    if n <= 2**24:  # float32 holds every integer up to 2**24
        _set_typed(c, "POINT", "LONG_FRAMES", 4, [float(n)])
    else:
        c["parameters"]["POINT"].pop("LONG_FRAMES", None)


def write_c3d(trial: Trial, path: str | Path) -> None:
    """Write a trial as C3D, keeping everything of its source file it did not change.

    Samples at exactly (0, 0, 0) stay observed: C3D readers take such samples for
    missing, so mocapkit lists them in ``MOCAPKIT:ZEROS`` and restores them on reading.
    A trial of more than 65535 frames states its length in parameters (:func:`_set_long`).
    """
    path = Path(path)
    _check_writable(trial, path)
    base = _base_file(trial)
    c = base if base is not None else ezc3d.c3d()
    old_labels = None
    if base is not None:
        old_labels = _strings(c["parameters"]["POINT"], "LABELS", c["data"]["points"].shape[1])
    points, residuals = _points(trial)
    masks = _set_point_parameters(c, trial, old_labels)
    c["data"]["points"] = points
    c["data"]["meta_points"] = {"residuals": residuals[None], "camera_masks": masks}
    _trim_analog_lists(c)
    _set_mocapkit(c, trial)
    _set_long(c, trial)
    with atomic_path(path) as tmp:
        try:
            c.write(str(tmp))
        except Exception as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise MocapkitError(f"cannot write C3D ({reason})", path) from None
