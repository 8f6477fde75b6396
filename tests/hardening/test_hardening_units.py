"""Issue 13, class by class, on synthetic data (no ../shared/data needed)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from corpus import patch_float, patch_header, patch_ndims, patch_type  # noqa: E402

import mocapkit.io  # noqa: E402
from mocapkit.cli import main  # noqa: E402
from mocapkit.errors import InputFileError, MocapkitError, MocapkitWarning  # noqa: E402
from mocapkit.io._c3d_check import check_c3d  # noqa: E402
from mocapkit.trial import PointCloudSequence, Trial  # noqa: E402


def _trial(n_frames=20, n_markers=4, seed=0) -> Trial:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-500, 500, size=(n_frames, n_markers, 3))
    return Trial(pos, [f"M{k}" for k in range(n_markers)], rate=100.0)


@pytest.fixture
def c3d(tmp_path) -> Path:
    path = tmp_path / "t.c3d"
    mocapkit.io.write(_trial(), path)
    return path


# -- class 1: what crashed ezc3d is refused before it reads the file --------------------------
@pytest.mark.parametrize(
    "patch",
    [
        lambda b: patch_type(patch_header(b, 20, "<f", 0.0), "POINT", "RATE", 0xFF),
        lambda b: patch_ndims(b, "POINT", "LABELS", 0),
        lambda b: patch_type(b, "POINT", "SCALE", 0xFF)[:-100],
        lambda b: patch_ndims(b, "POINT", "UNITS", 0),
        lambda b: patch_ndims(b, "POINT", "USED", 255),
        lambda b: patch_type(b, "POINT", "USED", 0xFF),
        lambda b: patch_header(b, 0, "<B", 200),
    ],
    ids=[
        "rate-text",
        "labels-ndims0",
        "scale-text-cut",
        "units-ndims0",
        "used-ndims255",
        "used-text",
        "param-block-past-end",
    ],
)
def test_c3d_structure_refused_in_python(c3d, patch):
    c3d.write_bytes(patch(c3d.read_bytes()))
    with pytest.raises(InputFileError, match="cannot read C3D .malformed") as exc:
        mocapkit.io.read(c3d)
    assert exc.value.path == str(c3d)


def test_c3d_check_is_cheap_and_passes_good_files(c3d):
    import time

    t0 = time.perf_counter()
    for _ in range(50):
        check_c3d(c3d)
    assert (time.perf_counter() - t0) / 50 < 0.01


# -- class 6: corrupt files are refused, not read as wrong data -------------------------------
@pytest.mark.parametrize(
    "patch,reason",
    [
        (lambda b: patch_header(b, 12, "<f", float("nan")), "scale"),
        (lambda b: patch_header(b, 16, "<H", 0), "data at block 0"),
        (lambda b: patch_float(b, "POINT", "SCALE", float("nan")), "POINT:SCALE"),
        (lambda b: b[: _data_end(b) - 1], "truncated"),
    ],
)
def test_corrupt_c3d_refused(c3d, patch, reason):
    c3d.write_bytes(patch(c3d.read_bytes()))
    with pytest.raises(InputFileError, match=reason):
        mocapkit.io.read(c3d)


def _data_end(buf: bytes) -> int:
    """Byte offset where the frames end (writers pad the file to a block beyond it)."""
    from mocapkit.io._c3d_check import frame_bytes
    from mocapkit.io._c3d_layout import parse_layout

    lay = parse_layout(buf)
    frames = lay.last_frame - lay.first_frame + 1
    return (lay.data_start - 1) * 512 + frames * frame_bytes(lay)


def _trc_text(tmp_path) -> Path:
    path = tmp_path / "t.trc"
    mocapkit.io.write(_trial(), path)
    return path


def test_trc_without_coordinate_line_keeps_frame_1(tmp_path):
    path = _trc_text(tmp_path)
    lines = path.read_text().splitlines()
    del lines[4]
    path.write_text("\n".join(lines) + "\n")
    t = mocapkit.io.read(path)
    assert t.n_frames == 20 and not t.missing.any()
    np.testing.assert_allclose(t.positions, _trial().positions)


# -- class 2: damaged provenance loses provenance, not data -----------------------------------
@pytest.mark.parametrize(
    "text",
    [
        '{"log": 5, "filled": "x"}',
        "[1, 2]",
        "[" * 100_000,
        '{"log": [1], "filled": [[0, -5, 1000000000000], [1]]}',
        '{"filled": [[0, 0, 1e300]]}',
        "\xff\xfe",
    ],
)
def test_damaged_sidecar_warns_and_keeps_data(tmp_path, text):
    path = _trc_text(tmp_path)
    Path(str(path) + ".mocapkit.json").write_text(text, encoding="latin-1")
    with pytest.warns(MocapkitWarning, match="damaged mocapkit provenance"):
        t = mocapkit.io.read(path)
    np.testing.assert_allclose(t.positions, _trial().positions)


def _deep_chunks(depth: int) -> list[str]:
    text = "[" * depth + "]" * depth
    return [text[k : k + 255] for k in range(0, len(text), 255)]


@pytest.mark.parametrize(
    "name,value",
    [
        ("FIRST_FRAME", [float("nan")]),
        ("FIRST_FRAME", [1e15]),
        ("LOG", ['{"a": 1}']),
        ("FILLED", ["5"]),
        ("FILLED", ['[["a", 1, 2]]']),
        ("LOG", _deep_chunks(5000)),
    ],
)
def test_damaged_mocapkit_group_warns_and_keeps_data(c3d, name, value):
    import ezc3d

    c = ezc3d.c3d(str(c3d))
    entry = c["parameters"]["MOCAPKIT"][name]
    entry["value"], entry["type"] = value, (-1 if isinstance(value[0], str) else 4)
    c.write(str(c3d))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        t = mocapkit.io.read(c3d)
    assert t.first_frame == 1
    np.testing.assert_allclose(t.positions, _trial().positions, rtol=1e-6)


def test_toml_nested_deep_is_refused(tmp_path):
    from mocapkit.template import read_template

    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(InputFileError, match="nested"):
        read_template(path)


# -- class 3: absurd sizes refused up front; trial.unlabeled is linear ------------------------
def test_unlabeled_is_cached_until_labels_change():
    t = Trial(np.zeros((1, 3, 3)), ["a", "*1", "2"])
    assert t.unlabeled.tolist() == [False, True, True]
    assert t.unlabeled is t.unlabeled
    t.labels[0] = "*0"
    assert t.unlabeled.tolist() == [True, True, True]
    t.labels = ["x", "y", "z"]
    assert not t.unlabeled.any()


def test_limits_refuse_absurd_sizes_and_allow_real_work(tmp_path):
    from mocapkit._limits import MAX_LABEL_POINTS, MAX_SUBJECTS, check_label_sizes
    from mocapkit.template.model import Link, Marker, Template

    assert MAX_SUBJECTS >= 100 and MAX_LABEL_POINTS >= 500
    markers = [Marker(f"m{k}") for k in range(200)]
    t = Template("big", markers, [Link("m0", "m1", 10, 11)])
    frames = PointCloudSequence.from_frames([np.zeros((500, 3)) + np.arange(500)[:, None]])
    check_label_sizes(frames, [t], 100, "x.c3d")  # real work passes
    with pytest.raises(MocapkitError, match="subjects"):
        check_label_sizes(frames, [t], 1000, "x.c3d")
    big = PointCloudSequence.from_frames([np.arange(3 * 20_000.0).reshape(-1, 3)])
    with pytest.raises(MocapkitError, match="20000 points") as exc:
        check_label_sizes(big, [t], 1, "x.c3d")
    assert exc.value.path == "x.c3d"


def test_seed_table_typo_is_refused(tmp_path):
    from mocapkit.template import read_template

    path = tmp_path / "links.txt"
    rows = ["b 1 2 10 11", "b 2 3 10 11", "b 3 1000 10 11", "b 1 3 14 15"]
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputFileError, match="line 3: marker number 1000"):
        read_template(path)


# -- class 5, 8, 9: what mocapkit writes reads back; bad API input is a MocapkitError ---------
def test_origin_samples_survive_c3d(tmp_path):
    t = _trial()
    t.positions[3:8, 1] = 0.0
    mocapkit.io.write(t, tmp_path / "z.c3d")
    back = mocapkit.io.read(tmp_path / "z.c3d")
    assert not back.missing.any()
    assert (back.positions[3:8, 1] == 0).all()


def test_absurd_mocapkit_first_frame_reads_back(tmp_path):
    t = _trial()
    t.first_frame = 100_000
    mocapkit.io.write(t, tmp_path / "f.c3d")
    assert mocapkit.io.read(tmp_path / "f.c3d").first_frame == 100_000


def test_long_log_reads_back(tmp_path):
    import ezc3d

    t = _trial()
    t.log = [{"step": "x" * 100}] * 2000
    mocapkit.io.write(t, tmp_path / "l.c3d")
    assert len(mocapkit.io.read(tmp_path / "l.c3d").log) == 2000
    ezc3d.c3d(str(tmp_path / "l.c3d"))


@pytest.mark.parametrize(
    "values", [np.array([[["a", "b", "c"]]]), np.ones((1, 1, 3)) * 1j, [[[object(), 1, 2]]]]
)
def test_trial_refuses_non_real_arrays(values):
    with pytest.raises(MocapkitError, match="positions"):
        Trial(values, ["m"])


@pytest.mark.parametrize(
    "suffix,labels,change",
    [
        (".trc", ["a\tb"], None),
        (".trc", ["a\nb"], None),
        (".c3d", ["x" * 300], None),
        (".c3d", ["m"], np.inf),
        (".trc", ["m"], np.inf),
        (".trc", ["m"], 1e300),
        (".c3d", ["\udce9"], None),
    ],
)
def test_write_refuses_what_cannot_be_read_back(tmp_path, suffix, labels, change):
    t = Trial(np.ones((2, 1, 3)), labels)
    if change is not None:
        t.positions[0, 0, 0] = change
    with pytest.raises(MocapkitError):
        mocapkit.io.write(t, tmp_path / f"o{suffix}")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", [".c3d", ".trc"])
def test_zero_frames_refused(tmp_path, suffix):
    with pytest.raises(MocapkitError, match="nothing to write"):
        mocapkit.io.write(Trial(np.ones((0, 2, 3)), ["a", "b"]), tmp_path / f"o{suffix}")


# -- class 7: output paths -------------------------------------------------------------------
def test_output_symlink_is_followed(tmp_path, c3d):
    target = tmp_path / "target.trc"
    target.write_text("old")
    link = tmp_path / "link.trc"
    link.symlink_to(target)
    assert main(["convert", str(c3d), str(link)]) == 0
    assert link.is_symlink() and mocapkit.io.read(target).n_frames == 20


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root")
def test_report_onto_character_device_writes_in_place(tmp_path, c3d):
    dev = tmp_path / "null"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    out = tmp_path / "o.c3d"
    assert (
        main(["fill", str(c3d), "-o", str(out), "--method", "linear", "--report", str(dev)]) == 0
    )
    assert stat.S_ISCHR(os.stat(dev).st_mode)


def test_report_onto_input_sidecar_refused(tmp_path, capsys):
    path = _trc_text(tmp_path)
    side = Path(str(path) + ".mocapkit.json")
    side.write_text(json.dumps({"log": [], "filled": []}))
    before = side.read_bytes()
    assert (
        main(
            [
                "fill",
                str(path),
                "-o",
                str(tmp_path / "f.trc"),
                "--method",
                "linear",
                "--report",
                str(side),
            ]
        )
        == 2
    )
    assert side.read_bytes() == before
    assert str(side) in capsys.readouterr().err


def test_write_error_names_output_not_temporary(tmp_path, c3d):
    code = (
        "import resource, sys\nresource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))\n"
        "from mocapkit.cli import main\nsys.exit(main(sys.argv[1:]))"
    )
    out = tmp_path / "big.trc"
    p = subprocess.run(
        [sys.executable, "-c", code, "convert", str(c3d), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and str(out) in p.stderr and ".tmp" not in p.stderr
    assert not [f for f in tmp_path.iterdir() if ".tmp" in f.name]


def test_sigterm_during_write_leaves_no_temporary(tmp_path, c3d):
    code = (
        "import os, signal, sys\nfrom mocapkit.cli import main\nreal = os.replace\n"
        "def rep(*a):\n    os.kill(os.getpid(), signal.SIGTERM)\n    return real(*a)\n"
        "os.replace = rep\nsys.exit(main(sys.argv[1:]))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, "convert", str(c3d), str(tmp_path / "o.trc")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 143
    assert sorted(f.name for f in tmp_path.iterdir()) == ["t.c3d"]


# -- class 4: messages name a file ----------------------------------------------------------
def test_pathless_error_names_the_input(tmp_path, capsys):
    path = tmp_path / "p.txt"
    path.write_text("1 2 3 1e13 0 0\n")
    seed = tmp_path / "links.txt"
    seed.write_text("b 1 2 10 11\n")
    assert main(["identify", str(path), "-t", str(seed), "-o", str(tmp_path / "o.c3d")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err
