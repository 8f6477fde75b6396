"""Read -> write -> read of every readable C3D and TRC in ../shared/data reproduces points,
labels, rate, units, first frame, the NaN pattern and analog data.

"Every" is every one of tests/data_registry.sha256 (tests/_data.py), and a test checks
that the folder holds no capture the registry misses."""

from pathlib import Path

import ezc3d
import numpy as np
import pytest

from _data import DATA, REGISTRY, registered
from mocapkit.errors import InputFileError
from mocapkit.io import read, write

PATTERNS = {"c3d": ("*.c3d", "*.C3D"), "trc": ("*.trc",)}

UNREADABLE = {  # ezc3d cannot read these; they are bad-input cases
    "btkdata/Input/C3DSamples/c3d.org/sample06/MACsample.c3d",
    "btkdata/Input/C3DSamples/others/mocap36.c3d",
    "btkdata/Input/C3DSamples/c3d.org/sample13/Dance.c3d",
    "btkdata/Input/C3DSamples/c3d.org/sample13/golfswing.c3d",
}


def _files(*patterns):
    """The registered captures (each test skips on its own when its file is absent)."""
    return [rel for rel in registered(*patterns) if rel not in UNREADABLE]


C3D_FILES = _files(*PATTERNS["c3d"])
TRC_FILES = _files(*PATTERNS["trc"])
CROSS = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "kineticstoolkit/data/kinematics_tennis_serve_nan.c3d",
    "opensim-automated-pipeline/tutorial/experimental_data/task.c3d",
    "opensim-core/OpenSim/Common/Test/dataWithBlanksForMissingMarkers.trc",
    "libmocap/box.trc",
]


def test_every_capture_of_the_folder_is_registered():
    if not DATA.is_dir():
        pytest.skip(f"real data not available: {DATA} is absent")
    found = {
        str(p.relative_to(DATA))
        for pats in PATTERNS.values()
        for pat in pats
        for p in DATA.rglob(pat)
    }
    new = sorted(found - set(REGISTRY))
    assert not new, (
        f"captures of {DATA} missing from tests/data_registry.sha256 (print "
        f"their lines with `python tests/_data.py PATH...`): {new}"
    )


def _assert_same(a, b, exact: bool):
    assert b.labels == a.labels
    assert b.positions.shape == a.positions.shape
    assert np.array_equal(np.isnan(a.positions), np.isnan(b.positions))
    ok = ~np.isnan(a.positions)
    if exact:
        assert np.array_equal(a.positions[ok], b.positions[ok])
    else:  # C3D stores float32
        np.testing.assert_allclose(b.positions[ok], a.positions[ok], rtol=1.2e-7, atol=1e-9)
    assert b.rate == a.rate
    assert b.units == a.units
    assert b.first_frame == a.first_frame


@pytest.mark.parametrize("rel", C3D_FILES)
def test_c3d_roundtrip(rel, data, tmp_path):
    src = data(rel)
    before = src.read_bytes()
    a = read(src)
    out = tmp_path / "out.c3d"
    write(a, out)
    b = read(out)
    _assert_same(a, b, exact=False)
    ca, cb = ezc3d.c3d(str(src)), ezc3d.c3d(str(out))
    assert np.array_equal(ca["data"]["analogs"], cb["data"]["analogs"], equal_nan=True)
    assert src.read_bytes() == before  # the input is never modified


@pytest.mark.parametrize("rel", TRC_FILES)
def test_trc_roundtrip(rel, data, tmp_path):
    a = read(data(rel))
    out = tmp_path / "out.trc"
    write(a, out)
    _assert_same(a, read(out), exact=True)


@pytest.mark.parametrize("rel", CROSS)
@pytest.mark.parametrize("suffix", [".c3d", ".trc"])
def test_cross_format_roundtrip(rel, suffix, data, tmp_path):
    a = read(data(rel))
    out = tmp_path / f"out{suffix}"
    write(a, out)
    _assert_same(a, read(out), exact=suffix == ".trc" and rel.endswith(".trc"))


@pytest.mark.parametrize("rel", sorted(UNREADABLE))
def test_unreadable_c3d_fails_cleanly(rel, data):
    path = data(rel)
    with pytest.raises(InputFileError) as err:
        read(path)
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)


def test_labels2_kept(data, tmp_path):
    src = data("opensim-automated-pipeline/tutorial/experimental_data/task.c3d")
    a = read(src)
    assert a.n_markers == 332  # 255 in LABELS, the rest in LABELS2
    write(a, tmp_path / "t.c3d")
    c = ezc3d.c3d(str(tmp_path / "t.c3d"))
    assert len(c["parameters"]["POINT"]["LABELS2"]["value"]) == 332 - 255


def test_subject_prefixes(data):
    a = read(data("kineticstoolkit/data/kinematics_tennis_serve_2players.c3d"))
    assert {"Derrick", "Viktor"} <= set(a.subjects)
    assert all(":" not in s for s in a.stripped_labels)


def test_unlabeled_trajectories_recognised(data):
    a = read(data("auto-marker-label/data/S09_KneeltoRun02.c3d"))
    assert a.unlabeled.all()
    b = read(data("nimblephysics/data/osim/JH_01_MarkerCrash/JH_01.c3d"))
    assert b.unlabeled.all()  # numeric names 0001..0052


def test_trc_header_frame_count_mismatch(data):
    a = read(data("opensim-core/Applications/IK/tests/resources/abdbonepin.trc"))
    assert a.n_frames == 1991  # the header claims 3514; the rows rule
    assert Path(a.source["path"]).name == "abdbonepin.trc"
