"""``mocapkit fill`` and ``mocapkit eval fill`` on files, and real captures."""

import json

import numpy as np
import pytest
from fill_testutil import with_gaps

from mocapkit.cli import main
from mocapkit.fill import fill
from mocapkit.io import read, write


def test_fill_cli_writes_the_filled_file_and_report(tmp_path, body_trial, capsys):
    trial, mask = with_gaps(body_trial, [(1, 50, 8), (6, 100, 60)])
    src, dst, rep = tmp_path / "in.trc", tmp_path / "out.trc", tmp_path / "r.json"
    write(trial, src)
    assert (
        main(
            [
                "fill",
                str(src),
                "-o",
                str(dst),
                "--method",
                "auto",
                "--max-gap",
                "30",
                "--report",
                str(rep),
            ]
        )
        == 0
    )
    out = read(dst)
    assert not out.missing[:, 1].any() and out.missing[100:160, 6].all()
    assert out.filled[50:58, 1].all() and out.filled.sum() == 8
    report = json.loads(rep.read_text())
    assert report["gaps_filled"] == 1 and report["left"][0]["label"] == "S1M2"
    assert "left 1" in capsys.readouterr().err


def test_fill_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "x.trc"
    bad.write_text("not a trc file\n")
    assert main(["fill", str(bad), "-o", str(tmp_path / "o.trc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mocapkit fill:")


def test_eval_fill_cli_json_and_plot(tmp_path, fill_cmu_like):
    src = tmp_path / "truth.trc"
    write(fill_cmu_like, src)
    js, png = tmp_path / "e.json", tmp_path / "e.png"
    assert (
        main(
            [
                "eval",
                "fill",
                str(src),
                "--protocol",
                "random",
                "--gap-seconds",
                "0.1",
                "--methods",
                "linear",
                "spline",
                "--json",
                str(js),
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    res = json.loads(js.read_text())
    sc = res["scenarios"][0]
    assert sc["gap_frames"] == 12 and set(sc["results"]) == {"linear", "spline"}
    assert sc["results"]["spline"]["rmse_cm"] < sc["results"]["linear"]["rmse_cm"]
    assert png.stat().st_size > 1000


def test_tennis_serve_real_gaps_against_the_complete_file(data):
    truth = read(data("kineticstoolkit/data/kinematics_tennis_serve.c3d"))
    holes = read(data("kineticstoolkit/data/kinematics_tennis_serve_nan.c3d"))
    mask = holes.missing & ~truth.missing
    assert mask.sum() > 100
    err = {}
    for method in ("linear", "spline", "auto"):
        out, report = fill(holes, method=method)
        assert np.array_equal(out.positions[~holes.missing], holes.positions[~holes.missing])
        got = out.positions[mask]
        ok = np.isfinite(got).all(axis=1)
        err[method] = np.sqrt(np.mean(np.sum((got[ok] - truth.positions[mask][ok]) ** 2, 1)))
    assert err["auto"] < err["linear"]
    assert err["auto"] <= 1.05 * err["spline"]


def test_cmu_long_gap_auto_beats_pca(data):
    truth = read(data("nimblephysics/data/c3d/cmu_02_05.c3d"))
    m = [truth.index("LWRA"), truth.index("RANK")]
    trial, mask = with_gaps(truth, [(m[0], 400, 200), (m[1], 1000, 200)])
    mask &= ~truth.missing
    err = {}
    for method in ("pca", "auto"):
        out, _ = fill(trial, method=method, lstm=False)
        err[method] = np.sqrt(
            np.mean(np.sum((out.positions[mask] - truth.positions[mask]) ** 2, axis=1))
        )
    assert err["auto"] < err["pca"] < 100.0  # mm


@pytest.mark.parametrize("method", ["woltring", "pattern", "rigid"])
def test_methods_on_real_flicker(data, method):
    trial = read(data("btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF_N18.c3d"))
    out, report = fill(trial, method=method, max_gap=40)
    assert np.array_equal(out.positions[~trial.missing], trial.positions[~trial.missing])
    assert report["gaps_filled"] > 0 and out.filled.sum() == report["samples_filled"]
