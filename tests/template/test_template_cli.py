"""`mocapkit template build|show|convert`."""

from __future__ import annotations

import json

from mocapkit.cli import main
from mocapkit.io import write
from mocapkit.template import read_template


def test_build_show_convert(make_trial, tmp_path, capsys):
    trial = make_trial(n_frames=150)
    write(trial, tmp_path / "walk.trc")
    out = tmp_path / "walk.toml"
    assert (
        main(
            [
                "template",
                "build",
                str(tmp_path / "walk.trc"),
                "-o",
                str(out),
                "--stretch",
                "4",
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    (t,) = read_template(out)
    assert t.tolerance == 4.0 and t.n_markers == 20
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["templates"][0]["acceptance"]["rate"] == 1.0
    capsys.readouterr()
    assert main(["template", "show", str(out)]) == 0
    text = capsys.readouterr().out
    assert "20 markers" in text and "absolute" in text and "chain 1:" in text
    assert main(["template", "show", str(out), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)["templates"][0]
    assert shown["n_links"] == len(t.links) and shown["tolerance_mode"] == "absolute"
    assert main(["template", "convert", str(out), str(tmp_path / "walk.mars")]) == 0
    (m,) = read_template(tmp_path / "walk.mars")
    assert m.marker_names == t.marker_names and len(m.links) == len(t.links)


def test_show_reports_board_symmetries(data, capsys):
    path = data("graph-matching-cortex/input/Cotex/8Board_marker_templates.txt")
    assert main(["template", "show", str(path), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)["templates"]
    assert [t["name"] for t in shown if t["symmetries"]] == ["Board4_1", "Board5_4"]


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.mars"
    bad.write_text(
        "[Markers]\n1, a, 0, 0, 0, 0\n2, b, 0, 0, 0, 0\n[Linkages]\nLink, 0, 0, 2 1, 9, 5, 0.15\n"
    )
    assert main(["template", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "bad.mars" in err and "line 5" in err and "min 9" in err
    assert main(["template", "convert", str(bad), str(tmp_path / "x.toml")]) == 2
    assert not (tmp_path / "x.toml").exists()


def test_show_plot_writes_an_image(make_trial, tmp_path):
    trial = make_trial(n_frames=60)
    write(trial, tmp_path / "walk.trc")
    out = tmp_path / "walk.toml"
    assert main(["template", "build", str(tmp_path / "walk.trc"), "-o", str(out)]) == 0
    png = tmp_path / "walk.png"
    assert main(["template", "show", str(out), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
