"""The player page's content, without a browser: embedded data, size, decimation, up axis
and the command line."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

import mocapkit.io
from mocapkit.trial import Trial
from mocapkit.view import MAX_PAGE_BYTES, page_bytes, write_view

PIG = "btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF_N18.c3d"


def _blob(text: str, name: str) -> bytes:
    m = re.search(rf'id="{name}">([^<]*)</script>', text)
    assert m, name
    return base64.b64decode(m.group(1))


def _meta(text: str) -> dict:
    body = re.search(r'id="mk-meta">(.*?)</script>', text, re.S).group(1)
    return json.loads(body.replace("<\\/", "</"))


def test_page_holds_the_trial_as_float32(body_trial, tmp_path):
    t = body_trial.copy()
    t.positions[10:20, 3] = np.nan
    t.positions[30:33, 5] = 1.0
    t.filled[30:33, 5] = True
    page = tmp_path / "p.html"
    write_view(t, page)
    text = page.read_text()
    pos = np.frombuffer(_blob(text, "mk-pos"), dtype="<f4").reshape(t.n_frames, t.n_markers, 3)
    np.testing.assert_array_equal(pos, t.positions.astype(np.float32))
    status = np.frombuffer(_blob(text, "mk-status"), dtype=np.uint8).reshape(pos.shape[:2])
    assert (status[10:20, 3] == 0).all() and (status[30:33, 5] == 2).all()
    assert (status == 1).sum() == t.n_frames * t.n_markers - 13
    meta = _meta(text)
    assert meta["labels"] == t.labels and len(meta["links"]) > 0
    assert len(set(meta["colours"])) > 1


def test_page_makes_no_request_by_construction(body_trial, tmp_path):
    page = tmp_path / "p.html"
    write_view(body_trial, page)
    text = page.read_text()
    assert not re.search(r"(src|href)\s*=\s*['\"]?(https?:)?//", text)
    assert "http://" not in text and "https://" not in text
    assert "default-src 'none'" in text  # the browser is told to fetch nothing


def test_labels_cannot_close_the_script(tmp_path):
    pos = np.random.default_rng(0).normal(size=(20, 2, 3)) * 100
    t = Trial(pos, ["A</script><b>", "B"], rate=100)
    page = tmp_path / "p.html"
    write_view(t, page)
    assert _meta(page.read_text())["labels"][0] == "A</script><b>"


def test_one_minute_of_60_markers_at_120hz_fits(tmp_path, make_trial):
    t = make_trial(n_frames=7200, rate=120.0, n_segments=15, markers_per_segment=4)
    assert t.n_markers == 60
    page = tmp_path / "min.html"
    scene = write_view(t, page)
    size = page.stat().st_size
    assert scene.meta["every"] == 1
    assert size <= MAX_PAGE_BYTES
    assert abs(size - page_bytes(7200, 60)) < 0.02 * size


def test_longer_trials_are_decimated_and_say_so(body_trial, tmp_path):
    page = tmp_path / "p.html"
    limit = page_bytes(100, body_trial.n_markers)
    scene = write_view(body_trial, page, max_bytes=limit)
    assert scene.meta["every"] == 3 and scene.meta["frames"] == 100
    assert page.stat().st_size <= limit
    assert "Every 3th frame is shown to keep the page under 15 MB" in page.read_text()


def test_every_and_frames(body_trial, tmp_path):
    scene = write_view(body_trial, tmp_path / "p.html", start=50, stop=150, every=4)
    assert scene.rows.tolist() == list(range(50, 150, 4))
    assert scene.meta["rows_start"] == 50 and scene.meta["every"] == 4


def test_up_axis_from_y_screen_and_override(data, tmp_path):
    trial = mocapkit.io.read(data(PIG))
    scene = write_view(trial, tmp_path / "p.html")
    assert (scene.meta["up_axis"], scene.meta["up_sign"]) == (2, 1)  # Y_SCREEN +Z
    assert any("POINT:Y_SCREEN" in n for n in scene.notes)
    scene = write_view(trial, tmp_path / "p.html", up="-y")
    assert (scene.meta["up_axis"], scene.meta["up_sign"]) == (1, -1)


def test_up_axis_guessed_for_a_tall_body(body_trial, tmp_path):
    t = body_trial.copy()
    t.positions = t.positions[..., [2, 0, 1]].copy()  # the body now stands along X
    scene = write_view(t, tmp_path / "p.html")
    assert scene.meta["up_axis"] == 0 and any("guessed" in n for n in scene.notes)


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "mocapkit.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_cli_view(data, tmp_path):
    src = data(PIG)
    before = src.read_bytes()
    out = tmp_path / "pig.html"
    res = _cli("view", src, "-o", out, "--every", "2", "--frames", "10:200")
    assert res.returncode == 0, res.stderr
    assert out.exists() and "wrote" in res.stderr
    assert _meta(out.read_text())["frames"] == len(range(10, 200, 2))
    assert src.read_bytes() == before


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--frames", "9:3"], "--frames"),
        (["--every", "0"], "--every"),
        (["--up", "w"], "up axis"),
    ],
)
def test_cli_view_bad_options(body_trial, tmp_path, args, needle):
    src = tmp_path / "t.trc"
    mocapkit.io.write(body_trial, src)
    res = _cli("view", src, "-o", tmp_path / "o.html", *args)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and needle in res.stderr
    assert not (tmp_path / "o.html").exists()


def test_cli_view_bad_input(tmp_path):
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"not a c3d" * 100)
    res = _cli("view", bad, "-o", tmp_path / "o.html")
    assert res.returncode == 2 and "bad.c3d" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = _cli("view", bad, "-o", tmp_path / "missing" / "o.html")
    assert res.returncode == 2
