"""Checks a C3D file in Python before ezc3d's C++ reader sees it.

ezc3d crashes the process (a segmentation fault, not an exception) on a text parameter
without dimensions or on a text value where it reads a number, and reads some corrupt
files as good data (a NaN scale, a data start of 0, an analog rate of 0). These checks
refuse such files with a reason. They read only the header and the parameter section,
so they cost well under a millisecond per file whatever its size.
"""

from __future__ import annotations

import math
from pathlib import Path

from mocapkit.errors import InputFileError
from mocapkit.io._c3d_layout import BLOCK, C3DLayoutError, Layout, parse_layout

# parameters ezc3d reads as numbers: a text type there crashes it
_NUMERIC = {
    "POINT": ("USED", "FRAMES", "SCALE", "RATE", "DATA_START"),
    "ANALOG": ("USED", "GEN_SCALE", "RATE", "SCALE", "OFFSET", "BITS"),
    "FORCE_PLATFORM": ("USED", "TYPE", "ZERO", "CORNERS", "ORIGIN", "CHANNEL", "CAL_MATRIX"),
    "TRIAL": ("ACTUAL_START_FIELD", "ACTUAL_END_FIELD", "CAMERA_RATE"),
    "EVENT": ("USED", "TIMES"),
}
_TEXT = {
    "POINT": ("LABELS", "DESCRIPTIONS", "UNITS"),
    "ANALOG": ("LABELS", "DESCRIPTIONS", "UNITS"),
}
_MAX_PREFIX = 64 * 1024 * 1024  # bytes read for the parameter section, at most


def read_layout(path: Path) -> Layout:
    """Header and parameter section of a C3D file, read without its data."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(BLOCK)
        if len(head) < BLOCK:
            raise InputFileError("not a C3D file (shorter than one 512-byte block)", path)
        data_start = int.from_bytes(head[16:18], "little")
        want = max(head[0] + 255, data_start, head[0] + 1) * BLOCK
        fh.seek(0)
        buf = fh.read(min(size, want, _MAX_PREFIX))
    try:
        return parse_layout(buf, size)
    except C3DLayoutError as exc:
        raise InputFileError(f"cannot read C3D (malformed: {exc})", path) from None


def check_c3d(path: str | Path) -> Layout:
    """Refuse a C3D file that would crash ezc3d or be read as wrong data.

    Raises
    ------
    InputFileError
        Naming the file and the field at fault.
    """
    path = Path(path)
    lay = read_layout(path)
    for check in (_check_types, _check_header, _check_scale_rate, _check_analog, _check_size):
        reason = check(lay)
        if reason:
            raise InputFileError(f"cannot read C3D (malformed: {reason})", path)
    return lay


def _check_types(lay: Layout) -> str:
    for group, params in lay.params.items():
        for name, p in params.items():
            if p.type == -1 and not p.dims:
                return f"text parameter {group}:{name} has no dimensions"
    for group, names in _NUMERIC.items():
        for name in names:
            p = lay.get(group, name)
            if p is not None and p.type == -1:
                return f"{group}:{name} must be a number, the file stores text"
    for group, names in _TEXT.items():
        for name in names:
            p = lay.get(group, name)
            if p is not None and p.type != -1:
                return f"{group}:{name} must be text, the file stores numbers"
    return ""


def _check_header(lay: Layout) -> str:
    if lay.data_start <= lay.param_block:
        return (
            f"the header puts the data at block {lay.data_start}, not after the "
            f"parameters (block {lay.param_block})"
        )
    if (lay.data_start - 1) * BLOCK > lay.size:
        return f"the header puts the data at block {lay.data_start}, past the end of the file"
    start = lay.number("POINT", "DATA_START")
    # ezc3d writes POINT:DATA_START modulo 256 once the parameters pass 255 blocks
    if (
        start is not None
        and start > 0
        and int(start) not in (lay.data_start, lay.data_start % 256)
    ):
        return (
            f"the header puts the data at block {lay.data_start}, POINT:DATA_START at "
            f"block {int(start)}"
        )
    used = lay.number("POINT", "USED")
    if used is not None and int(used) % 65536 != lay.n_points:
        return f"the header counts {lay.n_points} points, POINT:USED {int(used)}"
    return ""


def _bad(value: float | None) -> bool:
    return value is not None and not math.isfinite(value)


def _check_scale_rate(lay: Layout) -> str:
    if not math.isfinite(lay.scale) or lay.scale == 0:
        return f"the header's point scale is {lay.scale:g}"
    scale = lay.number("POINT", "SCALE")
    if scale is not None and (not math.isfinite(scale) or scale == 0):
        return f"POINT:SCALE is {scale:g}"
    if scale is not None and (scale < 0) != (lay.scale < 0):
        return (
            f"the header's point scale ({lay.scale:g}) and POINT:SCALE ({scale:g}) "
            "disagree on float or integer data"
        )
    if not math.isfinite(lay.rate) or lay.rate < 0:
        return f"the header's frame rate is {lay.rate:g}"
    rate = lay.number("POINT", "RATE")
    if _bad(rate) or (rate is not None and rate < 0):
        return f"POINT:RATE is {rate:g}"
    return ""


def _check_analog(lay: Layout) -> str:
    used = lay.number("ANALOG", "USED")
    if not used or used <= 0:
        return ""
    used = int(used)
    rate = lay.number("ANALOG", "RATE")
    point_rate = lay.number("POINT", "RATE") or lay.rate
    if rate is None or not point_rate:
        return ""
    if not math.isfinite(rate) or rate <= 0:
        return f"ANALOG:RATE is {rate:g} with {used} analog channels"
    if (
        lay.analog_per_channel
        and abs(rate / point_rate - lay.analog_per_channel) > 0.01 * lay.analog_per_channel
    ):
        return (
            f"ANALOG:RATE {rate:g} Hz is not {lay.analog_per_channel} samples per "
            f"frame at {point_rate:g} Hz, as the header says"
        )
    return ""


def frame_bytes(lay: Layout) -> int:
    """Bytes of one frame of point and analog data."""
    word = 4 if lay.scale < 0 else 2
    return (4 * lay.n_points + lay.analog_per_frame) * word


def _check_size(lay: Layout) -> str:
    """A file must hold the frames its header promises; a file whose data ends exactly on
    a frame boundary is kept (NDI Optotrak writes a wrong frame count on complete files)."""
    if lay.last_frame >= 65535 or lay.last_frame < lay.first_frame:
        return ""
    frames = lay.last_frame - lay.first_frame + 1
    per_frame = frame_bytes(lay)
    data = lay.size - (lay.data_start - 1) * BLOCK
    if per_frame == 0 or data >= frames * per_frame:
        return ""
    if data % per_frame:
        return (
            f"truncated: the data ends inside frame {data // per_frame + 1} of the "
            f"{frames} its header promises"
        )
    return ""
