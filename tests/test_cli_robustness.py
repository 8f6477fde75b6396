"""Bad-input robustness of the finished commands: info, convert, template, fill, eval fill.

The contract, for every bad input: exit code 2, exactly one line on stderr that names the
file at fault (or the bad option), no traceback, no partial output, inputs never modified,
``--json``/``--report`` strictly valid JSON, nothing hangs.

Most cases run the CLI in-process (``mocapkit.cli.main``) with stdout/stderr captured and
any escaping exception turned into the traceback the user would see; that keeps the file
fast. Cases that need a real process (warnings on stderr, hangs) use
``python -m mocapkit.cli`` with a timeout. Set ``MOCAPKIT_QA_SUBPROCESS=1`` to run every
case as a subprocess. Bugs that still exist are ``xfail(strict=True)``: when one is fixed
its test fails as XPASS and the marker should be removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import subprocess
import sys
import traceback
import warnings
from pathlib import Path

import numpy as np
import pytest

from mocapkit.cli import main
from mocapkit.io import read, write
from mocapkit.trial import Trial

SUBPROCESS = bool(os.environ.get("MOCAPKIT_QA_SUBPROCESS"))


# -- helpers ------------------------------------------------------------------------------
class Result:
    def __init__(self, code: int, out: str, err: str):
        self.code, self.out, self.err = code, out, err
        self.lines = [s for s in err.splitlines() if s.strip()]

    def __repr__(self) -> str:
        return f"Result(code={self.code}, stderr={self.err[-600:]!r})"


def _subprocess(args: list[str], timeout: float) -> Result:
    env = dict(os.environ, PYTHONWARNINGS="default")
    env.pop("MOCAPKIT_DEBUG", None)
    try:
        p = subprocess.run(
            [sys.executable, "-m", "mocapkit.cli", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return Result(124, "", f"TIMEOUT after {timeout} s")
    return Result(p.returncode, p.stdout, p.stderr)


def cli(*args, subprocess_: bool = False, timeout: float = 60.0) -> Result:
    """Run ``mocapkit ARGS``; stderr holds what a user would see (tracebacks, warnings)."""
    args = [str(a) for a in args]
    if subprocess_ or SUBPROCESS:
        return _subprocess(args, timeout)
    out, err = io.StringIO(), io.StringIO()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.simplefilter("default")
        os.environ.pop("MOCAPKIT_DEBUG", None)
        try:
            code = main(args)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except Exception:
            traceback.print_exc(file=err)
            code = 1
    text = err.getvalue() + "".join(
        warnings.formatwarning(w.message, w.category, w.filename, w.lineno) for w in caught
    )
    return Result(code, out.getvalue(), text)


def assert_bad_input(r: Result, name: str | Path) -> None:
    """Exit 2, one stderr line naming ``name``, no traceback."""
    assert "Traceback" not in r.err, r
    assert r.code == 2, r
    assert len(r.lines) == 1, r
    assert str(name) in r.lines[0], r


def strict_json(text: str):
    """Parse JSON refusing NaN/Infinity, which are not JSON."""

    def refuse(const):
        raise ValueError(f"non-standard JSON constant {const}")

    return json.loads(text, parse_constant=refuse)


def digest(path: Path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()


def leftovers(folder: Path) -> list[str]:
    """Temporary files an atomic write left behind."""
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def _trial(
    n_frames: int = 40,
    n_markers: int = 4,
    gap: bool = True,
    seed: int = 0,
    labels: list[str] | None = None,
) -> Trial:
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None] / 100.0
    pos = np.stack(
        [
            np.concatenate([200 * np.sin(t + k), 100 * np.cos(2 * t + k), 900 + 50 * t], axis=1)
            + rng.normal(0, 0.2, (n_frames, 3))
            for k in range(n_markers)
        ],
        axis=1,
    )
    if gap:
        pos[10:14, 1] = np.nan
    return Trial(pos, labels or [f"M{k}" for k in range(n_markers)], rate=100.0)


@pytest.fixture
def c3d(tmp_path) -> Path:
    path = tmp_path / "trial.c3d"
    write(_trial(), path)
    return path


@pytest.fixture
def trc(tmp_path) -> Path:
    path = tmp_path / "trial.trc"
    write(_trial(), path)
    return path


@pytest.fixture
def toml(tmp_path) -> Path:
    """A valid template of a rigid 4-marker box (markers box1..box4)."""
    path = tmp_path / "box.toml"
    path.write_text(TOML)
    return path


TOML = """format = "mocapkit-template"
version = 1

[[template]]
name = "box"
units = "mm"
tolerance = 1.0
tolerance_mode = "absolute"
markers = ["box1", "box2", "box3", "box4"]
links = [
    { a = "box1", b = "box2", min = 100.0, max = 101.0 },
    { a = "box1", b = "box3", min = 150.0, max = 151.0 },
    { a = "box2", b = "box3", min = 120.0, max = 121.0 },
    { a = "box3", b = "box4", min = 80.0, max = 81.0 },
    { a = "box1", b = "box4", min = 90.0, max = 91.0 },
]
"""


def _trc_text(path: Path) -> list[str]:
    return path.read_text().splitlines()


# -- info: unreadable inputs ------------------------------------------------------------------
def test_info_missing_file(tmp_path):
    path = tmp_path / "nothing.c3d"
    assert_bad_input(cli("info", path), path)


def test_info_folder(tmp_path):
    path = tmp_path / "folder.c3d"
    path.mkdir()
    assert_bad_input(cli("info", path), path)


def test_info_empty_c3d(tmp_path):
    path = tmp_path / "empty.c3d"
    path.write_bytes(b"")
    assert_bad_input(cli("info", path), path)


def test_info_text_named_c3d(trc, tmp_path):
    path = tmp_path / "text.c3d"
    path.write_bytes(trc.read_bytes())
    assert_bad_input(cli("info", path), path)


def test_info_truncated_c3d(c3d, tmp_path):
    data = c3d.read_bytes()
    path = tmp_path / "cut.c3d"
    path.write_bytes(data[: len(data) - 700])
    assert_bad_input(cli("info", path), path)


def test_info_c3d_header_promises_absurd_frames(c3d, tmp_path):
    raw = bytearray(c3d.read_bytes())
    raw[8:10] = (65000).to_bytes(2, "little")  # last frame word of the 512-byte header
    path = tmp_path / "frames.c3d"
    path.write_bytes(bytes(raw))
    assert_bad_input(cli("info", path), path)


def test_info_c3d_infinite_coordinate(tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B"]
    pts = np.ones((4, 2, 10))
    pts[0, 1, 3] = np.inf
    c["data"]["points"] = pts
    path = tmp_path / "inf.c3d"
    c.write(str(path))
    assert_bad_input(cli("info", path), path)


def _c3d_with_rate(tmp_path: Path, rate: float) -> Path:
    """A valid C3D whose POINT:RATE (and header rate) float is patched to ``rate``."""
    import struct

    path = tmp_path / "rate.c3d"
    write(_trial(gap=False), path)
    raw = bytearray(path.read_bytes())
    hundred = struct.pack("<f", 100.0)
    for k in [i for i in range(len(raw) - 3) if raw[i : i + 4] == hundred]:
        struct.pack_into("<f", raw, k, rate)
    path.write_bytes(bytes(raw))
    return path


def test_info_c3d_zero_rate(tmp_path):
    path = _c3d_with_rate(tmp_path, 0.0)
    assert_bad_input(cli("info", path), path)


def test_info_c3d_infinite_rate_names_file(tmp_path):
    path = _c3d_with_rate(tmp_path, float("inf"))
    assert_bad_input(cli("info", path), path)


def test_info_trc_not_trc(tmp_path):
    path = tmp_path / "x.trc"
    path.write_text("hello\nworld\n1\n2\n3\n")
    assert_bad_input(cli("info", path), path)


def test_info_trc_no_datarate(trc, tmp_path):
    lines = _trc_text(trc)
    path = tmp_path / "norate.trc"
    path.write_text("\n".join([lines[0], "Foo\tBar", "1\t2", *lines[3:]]) + "\n")
    assert_bad_input(cli("info", path), path)


@pytest.mark.parametrize("rate", ["abc", "0", "-100", "nan"])
def test_info_trc_bad_datarate(trc, tmp_path, rate):
    lines = _trc_text(trc)
    values = lines[2].split("\t")
    values[0] = values[1] = rate
    path = tmp_path / "rate.trc"
    path.write_text("\n".join([*lines[:2], "\t".join(values), *lines[3:]]) + "\n")
    assert_bad_input(cli("info", path), path)


def test_info_trc_absurd_datarate_json(trc, tmp_path):
    lines = _trc_text(trc)
    values = lines[2].split("\t")
    values[0] = values[1] = "1e-308"
    path = tmp_path / "tiny_rate.trc"
    path.write_text("\n".join([*lines[:2], "\t".join(values), *lines[3:]]) + "\n")
    r = cli("info", "--json", path)
    if r.code == 2:
        assert_bad_input(r, path)
    else:
        assert r.code == 0
        strict_json(r.out)


def test_info_trc_header_only(trc, tmp_path):
    path = tmp_path / "header.trc"
    path.write_text("\n".join(_trc_text(trc)[:6]) + "\n")
    assert_bad_input(cli("info", path), path)


@pytest.mark.parametrize("cell", ["abc", "inf"])
def test_info_trc_bad_cell(trc, tmp_path, cell):
    lines = _trc_text(trc)
    cells = lines[10].split("\t")
    cells[4] = cell
    lines[10] = "\t".join(cells)
    path = tmp_path / "cell.trc"
    path.write_text("\n".join(lines) + "\n")
    assert_bad_input(cli("info", path), path)


def test_info_trc_absurd_row(trc, tmp_path):
    lines = _trc_text(trc)
    lines[10] += "\t1" * 200_000
    path = tmp_path / "wide.trc"
    path.write_text("\n".join(lines) + "\n")
    assert_bad_input(cli("info", path), path)


def test_info_trc_truncated_mid_row(tmp_path):
    src = tmp_path / "full.trc"
    write(_trial(n_frames=100), src)
    text = src.read_text()
    path = tmp_path / "cut.trc"
    path.write_text(text[: int(len(text) * 0.6)])
    assert_bad_input(cli("info", path), path)


def test_info_pointcloud_not_triplets(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text("1 2 3 4 5\n")
    assert_bad_input(cli("info", path), path)


def test_info_pointcloud_infinite(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text("1 2 3 4 5 6\ninf 1 2 1 2 3\n")
    assert_bad_input(cli("info", path), path)


def test_info_pointcloud_absurd_frame(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text(" ".join(["1"] * 3 * 20_000) + "\n")
    assert_bad_input(cli("info", path), path)


def test_info_binary_named_txt(c3d, tmp_path):
    path = tmp_path / "binary.txt"
    path.write_bytes(c3d.read_bytes())
    assert_bad_input(cli("info", path), path)


@pytest.mark.parametrize("name", ["trial.xyz", "trial"])
def test_info_unknown_suffix(tmp_path, name):
    path = tmp_path / name
    path.write_text("1 2 3\n")
    assert_bad_input(cli("info", path), path)


def test_convert_empty_trial(tmp_path):
    path = tmp_path / "blank.txt"
    path.write_text("\n\n\n")
    out = tmp_path / "out.c3d"
    assert_bad_input(cli("convert", path, out), path)
    assert not out.exists()


def test_info_json_is_strict(trc):
    r = cli("info", "--json", trc)
    assert r.code == 0 and r.lines == [], r
    assert strict_json(r.out)["frames"] == 40


# -- convert: outputs -------------------------------------------------------------------------
def test_convert_output_folder_missing(c3d, tmp_path):
    out = tmp_path / "nodir" / "out.trc"
    assert_bad_input(cli("convert", c3d, out), out)
    assert not out.parent.exists()


@pytest.mark.parametrize("kind", ["c3d", "trc"])
def test_convert_output_is_input(tmp_path, kind):
    path = tmp_path / f"trial.{kind}"
    write(_trial(), path)
    before = digest(path)
    assert_bad_input(cli("convert", path, path), path)
    assert digest(path) == before


def test_convert_output_is_symlink_to_input(c3d, tmp_path):
    link = tmp_path / "link.c3d"
    link.symlink_to(c3d)
    before = digest(c3d)
    assert_bad_input(cli("convert", c3d, link), link)
    assert digest(c3d) == before


def test_convert_unknown_output_suffix(c3d, tmp_path):
    out = tmp_path / "out.xyz"
    assert_bad_input(cli("convert", c3d, out), out)
    assert not out.exists() and leftovers(tmp_path) == []


def test_convert_output_is_a_folder(c3d, tmp_path):
    out = tmp_path / "out.trc"
    out.mkdir()
    assert_bad_input(cli("convert", c3d, out), out)
    assert leftovers(tmp_path) == []


def test_convert_upper_case_c3d_output(c3d, tmp_path):
    out = tmp_path / "OUT.C3D"
    r = cli("convert", c3d, out)
    assert r.code == 0, r
    assert read(out).n_frames == 40
    assert leftovers(tmp_path) == []


def test_convert_output_honours_umask(c3d, tmp_path):
    out = tmp_path / "out.trc"
    old = os.umask(0o022)
    try:
        assert cli("convert", c3d, out).code == 0
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o044 == 0o044


def test_convert_roundtrip_keeps_observed_samples(c3d, tmp_path):
    trc = tmp_path / "a.trc"
    back = tmp_path / "b.c3d"
    assert cli("convert", c3d, trc).code == 0
    assert cli("convert", trc, back).code == 0
    a, b = read(c3d), read(back)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.labels == b.labels and a.rate == b.rate


def test_convert_absurd_first_frame(trc, tmp_path):
    lines = _trc_text(trc)
    lines[6] = "\t".join(["1e30", *lines[6].split("\t")[1:]])
    path = tmp_path / "frame.trc"
    path.write_text("\n".join(lines) + "\n")
    r = cli("convert", path, tmp_path / "out.c3d")
    assert_bad_input(r, path)


def test_convert_writes_only_readable_c3d(trc, tmp_path):
    lines = _trc_text(trc)
    cells = lines[10].split("\t")
    cells[2] = "1e308"
    lines[10] = "\t".join(cells)
    path = tmp_path / "huge.trc"
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.c3d"
    r = cli("convert", path, out)
    if r.code == 0:
        assert cli("info", out).code == 0
    else:
        assert_bad_input(r, path)
        assert not out.exists()


# -- template show / convert ----------------------------------------------------------------------
def _tpl(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    return path


@pytest.mark.parametrize(
    "name,text",
    [
        ("empty.toml", ""),
        ("garbage.toml", "this is = = not toml [[["),
        ("binary.toml", bytes(range(256)) * 4),
        ("unknown.toml", TOML.replace('b = "box2", min = 100.0', 'b = "boxX", min = 100.0')),
        ("minmax.toml", TOML.replace("min = 100.0", "min = 500.0")),
        ("nan.toml", TOML.replace("min = 100.0", "min = nan")),
        ("inf.toml", TOML.replace("max = 101.0", "max = inf")),
        ("negative.toml", TOML.replace("min = 100.0", "min = -5.0")),
        ("dup.toml", TOML.replace('"box1", "box2", "box3"', '"box1", "box1", "box3"')),
        ("mode.toml", TOML.replace('"absolute"', '"weird"')),
        ("name.toml", TOML.replace('name = "box"', "name = 5")),
        ("ragged.toml", TOML + "reference = [[1, 2, 3], [1, 2]]\n"),
        ("seed_nan.txt", "b 1 2 nan nan\nb 2 3 10 20\n"),
        ("seed_zero.txt", "b 0 2 10 20\n"),
        ("seed_words.txt", "ARIEL\nBOB\n"),
        ("seed_empty.txt", "# only comments\n"),
        ("cut.xml", "<?xml version='1.0'?><OpenSimDocument><MarkerSet><objects><Marker name="),
        ("other.vsk", "<?xml version='1.0'?><foo><bar/></foo>"),
        ("notxml.vsk", "hello"),
        ("nomarkers.mars", "[General Information]\nVersion=5\n"),
        ("unknown.tpl", "x"),
    ],
)
def test_template_show_broken(tmp_path, name, text):
    path = _tpl(tmp_path, name, text)
    assert_bad_input(cli("template", "show", path), path)


def test_template_show_mars_bad_numbers(tmp_path):
    mars = (
        "[Markers]\nNumberOf=3\n1, a, 0, 0, 0.0, 0\n2, b, 0, 0, 0.0, 0\n"
        "3, c, 0, 0, 0.0, 0\n[Linkages]\nNumberOf=2\nLink, 4, 0, 2 1, abc, 20.0, 0.15\n"
        "Link, 4, 0, 3 1, 10.0, 20.0, 0.15\n"
    )
    path = _tpl(tmp_path, "bad.mars", mars)
    assert_bad_input(cli("template", "show", path), path)
    path = _tpl(tmp_path, "idx.mars", mars.replace("2 1, abc", "2 99, 10.0"))
    assert_bad_input(cli("template", "show", path), path)


def test_template_show_toml_version_text(tmp_path):
    path = _tpl(tmp_path, "v.toml", TOML.replace("version = 1", 'version = "abc"'))
    assert_bad_input(cli("template", "show", path), path)


def test_template_show_toml_link_tolerance_text(tmp_path):
    path = _tpl(
        tmp_path, "tol.toml", TOML.replace("max = 101.0 }", 'max = 101.0, tolerance = "x" }')
    )
    assert_bad_input(cli("template", "show", path), path)


def test_template_show_seed_table_not_utf8(tmp_path):
    path = _tpl(tmp_path, "latin1.txt", "bo\xeet 1 2 10 20\nbo\xeet 2 3 10 20\n".encode("latin-1"))
    assert_bad_input(cli("template", "show", path), path)


def test_template_show_empty_xml_message(tmp_path):
    path = _tpl(tmp_path, "empty.xml", "")
    r = cli("template", "show", path)
    assert_bad_input(r, path)
    assert "unknown template type" not in r.err


def test_template_show_infinite_tolerance(tmp_path):
    path = _tpl(tmp_path, "tol.toml", TOML.replace("tolerance = 1.0", "tolerance = inf"))
    assert_bad_input(cli("template", "show", path), path)


def test_template_absurd_marker_number_does_not_hang(tmp_path):
    path = _tpl(tmp_path, "huge.txt", "b 1 100000 10 20\n")
    r = cli("template", "convert", path, tmp_path / "out.toml", subprocess_=True, timeout=6)
    assert_bad_input(r, path)


def test_template_show_plot_unknown_suffix(tmp_path, trc):
    tpl = tmp_path / "t.toml"
    assert cli("template", "build", trc, "-o", tpl).code == 0
    out = tmp_path / "pose.xyz"
    assert_bad_input(cli("template", "show", tpl, "--plot", out), out)


def test_template_convert_output_is_input(toml):
    before = digest(toml)
    assert_bad_input(cli("template", "convert", toml, toml), toml)
    assert digest(toml) == before


def test_template_convert_output_folder_missing(toml, tmp_path):
    out = tmp_path / "nodir" / "box.mars"
    assert_bad_input(cli("template", "convert", toml, out), out)


def test_template_convert_unknown_output_suffix(toml, tmp_path):
    out = tmp_path / "box.c3d"
    assert_bad_input(cli("template", "convert", toml, out), out)
    assert not out.exists()


# -- template build -----------------------------------------------------------------------
def test_template_build_links_not_in_data(trc, toml, tmp_path):
    out = tmp_path / "out.toml"
    r = cli("template", "build", trc, "-o", out, "--links", toml)
    assert_bad_input(r, trc)
    assert not out.exists()


def test_template_build_unlabeled_trial(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text("\n".join("1 2 3 40 50 60 70 80 90" for _ in range(10)) + "\n")
    assert_bad_input(cli("template", "build", path, "-o", tmp_path / "o.toml"), path)


def test_template_build_output_folder_missing(trc, tmp_path):
    out = tmp_path / "nodir" / "out.toml"
    assert_bad_input(cli("template", "build", trc, "-o", out), out)


@pytest.mark.parametrize(
    "option", [["--percentile", "150"], ["--target", "nan"], ["--stretch", "-5"]]
)
def test_template_build_bad_option(trc, tmp_path, option):
    r = cli("template", "build", trc, "-o", tmp_path / "out.toml", *option)
    assert "Traceback" not in r.err and r.code == 2 and len(r.lines) == 1, r


def test_template_build_infinite_stretch(trc, tmp_path):
    out = tmp_path / "out.toml"
    r = cli("template", "build", trc, "-o", out, "--stretch", "inf")
    assert r.code == 2 and not out.exists(), r


def test_template_build_duplicate_labels_names_input(tmp_path):
    path = tmp_path / "dup.trc"
    write(_trial(labels=["A", "B", "A", "C"]), path)
    assert_bad_input(cli("template", "build", path, "-o", tmp_path / "o.toml"), path)


def test_template_build_report_is_strict_json(tmp_path):
    trial = _trial(n_frames=40, gap=False)
    for f in range(trial.n_frames):  # every frame misses one marker, in turn
        trial.positions[f, f % trial.n_markers] = np.nan
    path = tmp_path / "holes.trc"
    write(trial, path)
    report = tmp_path / "r.json"
    assert cli("template", "build", path, "-o", tmp_path / "o.toml", "--report", report).code == 0
    strict_json(report.read_text())


def test_template_build_report_over_input(c3d, tmp_path):
    before = digest(c3d)
    r = cli("template", "build", c3d, "-o", tmp_path / "o.toml", "--report", c3d)
    assert digest(c3d) == before
    assert_bad_input(r, c3d)


def test_template_build_report_folder_missing_leaves_nothing(trc, tmp_path):
    out = tmp_path / "out.toml"
    report = tmp_path / "nodir" / "r.json"
    assert_bad_input(cli("template", "build", trc, "-o", out, "--report", report), report)
    assert not out.exists()


# -- fill -----------------------------------------------------------------------------------
def test_fill_ok_keeps_observed_and_report_is_json(c3d, tmp_path):
    out, report = tmp_path / "out.c3d", tmp_path / "r.json"
    r = cli("fill", c3d, "-o", out, "--report", report)
    assert r.code == 0 and r.out == "", r
    a, b = read(c3d), read(out)
    seen = ~np.isnan(a.positions)
    np.testing.assert_array_equal(a.positions[seen], b.positions[seen])
    assert b.filled.sum() == 4 and np.isfinite(b.positions).all()
    assert strict_json(report.read_text())["gaps_filled"] == 1


@pytest.mark.parametrize("kind", ["c3d", "trc"])
def test_fill_output_is_input(tmp_path, kind):
    path = tmp_path / f"trial.{kind}"
    write(_trial(), path)
    before = digest(path)
    assert_bad_input(cli("fill", path, "-o", path), path)
    assert digest(path) == before


def test_fill_output_folder_missing(c3d, tmp_path):
    out = tmp_path / "nodir" / "out.c3d"
    assert_bad_input(cli("fill", c3d, "-o", out), out)


def test_fill_unknown_output_suffix(c3d, tmp_path):
    out = tmp_path / "out.xyz"
    assert_bad_input(cli("fill", c3d, "-o", out), out)
    assert leftovers(tmp_path) == []


def test_fill_broken_template(c3d, tmp_path):
    tpl = _tpl(tmp_path, "bad.toml", "not = = toml")
    assert_bad_input(cli("fill", c3d, "-o", tmp_path / "o.c3d", "-t", tpl), tpl)


def test_fill_missing_template(c3d, tmp_path):
    tpl = tmp_path / "nothing.toml"
    assert_bad_input(cli("fill", c3d, "-o", tmp_path / "o.c3d", "-t", tpl), tpl)


@pytest.mark.parametrize("value", ["0", "-3"])
def test_fill_bad_max_gap(c3d, tmp_path, value):
    r = cli("fill", c3d, "-o", tmp_path / "o.c3d", "--max-gap", value)
    assert_bad_input(r, "max_gap")


def test_fill_all_nan_marker_is_left_and_reported(tmp_path):
    trial = _trial()
    trial.positions[:, 2] = np.nan
    path, out, report = tmp_path / "t.trc", tmp_path / "o.trc", tmp_path / "r.json"
    write(trial, path)
    assert cli("fill", path, "-o", out, "--report", report).code == 0
    assert np.isnan(read(out).positions[:, 2]).all()
    assert strict_json(report.read_text())["gaps_left"] >= 1


def test_fill_all_nan_trial(tmp_path):
    trial = _trial()
    trial.positions[:] = np.nan
    path = tmp_path / "t.trc"
    write(trial, path)
    assert_bad_input(cli("fill", path, "-o", tmp_path / "o.trc"), path)


def test_fill_template_markers_not_in_data(c3d, toml, tmp_path):
    r = cli("fill", c3d, "-o", tmp_path / "o.c3d", "-t", toml)
    assert_bad_input(r, toml)


def test_fill_negative_smoothing(c3d, tmp_path):
    r = cli("fill", c3d, "-o", tmp_path / "o.c3d", "--method", "woltring", "--smoothing", "-1")
    assert_bad_input(r, "smoothing")


def test_fill_nan_smoothing(c3d, tmp_path):
    out = tmp_path / "o.c3d"
    r = cli("fill", c3d, "-o", out, "--method", "woltring", "--smoothing", "nan")
    assert_bad_input(r, "smoothing")


def test_fill_woltring_long_missing_tail(tmp_path):
    rng = np.random.default_rng(0)
    n, seen = 1200, 200
    t = np.arange(n, dtype=float)
    a = np.stack([100 * np.sin(t / 20), 50 * np.cos(t / 15), 1000 + t], 1)
    a += rng.normal(0, 0.5, (n, 3))
    a[seen:] = np.nan
    a[100:105] = np.nan
    b = np.stack([10.0 + t, 50 * np.sin(t / 30), np.full(n, 900.0)], 1)
    path, out = tmp_path / "tail.trc", tmp_path / "o.trc"
    write(Trial(np.stack([a, b], 1), ["A", "B"], rate=100.0), path)
    r = cli("fill", path, "-o", out, "--method", "woltring", "--smoothing", "100")
    assert r.code == 0, r
    assert read(out).filled.sum() == 5


def test_fill_report_over_input(c3d, tmp_path):
    before = digest(c3d)
    r = cli("fill", c3d, "-o", tmp_path / "o.c3d", "--report", c3d)
    assert digest(c3d) == before
    assert_bad_input(r, c3d)


def test_fill_report_over_output(c3d, tmp_path):
    out = tmp_path / "o.c3d"
    r = cli("fill", c3d, "-o", out, "--report", out)
    assert r.code == 2 or read(out).n_frames == 40, r


def test_fill_report_folder_missing_leaves_nothing(c3d, tmp_path):
    out, report = tmp_path / "o.c3d", tmp_path / "nodir" / "r.json"
    assert_bad_input(cli("fill", c3d, "-o", out, "--report", report), report)
    assert not out.exists()


def test_fill_upper_case_c3d_output(c3d, tmp_path):
    out = tmp_path / "OUT.C3D"
    assert cli("fill", c3d, "-o", out).code == 0
    assert read(out).n_frames == 40 and leftovers(tmp_path) == []


def test_fill_absurd_coordinates_no_warning_on_stderr(trc, tmp_path):
    lines = _trc_text(trc)
    cells = lines[10].split("\t")
    cells[2] = "1e308"
    lines[10] = "\t".join(cells)
    path = tmp_path / "huge.trc"
    path.write_text("\n".join(lines) + "\n")
    r = cli("fill", path, "-o", tmp_path / "o.trc", subprocess_=True)
    assert "Warning" not in r.err, r
    assert r.code == 2 or len(r.lines) == 1, r


# -- eval fill ---------------------------------------------------------------------------
@pytest.fixture
def truth(tmp_path) -> Path:
    """A complete trial with the seed protocol's markers (LWRA RWRA LANK RANK)."""
    n = 400
    t = np.arange(n) / 100.0
    names = ["LWRA", "RWRA", "LANK", "RANK", "X1", "X2"]
    pos = np.stack(
        [
            np.stack(
                [100 * k + 50 * np.sin(t * (k + 1)), 30 * np.cos(t * (k + 2)), 1000 + 10 * t], -1
            )
            for k in range(len(names))
        ],
        1,
    )
    path = tmp_path / "truth.trc"
    write(Trial(pos, names, rate=100.0), path)
    return path


def _eval(truth, *more):
    return cli("eval", "fill", truth, "--methods", "linear", "--repeats", "2", *more)


def test_eval_fill_ok_json(truth, tmp_path):
    out = tmp_path / "e.json"
    r = _eval(truth, "--json", out)
    assert r.code == 0, r
    assert strict_json(out.read_text())["scenarios"]


def test_eval_fill_missing_file(tmp_path):
    path = tmp_path / "nothing.c3d"
    assert_bad_input(cli("eval", "fill", path), path)


def test_eval_fill_unknown_method(truth):
    r = cli("eval", "fill", truth, "--methods", "nope")
    assert_bad_input(r, "nope")


def test_eval_fill_json_folder_missing(truth, tmp_path):
    out = tmp_path / "nodir" / "e.json"
    assert_bad_input(_eval(truth, "--json", out), out)


def test_eval_fill_protocol_markers_missing_names_file(trc):
    assert_bad_input(cli("eval", "fill", trc, "--methods", "linear"), trc)


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_eval_fill_gap_seconds_not_finite(truth, value):
    assert_bad_input(_eval(truth, "--gap-seconds", value), "gap")


def test_eval_fill_negative_gap_frames(truth):
    assert_bad_input(_eval(truth, "--gap-frames", "-5"), "gap")


def test_eval_fill_zero_gap_frames(truth):
    assert_bad_input(_eval(truth, "--gap-frames", "0"), "gap")


def test_eval_fill_zero_repeats(truth):
    r = cli("eval", "fill", truth, "--methods", "linear", "--repeats", "0")
    assert_bad_input(r, "repeats")


def test_eval_fill_json_is_strict(truth, tmp_path):
    out = tmp_path / "e.json"
    r = cli(
        "eval",
        "fill",
        truth,
        "--methods",
        "rigid",
        "linear",
        "--repeats",
        "1",
        "--gap-frames",
        "5",
        "--json",
        out,
    )
    assert r.code == 0, r
    strict_json(out.read_text())


def test_eval_fill_json_over_input(truth):
    before = digest(truth)
    r = _eval(truth, "--json", truth)
    assert digest(truth) == before
    assert_bad_input(r, truth)


def test_eval_fill_plot_folder_missing(truth, tmp_path):
    out = tmp_path / "nodir" / "p.png"
    assert_bad_input(_eval(truth, "--plot", out), out)


def test_eval_fill_plot_unknown_suffix(truth, tmp_path):
    out = tmp_path / "p.xyz"
    assert_bad_input(_eval(truth, "--plot", out), out)


# -- real captures -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "rel",
    [
        "btkdata/Input/C3DSamples/c3d.org/sample06/MACsample.c3d",
        "btkdata/Input/C3DSamples/others/mocap36.c3d",
        "btkdata/Input/C3DSamples/c3d.org/sample13/Dance.c3d",
    ],
)
def test_real_unreadable_c3d(data, rel):
    path = data(rel)
    assert_bad_input(cli("info", path), path)


def test_real_info_json_strict(data):
    path = data("btkdata/Input/C3DSamples/c3d.org/sample28/dynamic.C3D")
    r = cli("info", "--json", path)
    assert r.code == 0, r
    assert strict_json(r.out)["frames"] == 296


def test_real_template_links_not_in_data(data, tmp_path):
    trial = data("ezc3d-testFiles/Qualisys.c3d")
    links = data("libmocap/box.mars")
    out = tmp_path / "o.toml"
    assert_bad_input(cli("template", "build", trial, "-o", out, "--links", links), trial)
    assert not out.exists()


def test_real_fill_upper_case_output(data, tmp_path):
    path = data("btkdata/Input/C3DSamples/c3d.org/sample28/dynamic.C3D")
    out = tmp_path / "dynamic_filled.C3D"
    assert cli("fill", path, "-o", out).code == 0
    assert read(out).n_frames == 296 and leftovers(tmp_path) == []


def test_real_fill_does_not_crash(data, tmp_path):
    path = data("kineticstoolkit/data/c3d_test_suite/others/duplicate_labels.c3d")
    r = cli("fill", path, "-o", tmp_path / "filled.c3d")
    assert "Traceback" not in r.err and r.code in (0, 2), r
