"""`mocapkit live` labels as the batch forward pass does, frame for frame."""

from __future__ import annotations

import json

import numpy as np
from live_testutil import PIG_GHOSTS, forward_only, wire_sequence

from mocapkit.cli import main
from mocapkit.io import read, write
from mocapkit.live import FileSource, QtmSource, ReplayServer, run_live
from mocapkit.template import build_template, write_template


def test_live_equals_forward_only_labeling(synthetic):
    trial, templates = synthetic
    with ReplayServer(trial, port=0) as server:
        # (a queue long enough that a busy test machine drops nothing)
        res = run_live(QtmSource("127.0.0.1", server.port), templates, queue_size=10**5)
        sent = wire_sequence(server)
    assert res.reason == "end_of_stream" and res.error is None
    assert res.frames_received == res.frames_labeled == trial.n_frames
    assert res.frames_dropped == 0
    live = res.label_result()
    np.testing.assert_array_equal(live.sequence.points, sent.points)
    np.testing.assert_array_equal(live.sequence.offsets, sent.offsets)
    batch = forward_only(sent, templates)
    assert live.names == batch.names
    np.testing.assert_array_equal(live.labels, batch.labels)
    assert np.mean(live.labels >= 0) > 0.8
    lat = res.report()["latency_ms"]
    assert lat["frames"] == trial.n_frames and 0 < lat["p50"] <= lat["p99"] <= lat["max"]


def test_live_command_on_a_real_capture(data, tmp_path):
    """Live labels of a real walk with 9 unlabeled trajectories, written by -o, equal
    forward-only batch labeling of the frames replay sent, label for label."""
    trial = read(data(PIG_GHOSTS))
    templates = build_template(trial)
    tpath, out, rep = tmp_path / "t.toml", tmp_path / "live.c3d", tmp_path / "r.json"
    write_template(templates, tpath)
    with ReplayServer(trial, port=0) as server:
        code = main(
            [
                "live",
                f"qtm://127.0.0.1:{server.port}",
                "-t",
                str(tpath),
                "-o",
                str(out),
                "--report",
                str(rep),
                "--queue",
                "100000",
            ]
        )
        sent = wire_sequence(server)
    assert code == 0
    report = json.loads(rep.read_text())
    assert report["frames_received"] == report["frames_labeled"] == sent.n_frames
    assert report["frames_dropped"] == 0 and report["end"] == "end_of_stream"
    assert set(report["latency_ms"]) >= {"p50", "p95", "p99", "max"}
    # the same template as the command read back, in the data's units
    batch = forward_only(sent, [t for t in read_templates(tpath)])
    got = read(out)
    names = batch.names
    assert got.labels[: len(names)] == names
    np.testing.assert_array_equal(got.positions[:, : len(names)], batch.positions)
    assert got.first_frame == trial.first_frame and got.rate == trial.rate
    # every point sent is in the output, labeled or as its QTM trajectory
    assert np.count_nonzero(~got.missing) == len(sent.points)
    assert all(s.startswith("*") for s in got.labels[len(names) :])
    assert report["labeled_points"] == int(np.count_nonzero(batch.labels >= 0))
    assert np.mean(batch.labels >= 0) > 0.5  # a real comparison: most points labeled


def read_templates(path):
    from mocapkit.template import read_template

    return read_template(path)


def test_file_source_as_fast_as_the_labeler(synthetic, tmp_path):
    trial, templates = synthetic
    path = tmp_path / "capture.trc"
    write(trial, path)
    res = run_live(FileSource(str(path), speed=0), templates)
    assert res.frames_dropped == 0 and res.frames_labeled == trial.n_frames
    live = res.label_result()
    np.testing.assert_array_equal(live.labels, forward_only(live.sequence, templates).labels)


def test_frames_limit_stops_early(synthetic, tmp_path, capsys):
    trial, templates = synthetic
    tpath, out, rep = tmp_path / "t.toml", tmp_path / "first.trc", tmp_path / "r.json"
    write_template(templates, tpath)
    with ReplayServer(trial, port=0, rate=400) as server:
        assert (
            main(
                [
                    "live",
                    f"qtm://127.0.0.1:{server.port}",
                    "-t",
                    str(tpath),
                    "--frames",
                    "50",
                    "-o",
                    str(out),
                    "--report",
                    str(rep),
                ]
            )
            == 0
        )
    report = json.loads(rep.read_text())
    assert report["frames_labeled"] == 50 and report["end"] == "frames"
    # frames dropped while the labeler was behind keep their points, unlabeled
    assert read(out).n_frames == 50 + report["frames_dropped"]
    assert "--frames reached" in capsys.readouterr().err
