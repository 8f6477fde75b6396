"""The viewer's C3D parameter read goes through the reader's checks (view/_meta.py): a
file that would crash ezc3d loses its screen axes, not the process."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import mocapkit.io
from mocapkit.io._c3d_layout import parse_layout
from mocapkit.trial import Trial
from mocapkit.view._meta import FileMeta, read_file_meta


def _written(path):
    rng = np.random.default_rng(0)
    mocapkit.io.write(Trial(rng.uniform(-500, 500, (10, 3, 3)), ["A", "B", "C"]), path)
    return path


def test_a_sound_file_gives_its_screen_axes(tmp_path):
    meta = read_file_meta(_written(tmp_path / "ok.c3d"))
    assert isinstance(meta, FileMeta)
    assert meta.y_screen is not None or meta.x_screen is not None or meta.mocapkit is not None


def test_a_file_that_would_crash_ezc3d_gives_no_axes_and_no_crash(tmp_path):
    path = _written(tmp_path / "bad.c3d")
    buf = bytearray(path.read_bytes())
    p = parse_layout(bytes(buf)).get("POINT", "SCALE")
    buf[p.data_at + len(p.raw)] = 255  # a description length of 255: ezc3d segfaulted
    path.write_bytes(bytes(buf))
    code = (
        "from mocapkit.view._meta import read_file_meta, FileMeta; "
        f"assert read_file_meta({str(path)!r}) == FileMeta()"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, (r.returncode, r.stderr[-1000:])  # a crash is -11
