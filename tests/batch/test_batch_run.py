"""`mocapkit.batch.run` on a real 2-process LocalCluster: outputs equal `mocapkit label`
then `mocapkit fill`, a broken file is recorded while the others finish, reruns skip,
`force` redoes, and batch.json is strict JSON."""

from __future__ import annotations

import json

import pytest
from batch_testutil import assert_same_file, data_file

from mocapkit.batch import BATCH_JSON, run
from mocapkit.cli import main


def _single(inp, out, tmp, label_args, fill_args):
    """`mocapkit label` then `mocapkit fill`, as a user would type them."""
    labeled = tmp / f"labeled{out.suffix}"
    assert main(["label", str(inp), "-o", str(labeled), *label_args]) == 0
    assert main(["fill", str(labeled), "-o", str(out), *fill_args]) == 0
    return out


def test_outputs_equal_single_commands_and_broken_is_recorded(client, study, tmp_path):
    raw, tpl = study / "raw", study / "body.toml"
    res = run([raw], study / "out", label={"template": [str(tpl)]}, client=client, progress=False)
    by_name = {r.input.rsplit("/", 1)[1]: r for r in res.trials}
    assert [r.status for r in res.trials] == ["done", "done", "failed"]  # input order
    broken = by_name["broken.c3d"]
    assert "broken.c3d" in broken.error and "\n" not in broken.error
    assert res.exit_code == 1 and res.summary.failed == 1 and res.summary.done == 2
    # the layout is mirrored, each output keeps its input's suffix
    assert by_name["a.c3d"].output == str(study / "out" / "a.c3d")
    assert by_name["b.trc"].output == str(study / "out" / "s1" / "b.trc")
    for name, rel in (("a.c3d", "a.c3d"), ("b.trc", "s1/b.trc")):
        single = _single(raw / rel, tmp_path / name, tmp_path, ["-t", str(tpl)], [])
        assert_same_file(study / "out" / rel, single)
        rec = by_name[name]
        assert rec.label.points > 0 and rec.label.labeled_points > 0
        assert rec.fill.gaps_filled + rec.fill.gaps_left == rec.fill.gaps > 0
    doc = json.loads((study / "out" / BATCH_JSON).read_text())  # strict JSON
    assert doc["summary"]["done"] == 2 and len(doc["trials"]) == 3
    assert {t["status"] for t in doc["trials"]} == {"done", "failed"}
    assert all(set(t) >= {"input", "output", "status", "error", "seconds"} for t in doc["trials"])


def test_rerun_skips_force_redoes_changes_redo(client, study):
    raw, tpl, out = study / "raw", study / "body.toml", study / "out"
    opts = dict(
        label={"template": [str(tpl)]}, fill={"method": "spline"}, client=client, progress=False
    )
    inputs = [raw / "a.c3d", raw / "s1" / "b.trc"]
    first = run(inputs, out, **opts)
    assert [r.status for r in first.trials] == ["done", "done"] and first.exit_code == 0
    mtimes = [(out / p).stat().st_mtime_ns for p in ("a.c3d", "s1/b.trc")]
    again = run(inputs, out, **opts)
    assert [r.status for r in again.trials] == ["skipped", "skipped"]
    assert again.trials[0].label == first.trials[0].label  # figures carried over
    assert [(out / p).stat().st_mtime_ns for p in ("a.c3d", "s1/b.trc")] == mtimes
    forced = run(inputs, out, force=True, **opts)
    assert [r.status for r in forced.trials] == ["done", "done"]
    # another option, or another input, is redone; the rest still skipped
    (raw / "s1" / "b.trc").write_text((raw / "s1" / "b.trc").read_text() + "\n")
    changed = run(inputs, out, **{**opts, "fill": {"method": "linear"}})
    assert [r.status for r in changed.trials] == ["done", "done"]
    (raw / "s1" / "b.trc").write_text((raw / "s1" / "b.trc").read_text() + "\n")
    changed = run(inputs, out, **{**opts, "fill": {"method": "linear"}})
    assert [r.status for r in changed.trials] == ["skipped", "done"]
    (out / "a.c3d").unlink()  # a missing output is redone
    assert run(inputs, out, **{**opts, "fill": {"method": "linear"}}).trials[0].status == "done"


def test_real_captures_with_manifest_equal_single_commands(client, tmp_path):
    c3d = data_file("btkdata/Input/C3DSamples/PiG/PiG_Motion3_FF_N18.c3d")
    trc = data_file("btkdata/Input/TRCSamples/Res16bits.trc")
    # each trial's template is learned from itself (a labeled file given to -t)
    manifest = tmp_path / "study.toml"
    manifest.write_text(
        f'inputs = ["{c3d}", "{trc}"]\n'
        f'[trial."C3DSamples/PiG/{c3d.name}"]\ntemplate = ["{c3d}"]\n'
        f'[trial."TRCSamples/{trc.name}"]\ntemplate = ["{trc}"]\n'
    )
    res = run(None, tmp_path / "out", manifest=manifest, client=client, progress=False)
    assert [r.status for r in res.trials] == ["done", "done"], res.trials
    for src, rel in ((c3d, f"C3DSamples/PiG/{c3d.name}"), (trc, f"TRCSamples/{trc.name}")):
        single = _single(src, tmp_path / src.name, tmp_path, ["-t", str(src)], [])
        assert_same_file(tmp_path / "out" / rel, single)
    assert res.trials[0].label.rf == pytest.approx(1.0)
    assert res.trials[0].fill.gaps > 0
