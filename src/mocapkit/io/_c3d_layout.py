"""The byte layout of a C3D file, parsed in Python: the 512-byte header and the parameter
section, item by item, with the offset of every field.

ezc3d's C++ reader trusts the file: a dimension count of 0, a text type where a number is
expected, a description length of 255 or a parameter running past its block crash the
process. :func:`parse_layout` reads the same bytes defensively, checks every field of every
item against the bytes the item holds (up to where its offset puts the next one) and
raises :class:`C3DLayoutError` with a reason instead;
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
MAX_DESCRIPTION = 127  # characters: ezc3d reads the length as a signed byte (255 crashes it)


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
    # (group id, negative for a group, and name as stored, up to a 0 byte: what ezc3d
    # looks up, case and spaces kept) -> number of values (0 for a group)
    stored: dict[tuple[int, str], int] = field(default_factory=dict)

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


def _shown(name: str) -> str:
    """A name for a message: one line, printable, at most 40 characters."""
    if name.isprintable() and name.isascii() and len(name) <= 40:
        return name
    shown = ascii(name)[1:-1]
    return shown if len(shown) <= 40 else shown[:37] + "..."


def _item(buf: bytes, at: int, end: int, lay: Layout) -> tuple[int, int]:
    """Parse the item at ``at``; return (offset of the next item or 0, end of this item).

    Every field ezc3d trusts is checked against the item's bytes: they end where its
    offset puts the next item (ezc3d refuses a file where they do not, and crashes where
    a length runs far past it), or at ``end`` for the last item (offset 0)."""
    nchar, gid = abs(_int8(buf, at)), _int8(buf, at + 1)
    name_at = at + 2
    off_at = name_at + nchar
    if off_at + 2 > end:
        kind = "group" if gid < 0 else "parameter"
        raise C3DLayoutError(
            f"the name of the {kind} at byte {at} ({nchar} characters) and its offset to "
            "the next item run past the parameter section"
        )
    raw_name = bytes(buf[name_at:off_at])
    name = raw_name.decode("latin-1").strip().upper()
    group = _shown(lay.groups.get(gid, f"#{gid}"))
    label = f"group {_shown(name)}" if gid < 0 else f"parameter {group}:{_shown(name)}"
    step = struct.unpack_from(f"{lay.endian}h", buf, off_at)[0]
    nxt = off_at + step if step else 0
    if step < 0 or nxt > end:
        raise C3DLayoutError(
            f"{label}: its offset to the next item ({step}, at byte {off_at}) points to "
            f"byte {off_at + step}, outside the parameter section"
        )
    limit = nxt or end  # this item's bytes end before it
    pos = off_at + 2
    if gid < 0:
        desc_at = pos
    else:
        if gid == 0:
            raise C3DLayoutError(f"{label} at byte {at} belongs to group 0")
        if pos + 2 > limit:
            raise C3DLayoutError(
                f"{label}: its type and dimension count (byte {pos}) lie past its item, "
                f"which ends at byte {limit}"
            )
        ptype, ndims = _int8(buf, pos), buf[pos + 1]
        if ptype not in TYPE_SIZES:
            raise C3DLayoutError(f"{label} has unknown type {ptype} (expected -1, 1, 2 or 4)")
        if ndims > MAX_DIMS:
            raise C3DLayoutError(f"{label} claims {ndims} dimensions (at most {MAX_DIMS})")
        data_at = pos + 2 + ndims
        if data_at > limit:
            raise C3DLayoutError(
                f"{label}: its {ndims} dimensions run past its item, which ends at byte {limit}"
            )
        dims = tuple(buf[pos + 2 : data_at])
        size = (math.prod(dims) if ndims else 1) * TYPE_SIZES[ptype]
        desc_at = data_at + size
        if desc_at > limit:
            raise C3DLayoutError(
                f"{label} claims {size} bytes of values (dimensions {list(dims)}), more than "
                f"its item holds ({limit - data_at} bytes from byte {data_at})"
            )
        p = Parameter("", name, ptype, dims, at, pos, data_at, bytes(buf[data_at:desc_at]))
        lay.params.setdefault(gid, {})[name] = p  # grouped by id until the groups are known
    if desc_at + 1 > limit:
        raise C3DLayoutError(
            f"{label}: its description length (byte {desc_at}) lies past its item, which "
            f"ends at byte {limit}"
        )
    ndesc = buf[desc_at]
    stop = desc_at + 1 + ndesc
    if ndesc > MAX_DESCRIPTION:
        raise C3DLayoutError(
            f"{label}: its description length (byte {desc_at}) is {ndesc}, "
            f"more than {MAX_DESCRIPTION} characters"
        )
    if stop > limit:
        raise C3DLayoutError(
            f"{label}: its description ({ndesc} bytes from byte {desc_at + 1}) runs past "
            f"its item, which ends at byte {limit}"
        )
    if nxt and stop != nxt:
        raise C3DLayoutError(
            f"{label} ends at byte {stop}, but its offset to the next item puts that at byte {nxt}"
        )
    if gid < 0:
        lay.groups[-gid] = name
    stored = raw_name.split(b"\0", 1)[0].decode("latin-1")
    lay.stored[gid, stored] = 0 if gid < 0 else p.count
    return nxt, stop


def _items(buf: bytes, lay: Layout, scratch: Layout):
    """(start, end, group id) of every item of the parameter section, in file order,
    parsed into ``scratch``. The chain ends at a name length of 0 or an offset of 0; one
    that runs off the bytes without either is refused (ezc3d would read on, past them)."""
    at, end, seen = (lay.param_block - 1) * BLOCK + 4, len(buf), 0
    while at:
        if at + 1 > end:
            raise C3DLayoutError(
                f"the parameter section runs to byte {at}, past the end of the "
                f"{'file' if end == lay.size else 'parameter section'}, without a last item"
            )
        if buf[at] == 0:
            return
        if at + 2 > end:
            raise C3DLayoutError(f"parameter item at byte {at} runs past the parameter section")
        nxt, stop = _item(buf, at, end, scratch)
        yield at, stop, _int8(buf, at + 1)
        at = nxt
        seen += 1
        if seen > 100_000:
            raise C3DLayoutError("the parameter section never ends")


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
    lay.size = len(buf) if size is None else size
    # The block count is often wrong (rewriters keep the original's, ezc3d ignores it);
    # the items' own offsets chain the section, so it ends where they say, within the
    # bytes given.
    for _ in _items(buf, lay, lay):
        pass
    by_id, lay.params = lay.params, {}
    for gid, params in by_id.items():
        group = lay.groups.get(gid, f"#{gid}")
        for name, p in params.items():
            p.group = group
            lay.params.setdefault(group, {})[name] = p
    _check_values(lay)
    return lay


# parameters whose first value ezc3d reads wherever they are present: one without any
# value (a dimension of 0) crashes it, as ANALOG:SCALE or OFFSET absent or without values
# do where ANALOG:USED counts channels (ezc3d 1.7.2); mocapkit's reader takes the first
# value of POINT:DATA_START
_FIRST_VALUE_READ = {
    "POINT": ("USED", "SCALE", "RATE", "FRAMES", "DATA_START"),
    "ANALOG": ("USED", "GEN_SCALE", "RATE"),
    "ROTATION": ("USED", "DATA_START", "RATIO"),
}
_PER_CHANNEL = ("SCALE", "OFFSET")


def _check_values(lay: Layout) -> None:
    for group, names in _FIRST_VALUE_READ.items():
        for name in names:
            p = lay.get(group, name)
            if p is not None and p.count == 0:
                raise C3DLayoutError(
                    f"parameter {group}:{name} holds no value (dimensions {list(p.dims)})"
                )
    channels = lay.number("ANALOG", "USED")
    if not channels:
        return
    analog = [-gid for gid, name in lay.stored if gid < 0 and name == "ANALOG"]
    for name in _PER_CHANNEL:
        if any(lay.stored.get((gid, name)) for gid in analog):
            continue
        p = lay.get("ANALOG", name)
        state = (
            "is missing"
            if p is None
            else f"holds no value (dimensions {list(p.dims)})"
            if p.count == 0
            else "is not stored under that exact name (ezc3d matches names exactly)"
        )
        raise C3DLayoutError(
            f"parameter ANALOG:{name} {state}, and ANALOG:USED counts {channels:g} channels"
        )


# -- trials longer than the header's 16-bit frame numbers -------------------------------------
#
# The header numbers its first and last frame in 16 bits, so a trial of more than 65,535
# frames stores its length in parameters: TRIAL:ACTUAL_START_FIELD and ACTUAL_END_FIELD
# (Vicon, two 16-bit words each, low word first), POINT:LONG_FRAMES (a float, C3Dserver and
# the ``c3d`` package) or POINT:FRAMES stored as a float. The header's last frame then reads
# 65535 (or the low 16 bits of the true one).

HEADER_MAX_FRAME = 65535


def header_frames(lay: Layout) -> int | None:
    """Frames the header's first and last frame numbers count, or ``None`` where they
    cannot say (a last frame of 65535, the most 16 bits hold, or before the first)."""
    if lay.last_frame >= HEADER_MAX_FRAME or lay.last_frame < lay.first_frame:
        return None
    return lay.last_frame - lay.first_frame + 1


def _whole(value: float | None) -> int | None:
    """A frame count as an integer, or ``None`` when the value is none."""
    if value is None or not math.isfinite(value) or value <= 0 or value != int(value):
        return None
    return int(value)


def _field(lay: Layout, name: str) -> int | None:
    """TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD: two 16-bit words, low word first."""
    p = lay.get("TRIAL", name)
    if p is None or p.type != 2 or len(p.raw) < 2:
        return None
    n = min(len(p.raw) // 2, 2)
    words = struct.unpack(f"{lay.endian}{n}H", p.raw[: 2 * n])
    return words[0] + (words[1] << 16 if n == 2 else 0)


def parameter_frames(lay: Layout) -> int | None:
    """The frame count the parameters state beyond the header, or ``None``.

    The largest of TRIAL:ACTUAL_END_FIELD - ACTUAL_START_FIELD + 1, POINT:LONG_FRAMES and a
    float POINT:FRAMES (an integer POINT:FRAMES says no more than the header does)."""
    found = []
    end = _field(lay, "ACTUAL_END_FIELD")
    if end is not None:
        start = _field(lay, "ACTUAL_START_FIELD")
        start = max(lay.first_frame, 1) if start is None else start
        if end >= start:
            found.append(end - start + 1)
    long_frames = lay.get("POINT", "LONG_FRAMES")
    if long_frames is not None and long_frames.type in (2, 4) and long_frames.raw:
        if long_frames.type == 4:
            found.append(_whole(lay.number("POINT", "LONG_FRAMES")))
        else:
            found.append(_whole(struct.unpack(f"{lay.endian}H", long_frames.raw[:2])[0]))
    frames = lay.get("POINT", "FRAMES")
    if frames is not None and frames.type == 4:
        found.append(_whole(lay.number("POINT", "FRAMES")))
    found = [n for n in found if n]
    return max(found) if found else None


def is_long(lay: Layout) -> bool:
    """Whether the header cannot count the frames: its last frame is 65535 or the
    parameters state more frames than 16 bits hold."""
    stated = parameter_frames(lay)
    return lay.last_frame >= HEADER_MAX_FRAME or (stated or 0) > HEADER_MAX_FRAME


def ezc3d_frames(lay: Layout) -> int | None:
    """The frames ezc3d reads of a file, at most (fewer where the data ends first):
    ``None`` where it reads every frame to the end of the file, 0 where it refuses the
    file (a float POINT:FRAMES).

    ezc3d counts the frames as POINT:FRAMES (an integer) or, when that is 0, as the header
    does; a count of 65535 in a file without a ROTATION group makes it read to the end."""
    frames = lay.get("POINT", "FRAMES")
    first, last = lay.first_frame, lay.last_frame
    count = last - first + 1 if first else last + 1
    if frames is not None:
        if frames.type not in (1, 2) or not frames.raw:
            return 0
        fmt = f"{lay.endian}H" if frames.type == 2 else "B"
        count = struct.unpack(fmt, frames.raw[: struct.calcsize(fmt)])[0] or count
    if count == HEADER_MAX_FRAME and "ROTATION" not in lay.params:
        return None
    return max(count, 0)


def data_end(lay: Layout) -> int:
    """Byte offset where the point and analog frames end: the file's end, or the block
    where ROTATION:DATA_START puts the rotation data that follows them (trusted in a file
    of at most 65535 blocks only: a 16-bit block number wraps in a larger one)."""
    end = lay.size
    p = lay.get("ROTATION", "DATA_START")
    if not lay.number("ROTATION", "USED") or p is None or p.type != 2 or len(p.raw) < 2:
        return end
    block = struct.unpack(f"{lay.endian}H", p.raw[:2])[0]
    if end > 0xFFFF * BLOCK or block <= lay.data_start or (block - 1) * BLOCK > end:
        return end
    return (block - 1) * BLOCK


def _chain(buf: bytes, lay: Layout) -> list[tuple[int, int, int]]:
    """(start, end, group id) of every item of the parameter section, in file order."""
    scratch = _header(buf)
    scratch.size = lay.size
    return list(_items(buf, lay, scratch))


def readable_long_copy(buf: bytes, lay: Layout) -> tuple[bytes, int]:
    """Header and parameter section of a copy of a long file that ezc3d reads to its end.

    ``buf`` holds the file up to its data at least. The copy's header counts frames 1 to
    65535, its POINT:FRAMES is the integer 65535 and its ROTATION group (which stops ezc3d
    at the header's count) is left out; everything else is kept. Returns the bytes, whole
    512-byte blocks, and the data's first block in the copy, where the frames to read go.

    Raises
    ------
    C3DLayoutError
        Where the file holds rotation data: the copy would lose it.
    """
    e = lay.endian
    rotation = next((gid for gid, name in lay.groups.items() if name == "ROTATION"), None)
    used = lay.number("ROTATION", "USED")
    if rotation is not None and used:
        raise C3DLayoutError(
            f"rotation data in a file of more than {HEADER_MAX_FRAME} frames, "
            "which ezc3d cannot read"
        )
    frames = lay.get("POINT", "FRAMES")
    start = lay.get("POINT", "DATA_START")
    items = []
    for at, stop, gid in _chain(buf, lay):
        if rotation is not None and abs(gid) == rotation:
            continue
        nchar = abs(_int8(buf, at))
        off_at = at + 2 + nchar
        head = bytearray(buf[at:off_at])
        if rotation is not None and abs(gid) > rotation:  # the ids stay consecutive
            head[1] = (gid + 1 if gid < 0 else gid - 1) & 0xFF
        rest = bytes(buf[off_at + 2 : stop])
        if frames is not None and at == frames.start:
            described = buf[frames.data_at + len(frames.raw) : stop]
            rest = bytes((2, 0)) + struct.pack(f"{e}H", HEADER_MAX_FRAME) + bytes(described)
        items.append((bytes(head), rest, at == (start.start if start else -1)))
    size = 4 + sum(len(h) + 2 + len(r) for h, r, _ in items) + 1  # a 0 byte ends the chain
    blocks = -(-size // BLOCK)
    data_start = lay.param_block + blocks
    section = bytearray(buf[(lay.param_block - 1) * BLOCK : (lay.param_block - 1) * BLOCK + 4])
    section[2] = blocks & 0xFF
    for head, rest, is_start in items:
        if is_start and start.type == 2 and not start.dims:
            value = struct.pack(f"{e}H", data_start & 0xFFFF)
            shift = start.data_at - start.type_at
            rest = rest[:shift] + value + rest[shift + 2 :]
        section += head + struct.pack(f"{e}h", 2 + len(rest)) + rest
    section += bytes(blocks * BLOCK - len(section))
    header = bytearray(buf[: (lay.param_block - 1) * BLOCK])
    struct.pack_into(f"{e}HH", header, 6, 1, HEADER_MAX_FRAME)
    struct.pack_into(f"{e}H", header, 16, data_start & 0xFFFF)
    return bytes(header + section), data_start
