"""Identification on real captures (skipped when ../shared/data is absent)."""

from __future__ import annotations

import numpy as np
import pytest

from _data import data_file
from mocapkit._backend import core
from mocapkit.identify import Matcher, estimate_reference, rigid_align
from mocapkit.io import read, read_pointcloud
from mocapkit.template import build_template, read_seed_links, template_columns
from mocapkit.trial import PointCloudSequence

BOARDS = "graph-matching-cortex/input/Cotex/"


def _key(res):
    return (
        [
            (m.template, m.instance, m.indices.tolist(), m.residual, sorted(m.flags))
            for m in res.instances
        ],
        res.nodes,
        sorted(res.flags),
    )


@pytest.fixture(scope="module")
def boards():
    seq = read_pointcloud(data_file(BOARDS + "8Board1.txt"))
    seed = read_seed_links(data_file(BOARDS + "8Board_marker_templates.txt"), tolerance=3.0)
    return seq, seed, estimate_reference(seq, seed, n_frames=200)


def test_eight_boards_all_found_without_label_swaps(boards):
    seq, _, learned = boards
    frames = PointCloudSequence(
        seq.points[seq.offsets[200] : seq.offsets[600]], seq.offsets[200:601] - seq.offsets[200]
    )
    res = Matcher(learned).identify_sequence(frames)
    found = np.array(
        [[any(m.template == t for m in r.instances) for t in range(8)] for r in res.frames]
    )
    assert found.all(axis=1).mean() >= 0.99
    # label swaps: a board's markers must follow one rigid motion from frame to frame
    for t, tpl in enumerate(learned):
        x = np.full((frames.n_frames, tpl.n_markers, 3), np.nan)
        for f, r in enumerate(res.frames):
            for m in r.of(t):
                ok = m.indices >= 0
                x[f, ok] = frames.frame(f)[m.indices[ok]]
        for f in range(frames.n_frames - 1):
            both = np.isfinite(x[f]).all(axis=1) & np.isfinite(x[f + 1]).all(axis=1)
            if both.sum() >= 3:
                R, t_ = rigid_align(x[f, both], x[f + 1, both])
                assert np.linalg.norm(x[f, both] @ R.T + t_ - x[f + 1, both], axis=1).max() < 20


def test_eight_boards_core_matches_reference(boards):
    if core() is None:
        pytest.skip("C++ core not built")
    seq, seed, learned = boards
    for templates in (seed, learned):
        m = Matcher(templates)
        for f in range(0, 2400, 300):
            assert _key(m.identify(seq.frame(f))) == _key(m.identify(seq.frame(f), use_core=False))


def test_body_trial_relabeled_after_stripping(data):
    trial = read(data("btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"))
    tpl = build_template(trial)[0]
    x = trial.positions[:, template_columns(tpl, trial)]
    rng = np.random.default_rng(0)
    matcher = Matcher([tpl])
    correct = wrong = present = 0
    for f in range(0, trial.n_frames, 16):
        present_f = np.flatnonzero(np.isfinite(x[f]).all(axis=1))
        keep = np.sort(rng.choice(present_f, present_f.size - 2, replace=False))
        lo, hi = x[f, keep].min(axis=0), x[f, keep].max(axis=0)
        pts = np.concatenate([x[f, keep], rng.uniform(lo, hi, (3, 3))])
        truth = np.concatenate([keep, [-1, -1, -1]])
        perm = rng.permutation(len(pts))
        pts, truth = pts[perm], truth[perm]
        res = matcher.identify(pts)
        if core() is not None:
            assert _key(res) == _key(matcher.identify(pts, use_core=False))
        present += len(keep)
        for m in res.instances:
            got = m.indices >= 0
            hit = truth[m.indices[got]] == np.flatnonzero(got)
            correct += hit.sum()
            wrong += (~hit).sum()
    assert correct / present >= 0.95
    assert wrong / (correct + wrong) <= 0.01


def test_body_ambiguity_unlabels_instead_of_swapping(data):
    # tennis serve: the wrist bar markers (RWRA/RWRB) and hands articulate widely, so the
    # learned link ranges alone cannot always tell neighbours apart
    trial = read(data("kineticstoolkit/data/kinematics_tennis_serve.c3d"))
    tpl = build_template(trial, degree=8)[0]
    x = trial.positions[:, template_columns(tpl, trial)]
    rng = np.random.default_rng(3)
    matcher, guesser = Matcher([tpl]), Matcher([tpl], ambiguity=None)
    counts = {"ambiguous": 0, "wrong": 0, "wrong_guess": 0, "labels": 0}
    for f in range(0, trial.n_frames, max(1, trial.n_frames // 16)):
        present_f = np.flatnonzero(np.isfinite(x[f]).all(axis=1))
        keep = np.sort(rng.choice(present_f, present_f.size - 5, replace=False))
        lo, hi = x[f, keep].min(axis=0) - 200, x[f, keep].max(axis=0) + 200
        pts = np.concatenate([x[f, keep], rng.uniform(lo, hi, (3, 3))])
        truth = np.concatenate([keep, [-1, -1, -1]])
        res = matcher.identify(pts)
        if core() is not None:
            assert _key(res) == _key(matcher.identify(pts, use_core=False))
        for m in res.instances:
            got = m.indices >= 0
            counts["wrong"] += int((truth[m.indices[got]] != np.flatnonzero(got)).sum())
            counts["labels"] += int(got.sum())
            counts["ambiguous"] += "ambiguous" in m.flags
            assert m.n_found == int(got.sum())
        for m in guesser.identify(pts).instances:
            got = m.indices >= 0
            counts["wrong_guess"] += int((truth[m.indices[got]] != np.flatnonzero(got)).sum())
    assert counts["ambiguous"] > 0  # the check really ran on these frames
    assert counts["wrong"] <= counts["wrong_guess"]
    assert counts["wrong"] / counts["labels"] <= 0.005


def test_body_five_dropped_markers_within_the_budget(data):
    # most-constrained-first ordering: body frames with 5 markers dropped and ghosts are
    # solved well inside the node budget (the static order needed 399k nodes on these 13
    # frames, 131k on the worst; the dynamic one 160k and 39k; with the candidates of each
    # level of the deepening narrowed to all but `limit` links, 90k and 18k)
    trial = read(data("auto-marker-label/data/transfer_learning_data/KneeltoProne01.c3d"))
    tpl = build_template(trial, degree=8)[0]
    x = trial.positions[:, template_columns(tpl, trial)]
    scale = 1000.0 if trial.units == "m" else 1.0
    rng = np.random.default_rng(11)
    matcher = Matcher([tpl])
    correct = wrong = present = nodes = 0
    for i, f in enumerate(range(0, trial.n_frames, max(1, trial.n_frames // 12))):
        present_f = np.flatnonzero(np.isfinite(x[f]).all(axis=1))
        keep = np.sort(rng.choice(present_f, present_f.size - 5, replace=False))
        lo, hi = x[f, keep].min(axis=0) - 200 / scale, x[f, keep].max(axis=0) + 200 / scale
        pts = np.concatenate([x[f, keep], rng.uniform(lo, hi, (3, 3))])
        truth = np.concatenate([keep, [-1, -1, -1]])
        res = matcher.identify(pts)
        assert "budget_exhausted" not in res.flags and len(res.instances) == 1
        if core() is not None and i < 2:
            assert _key(res) == _key(matcher.identify(pts, use_core=False))
        nodes += res.nodes
        present += len(keep)
        got = res.instances[0].indices >= 0
        hit = truth[res.instances[0].indices[got]] == np.flatnonzero(got)
        correct += int(hit.sum())
        wrong += int((~hit).sum())
    assert nodes <= 150_000
    assert correct / present >= 0.95
    assert wrong / (correct + wrong) <= 0.01
