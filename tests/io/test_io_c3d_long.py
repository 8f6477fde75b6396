"""C3D trials longer than the header's 16-bit frame numbers (more than 65,535 frames).

The header's first and last frame are 16-bit words, so such a trial stores its length in
TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD (two 16-bit words each, low word first),
POINT:LONG_FRAMES or a float POINT:FRAMES. mocapkit once read 65,535 frames of them
silently, although the file held every frame.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from mocapkit.errors import InputFileError
from mocapkit.io import read, write
from mocapkit.io._c3d_check import frame_bytes, read_layout
from mocapkit.io._c3d_layout import BLOCK, parse_layout
from mocapkit.trial import Trial

ezc3d = pytest.importorskip("ezc3d", reason="ezc3d (mocapkit's C3D engine) is not installed")

N = 70_000  # more than the 65,535 frames a C3D header counts
LABELS = ["A", "B", "C"]


def _positions(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=500.0, size=(N, len(LABELS), 3)).astype(np.float32)
    return pos.astype(np.float64)  # what C3D (float32) holds exactly


@pytest.fixture(scope="module")
def long_trial() -> Trial:
    pos = _positions()
    pos[100:200, 1] = np.nan  # a gap early on
    pos[N - 300 : N - 10, 2] = np.nan  # and one past frame 65,535
    return Trial(pos, list(LABELS), rate=100.0, units="mm", first_frame=5)


@pytest.fixture(scope="module")
def long_file(tmp_path_factory, long_trial) -> Path:
    path = tmp_path_factory.mktemp("long") / "long.c3d"
    write(long_trial, path)
    return path


def _same_points(trial: Trial, expected: Trial) -> None:
    assert trial.n_frames == expected.n_frames
    assert trial.labels == expected.labels
    assert np.array_equal(trial.missing, expected.missing)
    assert np.array_equal(trial.positions, expected.positions, equal_nan=True)


def test_long_trial_roundtrip_keeps_every_frame(long_file, long_trial):
    back = read(long_file)
    _same_points(back, long_trial)
    assert back.first_frame == 5 and back.rate == 100.0


def test_long_file_states_its_length_in_parameters(long_file):
    lay = read_layout(long_file)
    assert (lay.first_frame, lay.last_frame) == (1, 65535)  # all the header holds

    def words(group, name):
        p = lay.get(group, name)
        assert p is not None and p.type == 2, f"{group}:{name} missing or not integer"
        return struct.unpack("<2H", p.raw)

    assert words("TRIAL", "ACTUAL_START_FIELD") == (1, 0)  # low word first
    assert words("TRIAL", "ACTUAL_END_FIELD") == (N & 0xFFFF, N >> 16)
    assert lay.number("POINT", "LONG_FRAMES") == N
    assert "ROTATION" not in lay.params  # with it ezc3d stops at 65,535 frames
    # the data holds every frame and nothing after them
    assert lay.size - (lay.data_start - 1) * BLOCK == N * frame_bytes(lay)


def test_long_file_read_by_ezc3d_itself(long_file, long_trial):
    c = ezc3d.c3d(str(long_file))
    pts = c["data"]["points"]
    assert pts.shape == (4, len(LABELS), N)
    got = np.transpose(pts[:3], (2, 1, 0))
    observed = ~long_trial.missing
    assert np.array_equal(got[observed], long_trial.positions[observed])
    assert np.isnan(got[long_trial.missing]).all()


def test_long_file_read_by_the_c3d_package(long_file, long_trial):
    c3d = pytest.importorskip("c3d", reason="the c3d package is not installed")
    with open(long_file, "rb") as fh:
        reader = c3d.Reader(fh)
        frames = [points[:, :3].copy() for _, points, _ in reader.read_frames()]
    assert len(frames) == N
    got = np.stack(frames)
    observed = ~long_trial.missing
    np.testing.assert_allclose(got[observed], long_trial.positions[observed], rtol=1e-6)


def _ezc3d_file(path: Path, pos: np.ndarray, analogs: np.ndarray) -> None:
    """A long file as ezc3d writes one: a header and POINT:FRAMES of 65535, no count in
    the parameters, a ROTATION group and the data padded to a whole block."""
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(LABELS)
    points = np.ones((4, len(LABELS), N))
    points[:3] = np.transpose(pos, (2, 1, 0))
    c["data"]["points"] = points
    c["parameters"]["ANALOG"]["RATE"]["value"] = [300.0]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ["EMG1", "EMG2"]
    c["data"]["analogs"] = analogs
    c.write(str(path))


def test_ezc3d_long_file_with_analog_data(tmp_path):
    pos = _positions(seed=1)
    rng = np.random.default_rng(2)
    analogs = rng.normal(size=(1, 2, 3 * N)).astype(np.float32).astype(np.float64)
    src = tmp_path / "ezc3d.c3d"
    _ezc3d_file(src, pos, analogs)
    lay = read_layout(src)
    assert "ROTATION" in lay.params and lay.last_frame == 65535
    # 72 bytes a frame: the last block holds a whole frame of zero padding
    assert (lay.size - (lay.data_start - 1) * BLOCK) // frame_bytes(lay) == N + 1

    trial = read(src)  # every frame the data holds, not the block's zero padding
    assert trial.n_frames == N and trial.source["n_analog_channels"] == 2
    assert np.array_equal(trial.positions, pos)

    out = tmp_path / "out.c3d"
    write(trial, out)  # the source's analog channels go along
    _same_points(read(out), trial)
    c = ezc3d.c3d(str(out))
    assert c["data"]["points"].shape[2] == N
    assert np.array_equal(c["data"]["analogs"], analogs)
    assert c["parameters"]["ANALOG"]["LABELS"]["value"] == ["EMG1", "EMG2"]


def test_padding_after_the_stated_frames_is_not_read(tmp_path, long_file, long_trial):
    raw = long_file.read_bytes()
    padded = tmp_path / "padded.c3d"
    padded.write_bytes(raw + bytes(-len(raw) % BLOCK + BLOCK))  # Vicon pads to blocks
    _same_points(read(padded), long_trial)


def _float_frames(raw: bytes) -> bytes:
    """The file with POINT:FRAMES stored as the float count (2 bytes longer; the
    parameter section's zero padding gives them)."""
    lay = parse_layout(raw)
    p = lay.get("POINT", "FRAMES")
    assert p.type == 2 and not p.dims
    buf = bytearray(raw)
    off_at = p.type_at - 2
    step = struct.unpack_from("<h", buf, off_at)[0]
    buf[p.type_at : p.data_at + 2] = bytes((4, 0)) + struct.pack("<f", float(N))
    struct.pack_into("<h", buf, off_at, step + 2)
    end = (lay.data_start - 1) * BLOCK + 2  # the section's end, 2 bytes later now
    assert buf[end - 2 : end] == b"\0\0"
    del buf[end - 2 : end]
    return bytes(buf)


def test_float_point_frames(tmp_path, long_file, long_trial):
    path = tmp_path / "float_frames.c3d"
    path.write_bytes(_float_frames(long_file.read_bytes()))
    assert read_layout(path).get("POINT", "FRAMES").type == 4
    _same_points(read(path), long_trial)  # ezc3d refuses the float; mocapkit reads it


def test_long_file_cut_inside_a_frame_is_an_error(tmp_path, long_file):
    raw = long_file.read_bytes()
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(raw[: len(raw) - 100 * 48 - 17])  # 48 bytes a frame
    with pytest.raises(InputFileError, match="truncated C3D.*70000") as exc:
        read(cut)
    assert exc.value.path == str(cut)


def test_long_file_cut_on_a_frame_boundary_reads_the_frames_there(tmp_path, long_file):
    raw = long_file.read_bytes()
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(raw[: len(raw) - 100 * 48])  # as for a wrong header count (Optotrak)
    assert read(cut).n_frames == N - 100


def test_header_count_wrapped_to_16_bits(tmp_path, long_file, long_trial):
    raw = bytearray(long_file.read_bytes())
    struct.pack_into("<H", raw, 8, N & 0xFFFF)  # last frame 4464: 70000 in 16 bits
    path = tmp_path / "wrapped.c3d"
    path.write_bytes(bytes(raw))
    _same_points(read(path), long_trial)  # the parameters and the data agree on 70000
