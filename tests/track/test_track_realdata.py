"""Labeling real captures with the real identification (skipped without ../shared/data)."""

import numpy as np

from mocapkit.evaluate.labeling import evaluate_labeling
from mocapkit.io import read, read_frames
from mocapkit.template import build_template, read_seed_links
from mocapkit.track import detect_swaps, label
from mocapkit.trial import PointCloudSequence

COTEX = "graph-matching-cortex/input/Cotex/"


def test_eight_rigid_boards(data):
    seq = read_frames(data(COTEX + "8Board1.txt"), rate=100.0)
    seq = PointCloudSequence.from_frames([seq.frame(f) for f in range(400)], rate=100.0)
    templates = read_seed_links(data(COTEX + "8Board_marker_templates.txt"))
    res = label(seq, templates)
    a = res.assigned >= 0
    # reference poses learned for all 8 boards make single-link markers findable: every
    # board whole in all frames but the first (39 points that are not the boards)
    assert len(res.stats["reference_learned"]) == 8
    for slots in res.instances:
        assert a[:, slots].all(axis=1).mean() >= 0.995
    assert np.mean(res.labels >= 0) >= 0.99
    assert detect_swaps(res.assigned, seq.points, res.instances, jump=40.0) == []


def test_walk_with_ghosts_and_occlusions(data):
    truth = read(data("btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"))
    templates = build_template(truth)
    runs = [evaluate_labeling(truth, templates, ghosts=3, drop=5, seed=s) for s in range(3)]
    # pooled over three corruptions (one starts from a left/right-confused identification)
    assert np.mean([r["accuracy"] for r in runs]) >= 0.98
    assert np.mean([r["wrong_rate"] for r in runs]) <= 0.01
    assert max(r["accuracy"] for r in runs) >= 0.995
