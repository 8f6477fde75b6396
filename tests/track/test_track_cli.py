"""`mocapkit label` and `mocapkit eval label` (identification by ground truth)."""

import json

import numpy as np
import pytest
from track_helpers import segment_template

from mocapkit.cli import main
from mocapkit.evaluate.labeling import corrupt
from mocapkit.io import read, write
from mocapkit.template import write_template


@pytest.fixture
def files(tmp_path, make_trial, truth_identify):
    trial = make_trial(150, 100.0, seed=11, n_segments=4, markers_per_segment=5)
    tpl = segment_template(trial)
    truth_identify([(trial, 0, 0)])
    case = corrupt(trial, [tpl], ghosts=2, drop=2, mode="fragment", seed=3)
    raw = tmp_path / "raw.trc"
    write(case.data, raw)
    labeled = tmp_path / "truth.trc"
    write(trial, labeled)
    tpath = tmp_path / "body.toml"
    write_template([tpl], tpath)
    return case, tpl, raw, labeled, tpath, tmp_path


def test_label_command(files, capsys):
    case, tpl, raw, _, tpath, tmp = files
    out, rep = tmp / "out.trc", tmp / "rep.json"
    assert main(["label", str(raw), "-t", str(tpath), "-o", str(out), "--report", str(rep)]) == 0
    res = read(out)
    assert res.labels[: tpl.n_markers] == tpl.marker_names
    assert all(s.startswith("*") for s in res.labels[tpl.n_markers :])
    src = read(raw)
    assert np.count_nonzero(~res.missing) == np.count_nonzero(~src.missing)  # nothing lost
    report = json.loads(rep.read_text())
    for key in ("rf", "labeled_fraction", "swaps_repaired", "fps", "frame_flags"):
        assert key in report
    assert set(report["labeled_fraction"]) == set(tpl.marker_names)
    assert report["labeled_points"] >= 0.99 * np.count_nonzero(case.truth >= 0)
    assert "RF" in capsys.readouterr().err
    assert res.log[-1]["step"] == "label"


def test_eval_label_command(files, capsys):
    _, _, _, labeled, tpath, tmp = files
    js = tmp / "eval.json"
    assert (
        main(
            [
                "eval",
                "label",
                str(labeled),
                "-t",
                str(tpath),
                "--ghosts",
                "3",
                "--drop",
                "4",
                "--seed",
                "2",
                "--json",
                str(js),
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["accuracy"] >= 0.98 and result["wrong_rate"] <= 0.005
    assert json.loads(js.read_text())["rf"] == result["rf"]


def test_label_bad_input(files, capsys):
    _, _, raw, _, _, tmp = files
    names_only = tmp / "names.toml"
    names_only.write_text('[[template]]\nname = "x"\nmarkers = ["a", "b"]\n')
    code = main(["label", str(raw), "-t", str(names_only), "-o", str(tmp / "o.trc")])
    assert code == 2
    assert "mocapkit label" in capsys.readouterr().err
