"""`mocapkit train`: arguments, template chains, outputs and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from lstm_testutil import body_chains, make_body_trial

from mocapkit.cli import main
from mocapkit.fill.lstm import load_model

FAST = [
    "--width",
    "8",
    "--depth",
    "1",
    "--rate",
    "50",
    "--chunk",
    "32",
    "--window",
    "64",
    "--batch",
    "2",
    "--steps",
    "2",
    "--eval-every",
    "2",
    "--threads",
    "1",
]


@pytest.fixture
def body_files(tmp_path):
    from mocapkit.io import write
    from mocapkit.template import Marker, Template, write_template

    trial = make_body_trial(200, rate=100.0, seed=4, n_segments=3, markers_per_segment=3)
    data = tmp_path / "body.trc"
    write(trial, data)
    tpl = Template(
        "body",
        [Marker(m) for m in trial.stripped_labels],
        chains=body_chains(),
        rigid_groups=[["S0M0", "S0M1", "S0M2"]],
    )
    template = tmp_path / "body.toml"
    write_template(tpl, template)
    return data, template


def test_train_with_a_template(body_files, tmp_path, capsys):
    data, template = body_files
    out = tmp_path / "model"
    report = tmp_path / "train.json"
    rc = main(
        [
            "train",
            str(data),
            "--template",
            str(template),
            "--model",
            "lstm",
            "-o",
            str(out),
            "--report",
            str(report),
            *FAST,
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 2 and summary["stopped"] == "max_steps"
    model = load_model(out)
    assert model.name == "lstm" and not model.config["net"]["bidirectional"]
    assert model.config["centre_markers"] == ["S0M0", "S0M1", "S0M2"]
    assert json.loads(report.read_text())["steps"] == 2
    assert {p.name for p in out.iterdir()} >= {"config.json", "model.pt", "checkpoint.pt"}


def test_train_without_template_needs_the_cmu_set(body_files, tmp_path, capsys):
    data, _ = body_files
    rc = main(["train", str(data), "-o", str(tmp_path / "m"), *FAST])
    assert rc == 2
    assert "lacks markers" in capsys.readouterr().err


def test_train_bad_template_and_missing_data(body_files, tmp_path, capsys):
    from mocapkit.template import Marker, Template, write_template

    data, _ = body_files
    flat = tmp_path / "flat.toml"
    write_template(Template("flat", [Marker("S0M0")]), flat)
    assert (
        main(["train", str(data), "--template", str(flat), "-o", str(tmp_path / "m"), *FAST]) == 2
    )
    assert "defines no bone chains" in capsys.readouterr().err
    assert main(["train", str(tmp_path / "none.c3d"), "-o", str(tmp_path / "m"), *FAST]) == 2
    assert "none.c3d" in capsys.readouterr().err


def test_train_cmu_default_marker_set_on_real_data(data, tmp_path, capsys):
    path = data("nimblephysics/data/c3d/cmu_02_05.c3d")
    out = tmp_path / "cmu"
    assert main(["train", str(path), "--model", "raw-lstm", "-o", str(out), *FAST]) == 0
    model = load_model(out)
    assert len(model.markers) == 41 and model.config["representation"] == "raw"
    split = model.config["training"]["split"][0]
    assert split["frames"] == 1854 and split["test"] == [1483, 1854]
    assert np.isfinite(model.config["training"]["val_rmse_mm"])


def test_eval_fill_takes_the_learned_models_in_a_method_list(data, tmp_path):
    """`--methods ... bilstm` names a shipped model: it is registered like the default
    list's learned methods (it used to be an unknown method)."""
    from mocapkit.io import read, write

    trial = read(data("nimblephysics/data/c3d/cmu_02_05.c3d"))
    clip = trial.copy()
    clip.positions = np.ascontiguousarray(trial.positions[:600])
    clip.filled = trial.filled[:600].copy()
    clip.residuals = None
    write(clip, tmp_path / "clip.trc")
    report = tmp_path / "eval.json"
    # a fresh process: in this one the LSTM module is imported (and registered) already
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "mocapkit.cli",
            "eval",
            "fill",
            str(tmp_path / "clip.trc"),
            "--methods",
            "spline",
            "bilstm",
            "--repeats",
            "2",
            "--json",
            str(report),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(report.read_text())
    assert result["methods"] == ["spline", "bilstm"]
    long = [sc for sc in result["scenarios"] if sc["gap_frames"] >= 100]
    assert long and all(
        sc["results"]["bilstm"]["rmse_cm"] < sc["results"]["spline"]["rmse_cm"] for sc in long
    )
    assert "bilstm" in run.stdout
