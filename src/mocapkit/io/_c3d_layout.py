"""The byte layout of a C3D file, parsed in Python: the 512-byte header and the parameter
section, item by item, with the offset of every field.

ezc3d's C++ reader trusts the file: a dimension count of 0, a text type where a number is
expected or a parameter running past its block crash the process. :func:`parse_layout`
reads the same bytes defensively and raises :class:`C3DLayoutError` with a reason instead;
:mod:`mocapkit.io._c3d_check` decides from the layout whether ezc3d may see the file.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

BLOCK = 512
INTEL, DEC, MIPS = 84, 85, 86
TYPE_SIZES = {-1: 1, 1: 1, 2: 2, 4: 4}
MAX_DIMS = 7


class C3DLayoutError(ValueError):
    """The bytes are not a well-formed C3D file; the message says where."""


@dataclass
class Parameter:
    """One parameter: its type, dimensions and where its bytes are."""

    group: str
    name: str
    type: int
    dims: tuple[int, ...]
    start: int  # byte offset of the item (its name-length byte)
    type_at: int  # byte offset of the type byte; the dimension count follows
    data_at: int  # byte offset of the first value
    raw: bytes = b""

    @property
    def count(self) -> int:
        """Number of values (a scalar counts one)."""
        return math.prod(self.dims) if self.dims else 1

    def strings(self) -> list[str]:
        """Values of a text parameter, one per entry, stripped (latin-1 never fails)."""
        if self.type != -1:
            return []
        width = self.dims[0] if self.dims else 1
        text = self.raw.decode("latin-1")
        return (
            [text[k : k + width].strip() for k in range(0, len(text), width or 1)] if width else []
        )


@dataclass
class Layout:
    """Header fields and parameters of one C3D file."""

    size: int
    processor: int
    param_block: int
    n_param_blocks: int
    n_points: int
    analog_per_frame: int
    first_frame: int
    last_frame: int
    scale: float
    data_start: int
    analog_per_channel: int
    rate: float
    params: dict[str, dict[str, Parameter]] = field(default_factory=dict)
    groups: dict[int, str] = field(default_factory=dict)

    def get(self, group: str, name: str) -> Parameter | None:
        return self.params.get(group, {}).get(name)

    def number(self, group: str, name: str) -> float | None:
        """First value of a numeric parameter, or ``None`` when absent or not numeric."""
        p = self.get(group, name)
        if p is None or p.type == -1 or not p.raw:
            return None
        return self.values(p)[0]

    def values(self, p: Parameter) -> list[float]:
        size = TYPE_SIZES[p.type]
        n = len(p.raw) // size
        if p.type == 1:
            return [float(v) for v in struct.unpack(f"{n}b", p.raw[:n])]
        if p.type == 2:
            return [float(v) for v in struct.unpack(f"{self.endian}{n}h", p.raw[: 2 * n])]
        return [self.float32(p.raw[4 * k : 4 * k + 4]) for k in range(n)]

    @property
    def endian(self) -> str:
        return ">" if self.processor == MIPS else "<"

    def float32(self, b: bytes) -> float:
        return _float32(b, self.processor)


def _float32(b: bytes, processor: int) -> float:
    if processor == DEC:  # VAX F-float: words swapped, exponent bias 2 more than IEEE
        if b[1] == 0 and b[0] == 0 and b[3] == 0 and b[2] == 0:
            return 0.0
        return struct.unpack("<f", bytes((b[2], b[3], b[0], b[1])))[0] / 4.0
    return struct.unpack(">f" if processor == MIPS else "<f", b)[0]


def _processor(buf: bytes, param_at: int) -> int:
    if param_at + 4 > len(buf):
        raise C3DLayoutError("the parameter section starts past the end of the file")
    proc = buf[param_at + 3]
    if proc not in (INTEL, DEC, MIPS):
        raise C3DLayoutError(
            f"unknown processor type {proc} in the parameter section "
            "(expected 84 Intel, 85 DEC or 86 MIPS)"
        )
    return proc


def _header(buf: bytes) -> Layout:
    if len(buf) < BLOCK:
        raise C3DLayoutError("not a C3D file (shorter than one 512-byte block)")
    if buf[1] != 0x50:
        raise C3DLayoutError(f"not a C3D file (byte 2 is {buf[1]}, not 80)")
    param_block = buf[0]
    if param_block < 2:
        raise C3DLayoutError(f"the header puts the parameter section in block {param_block}")
    param_at = (param_block - 1) * BLOCK
    proc = _processor(buf, param_at)
    e = ">" if proc == MIPS else "<"
    words = struct.unpack(f"{e}10H", buf[2:22])  # words 2..11, unsigned
    n_points, analog, first, last, _gap = words[:5]
    return Layout(
        size=len(buf),
        processor=proc,
        param_block=param_block,
        n_param_blocks=buf[param_at + 2],
        n_points=n_points,
        analog_per_frame=analog,
        first_frame=first,
        last_frame=last,
        scale=_float32(buf[12:16], proc),
        data_start=words[7],
        analog_per_channel=words[8],
        rate=_float32(buf[20:24], proc),
    )


def _int8(buf: bytes, at: int) -> int:
    return struct.unpack_from("b", buf, at)[0]


def _item(buf: bytes, at: int, end: int, lay: Layout) -> tuple[int, int]:
    """Parse the item at ``at``; return (offset of the next item or 0, end of this item)."""
    nchar, gid = _int8(buf, at), _int8(buf, at + 1)
    nchar = abs(nchar)
    name_at = at + 2
    off_at = name_at + nchar
    if off_at + 2 > end:
        raise C3DLayoutError(f"parameter item at byte {at} runs past the parameter section")
    name = buf[name_at:off_at].decode("latin-1").strip().upper()
    step = struct.unpack_from(f"{lay.endian}h", buf, off_at)[0]
    nxt = off_at + step if step else 0
    if step < 0 or (step and nxt > end):
        raise C3DLayoutError(
            f"parameter item {name!r} points to byte {off_at + step}, "
            "outside the parameter section"
        )
    pos = off_at + 2
    if gid < 0:
        if pos + 1 > end:
            raise C3DLayoutError(f"group {name!r} runs past the parameter section")
        lay.groups[-gid] = name
        return nxt, pos + 1 + buf[pos]
    if gid == 0:
        raise C3DLayoutError(f"parameter {name!r} at byte {at} belongs to group 0")
    if pos + 2 > end:
        raise C3DLayoutError(f"parameter {name!r} runs past the parameter section")
    ptype, ndims = _int8(buf, pos), buf[pos + 1]
    if ptype not in TYPE_SIZES:
        raise C3DLayoutError(
            f"parameter {name!r} has unknown type {ptype} (expected -1, 1, 2 or 4)"
        )
    if ndims > MAX_DIMS:
        raise C3DLayoutError(f"parameter {name!r} claims {ndims} dimensions (at most {MAX_DIMS})")
    dims = tuple(buf[pos + 2 : pos + 2 + ndims])
    data_at = pos + 2 + ndims
    size = (math.prod(dims) if ndims else 1) * TYPE_SIZES[ptype]
    stop = data_at + size
    if stop + 1 > end or (nxt and stop > nxt):
        raise C3DLayoutError(
            f"parameter {name!r} claims {size} bytes of values "
            f"(dimensions {list(dims)}), more than its place in the file"
        )
    lay.params.setdefault(gid, {})[name] = Parameter(  # grouped by id until groups known
        "", name, ptype, dims, at, pos, data_at, bytes(buf[data_at:stop])
    )
    return nxt, stop + 1 + buf[stop]


def parse_layout(buf: bytes, size: int | None = None) -> Layout:
    """Parse the header and every parameter of a C3D file whose first bytes are ``buf``.

    ``buf`` must hold at least the parameter section; ``size`` is the whole file's size
    (``len(buf)`` when omitted).

    Raises
    ------
    C3DLayoutError
        Where the bytes break the format: the message names the field.
    """
    lay = _header(buf)
    start = (lay.param_block - 1) * BLOCK
    # The block count is often wrong (rewriters keep the original's); the items' own
    # offsets chain the section, so it ends where they say, within the bytes given.
    end = len(buf)
    at, seen = start + 4, 0
    while at and at + 2 <= end and buf[at] != 0:
        at, _ = _item(buf, at, end, lay)
        seen += 1
        if seen > 100_000:
            raise C3DLayoutError("the parameter section never ends")
    by_id, lay.params = lay.params, {}
    for gid, params in by_id.items():
        group = lay.groups.get(gid, f"#{gid}")
        for name, p in params.items():
            p.group = group
            lay.params.setdefault(group, {})[name] = p
    lay.size = len(buf) if size is None else size
    return lay
