import json
import subprocess
import sys

import numpy as np
import pytest

from mocapkit.cli import main
from mocapkit.io import read, write
from mocapkit.trial import Trial


@pytest.fixture
def trial_file(tmp_path):
    pos = np.random.default_rng(0).normal(size=(20, 3, 3))
    pos[5:8, 1] = np.nan
    path = tmp_path / "t.c3d"
    write(Trial(pos, ["A", "B", "*3"], rate=50.0), path)
    return path


def test_info_text(trial_file, capsys):
    assert main(["info", str(trial_file)]) == 0
    out = capsys.readouterr().out
    assert "20" in out and "50 Hz" in out and "2 labeled, 1 unlabeled" in out


def test_info_json(trial_file, capsys):
    assert main(["info", str(trial_file), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 20 and s["labeled"] == 2 and s["unlabeled"] == 1
    b = next(m for m in s["marker_table"] if m["label"] == "B")
    assert b["gaps"] == 1 and b["longest_gap"] == 3


def test_convert(trial_file, tmp_path):
    out = tmp_path / "t.trc"
    assert main(["convert", str(trial_file), str(out)]) == 0
    t = read(out)
    assert t.labels == ["A", "B", "*3"] and t.log[-1]["step"] == "convert"


def test_bad_input_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"\0" * 2048)
    proc = subprocess.run(
        [sys.executable, "-m", "mocapkit.cli", "info", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in proc.stderr


def test_real_unreadable_c3d(data):
    path = data("btkdata/Input/C3DSamples/c3d.org/sample06/MACsample.c3d")
    proc = subprocess.run(
        [sys.executable, "-m", "mocapkit.cli", "info", str(path)], capture_output=True, text=True
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_convert_pointcloud_to_c3d(data, tmp_path):
    src = data("graph-matching-cortex/input/Cotex/8Board1.txt")
    out = tmp_path / "8b.c3d"
    assert main(["convert", str(src), str(out), "--rate", "60"]) == 0
    t = read(out)
    assert t.rate == 60 and t.units == "mm" and t.unlabeled.all()
    assert (~t.missing).sum() == 89583  # every point of the text is there
