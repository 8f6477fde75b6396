"""C3D files whose parameter section is malformed where ezc3d trusts it: the pre-check
(mocapkit.io._c3d_layout.parse_layout) refuses them with one line naming the file and the
field, exit 2, before ezc3d's C++ reader sees them (it crashed the process with a
segmentation fault on a description length of 255, on a parameter it reads a value of
that holds none, and on an absent ANALOG:SCALE or OFFSET with analog channels).

Each case runs ``python -m mocapkit.cli info`` in a child process: a crash there is a signal, not a
failed assertion in this one. A seeded loop of single-byte mutations of the parameter
section checks the rest: every mutation the pre-check passes is read in a forked child,
which must not die of a signal."""

from __future__ import annotations

import os
import random
import resource
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mocapkit.io
from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.io._c3d_check import check_c3d
from mocapkit.io._c3d_layout import BLOCK, parse_layout
from mocapkit.trial import Trial

FP_TYPE1 = "ezc3d-testFiles/FP_Type1.c3d"  # 24 analog channels and force plates
PC_REAL = "btkdata/Input/C3DSamples/c3d.org/sample02/pc_real.c3d"


def _trial() -> Trial:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-500, 500, size=(20, 4, 3))
    return Trial(pos, [f"M{k}" for k in range(4)], rate=100.0)


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> bytes:
    """A small C3D written by mocapkit (through ezc3d): POINT, ANALOG, ROTATION groups."""
    path = tmp_path_factory.mktemp("c3d") / "base.c3d"
    mocapkit.io.write(_trial(), path)
    return path.read_bytes()


# -- byte surgery on one item ------------------------------------------------------------------
def _offset_at(buf: bytes, group: str, name: str) -> tuple[int, int]:
    """(byte offset of the item's offset-to-next field, its value)."""
    p = parse_layout(buf).get(group, name)
    return p.type_at - 2, struct.unpack_from("<h", buf, p.type_at - 2)[0]


def set_description_length(buf: bytes, group: str, name: str, n: int) -> bytes:
    p = parse_layout(buf).get(group, name)
    out = bytearray(buf)
    out[p.data_at + len(p.raw)] = n
    return bytes(out)


def set_offset(buf: bytes, group: str, name: str, value: int) -> bytes:
    at, _ = _offset_at(buf, group, name)
    out = bytearray(buf)
    struct.pack_into("<h", out, at, value)
    return bytes(out)


def set_byte(buf: bytes, at: int, value: int) -> bytes:
    out = bytearray(buf)
    out[at] = value & 0xFF
    return bytes(out)


def set_dims(buf: bytes, group: str, name: str, dims: tuple[int, ...]) -> bytes:
    """The parameter's values replaced by ``dims`` of zero values; the item keeps its length
    (its description takes up the rest), so the chain of offsets stays whole."""
    p = parse_layout(buf).get(group, name)
    at, step = _offset_at(buf, group, name)
    size = {-1: 1, 1: 1, 2: 2, 4: 4}[p.type]
    body = bytes((p.type & 0xFF, len(dims), *dims)) + bytes(size * int(np.prod(dims)))
    room = at + step - p.type_at - len(body) - 1
    assert 0 <= room <= 127
    out = bytearray(buf)
    out[p.type_at : at + step] = body + bytes((room,)) + b" " * room
    return bytes(out)


def rename(buf: bytes, group: str, name: str, new: str) -> bytes:
    p = parse_layout(buf).get(group, name)
    assert len(new) == len(name)
    out = bytearray(buf)
    out[p.start + 2 : p.start + 2 + len(new)] = new.encode()
    return bytes(out)


def _cli_info(path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("MOCAPKIT_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "mocapkit.cli", "info", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )


def assert_refused(path: Path, *words: str) -> str:
    r = _cli_info(path)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])  # a crash is -11 here
    assert "Traceback" not in r.stderr, r.stderr
    lines = [s for s in r.stderr.splitlines() if s.strip()]
    assert len(lines) == 1, lines
    assert str(path) in lines[0] or path.name in lines[0], lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# -- the cases, on a file mocapkit wrote -------------------------------------------------------
def _first_group_description_at(b: bytes) -> int:
    """Byte offset of the description length of the section's first item, the POINT group
    in a file ezc3d wrote."""
    at = (b[0] - 1) * BLOCK + 4
    assert b[at + 1] == 0xFF and b[at + 2 : at + 2 + b[at]] == b"POINT"
    return at + 2 + b[at] + 2


def _name_past_item(b: bytes) -> bytes:
    """POINT:SCALE's name length raised to 127: its offset field lands in other items."""
    p = parse_layout(b).get("POINT", "SCALE")
    return set_byte(b, p.start, 127)


def _name_past_section(b: bytes) -> bytes:
    """The last item's name length at 127 with the file cut just after its name."""
    p = parse_layout(b).get("EZC3D", "CONTACT")
    out = set_byte(b, p.start, 127)
    return out[: p.start + 60]


CASES = {
    # the colleague's crash: ezc3d reads 255 as -1 and allocates 0 bytes for the text
    "description-255": (
        lambda b: set_description_length(b, "POINT", "SCALE", 255),
        ("POINT:SCALE", "description length", "255"),
    ),
    "description-128": (
        lambda b: set_description_length(b, "POINT", "SCALE", 128),
        ("POINT:SCALE", "description length"),
    ),
    "description-past-item": (
        lambda b: set_description_length(b, "POINT", "SCALE", 40),
        ("POINT:SCALE", "description", "runs past its item"),
    ),
    "description-of-last-item-past-section": (
        lambda b: set_description_length(b, "EZC3D", "CONTACT", 120),
        ("EZC3D:CONTACT", "description"),
    ),
    "group-description-255": (
        lambda b: set_byte(b, _first_group_description_at(b), 255),
        ("group POINT", "description length", "255"),
    ),
    "dimension-count-200": (
        lambda b: set_byte(b, parse_layout(b).get("POINT", "SCALE").type_at + 1, 200),
        ("POINT:SCALE", "200 dimensions"),
    ),
    "dimension-count-overflows-item": (
        lambda b: set_byte(b, parse_layout(b).get("POINT", "SCALE").type_at + 1, 3),
        ("POINT:SCALE",),
    ),
    "dimension-overflows-item": (
        lambda b: set_byte(b, parse_layout(b).get("POINT", "LABELS").type_at + 3, 255),
        ("POINT:LABELS", "bytes of values", "[2, 255]"),
    ),
    "name-length-past-item": (_name_past_item, ("POINT:",)),
    "name-length-past-section": (
        _name_past_section,
        ("name of the parameter", "run past the parameter section"),
    ),
    "offset-negative": (
        lambda b: set_offset(b, "POINT", "SCALE", -2),
        ("POINT:SCALE", "offset to the next item (-2"),
    ),
    "offset-0x8000": (
        lambda b: set_offset(b, "POINT", "SCALE", -0x8000),
        ("POINT:SCALE", "outside the parameter section"),
    ),
    "offset-past-file": (
        lambda b: set_offset(b, "POINT", "SCALE", 0x7FFF)[:4096],
        ("POINT:SCALE", "outside the parameter section"),
    ),
    "offset-inside-item": (
        lambda b: set_offset(b, "POINT", "SCALE", 2),
        ("POINT:SCALE", "type and dimension count"),
    ),
    "offset-one-short": (
        lambda b: set_offset(b, "POINT", "SCALE", _offset_at(b, "POINT", "SCALE")[1] - 1),
        ("POINT:SCALE", "description length"),
    ),
    "offset-one-long": (
        lambda b: set_offset(b, "POINT", "SCALE", _offset_at(b, "POINT", "SCALE")[1] + 1),
        ("POINT:SCALE", "ends at byte"),
    ),
    "type-3": (
        lambda b: set_byte(b, parse_layout(b).get("POINT", "SCALE").type_at, 3),
        ("POINT:SCALE", "unknown type 3"),
    ),
    "point-rate-without-value": (
        lambda b: set_dims(b, "POINT", "RATE", (0,)),
        ("POINT:RATE", "holds no value"),
    ),
    "point-data-start-8x0": (
        lambda b: set_dims(b, "POINT", "DATA_START", (8, 0)),
        ("POINT:DATA_START", "holds no value", "[8, 0]"),
    ),
    "rotation-ratio-without-value": (
        lambda b: set_dims(b, "ROTATION", "RATIO", (0,)),
        ("ROTATION:RATIO", "holds no value"),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_parameter_section_refused(tmp_path, written, case):
    patch, words = CASES[case]
    path = tmp_path / f"{case}.c3d"
    path.write_bytes(patch(written))
    assert_refused(path, *words)


def test_the_reported_file_names_the_field(tmp_path, written):
    path = tmp_path / "scale_desc255.c3d"
    path.write_bytes(set_description_length(written, "POINT", "SCALE", 255))
    line = assert_refused(path)
    assert line == (
        f"mocapkit info: {path}: cannot read C3D (malformed: parameter POINT:SCALE: its "
        f"description length (byte {parse_layout(written).get('POINT', 'SCALE').data_at + 4}) "
        "is 255, more than 127 characters)"
    )


def test_untouched_file_still_reads(tmp_path, written):
    path = tmp_path / "good.c3d"
    path.write_bytes(written)
    r = _cli_info(path)
    assert r.returncode == 0, r.stderr
    assert mocapkit.io.read(path).n_frames == 20


# -- analog channels without the per-channel scale or offset (a real capture) ------------------
@pytest.mark.parametrize(
    "patch,words",
    [
        (lambda b: rename(b, "ANALOG", "SCALE", "XCALE"), ("ANALOG:SCALE is missing", "24")),
        (lambda b: rename(b, "ANALOG", "OFFSET", "OfFSET"), ("ANALOG:OFFSET", "exact name")),
        (lambda b: set_dims(b, "ANALOG", "GEN_SCALE", (0,)), ("ANALOG:GEN_SCALE", "no value")),
    ],
    ids=["scale-absent", "offset-other-case", "gen-scale-empty"],
)
def test_analog_parameters_ezc3d_indexes(data, tmp_path, patch, words):
    path = tmp_path / "fp.c3d"
    path.write_bytes(patch(data(FP_TYPE1).read_bytes()))
    assert_refused(path, *words)


# -- seeded single-byte mutations of the parameter section --------------------------------------
N_MUTATIONS = 150
SECONDS = 20  # per read in a child; a clean read of these files takes well under 1 s


def _read_in_child(path: Path) -> tuple[int | None, int | None]:
    """(exit status, signal) of ``mocapkit.io.read(path)`` in a forked child, capped in time
    and memory; 0 read, 2 refused, 3 another exception (a traceback for the user)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 3
        try:
            resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
            signal.alarm(SECONDS)
            os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
            mocapkit.io.read(path)
            code = 0
        except MocapkitError:
            code = 2
        except BaseException:  # noqa: BLE001 - what the user would see as a traceback
            code = 3
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return None, os.WTERMSIG(status)
    return os.WEXITSTATUS(status), None


def _mutations(buf: bytes, seed: str, n: int):
    lay = parse_layout(buf)
    start, end = (lay.param_block - 1) * BLOCK, (lay.data_start - 1) * BLOCK
    rng = random.Random(seed)
    for k in range(n):
        out = bytearray(buf)
        at = rng.randrange(start, end)
        out[at] = rng.choice((0, 1, 2, 0x7F, 0x80, 0xFF, rng.randrange(256), out[at] ^ 0x20))
        yield k, at, bytes(out)


@pytest.mark.parametrize("source", ["written", PC_REAL, FP_TYPE1])
def test_mutated_parameter_sections_never_crash(data, tmp_path, written, source):
    buf = written if source == "written" else data(source).read_bytes()
    bad = []
    for k, at, mutated in _mutations(buf, f"params:{source}", N_MUTATIONS):
        path = tmp_path / f"m{k}.c3d"
        path.write_bytes(mutated)
        try:
            check_c3d(path)
        except InputFileError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
            path.unlink()
            continue
        code, sig = _read_in_child(path)
        if sig is not None or code == 3:
            bad.append((k, at, mutated[at], f"signal {sig}" if sig else "traceback"))
        else:
            path.unlink()
    assert not bad, bad
