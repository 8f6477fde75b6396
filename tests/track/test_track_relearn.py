"""Label, learn the trial's link ranges from the labels, relabel (track/_relearn.py)."""

from __future__ import annotations

import numpy as np
import pytest

from mocapkit.evaluate.labeling import corrupt, name_metrics, truth_names
from mocapkit.io import read
from mocapkit.template import Link, Marker, Template, build_template
from mocapkit.track import label
from mocapkit.track._relearn import merge_assigned, widened
from mocapkit.trial import Trial

PIG = "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"


def _cut(trial: Trial, a: int, b: int) -> Trial:
    """Frames [a, b) of ``trial``, its metadata kept (which points are markers)."""
    t = trial.select(trial.labels)
    t.positions = t.positions[a:b].copy()
    t.filled = t.filled[a:b].copy()
    t.residuals = None
    return t


def test_merge_keeps_agreement_and_lone_labels_and_drops_conflicts():
    first = np.array([[0, 1, -1, 3], [0, 1, 2, -1]])
    second = np.array([[0, 5, 2, -1], [0, -1, -1, 2]])
    merged, conflicts = merge_assigned(first, second)
    # frame 0: slot 1 clashes (1 vs 5); slots 2 and 3 come from one labeling each
    # frame 1: point 2 is slot 2's in the first and slot 3's in the second: neither
    assert merged.tolist() == [[0, -1, 2, 3], [0, 1, -1, -1]]
    assert conflicts == 3


def test_widened_covers_what_was_measured_and_counts_it():
    tpl = Template(
        "T",
        [Marker("a"), Marker("b"), Marker("c")],
        [Link("a", "b", 100.0, 100.0), Link("b", "c", 50.0, 60.0)],
    )
    rng = np.random.default_rng(0)
    pos = np.zeros((200, 3, 3))
    pos[:, 1, 0] = rng.uniform(95.0, 108.0, size=200)  # a-b measured 95-108: widened
    pos[:, 2, 0] = pos[:, 1, 0] + rng.uniform(51.0, 59.0, size=200)  # b-c: inside
    out, n_widened, n_measured = widened([tpl], [1], [np.arange(3)], pos)
    ab, bc = out[0].links
    assert (n_widened, n_measured) == (1, 2)
    assert 95.0 <= ab.min < 96.0 and 107.0 < ab.max <= 108.0
    assert (bc.min, bc.max) == (50.0, 60.0)  # never narrowed
    few, n_widened, n_measured = widened([tpl], [1], [np.arange(3)], pos[:10])
    assert (n_widened, n_measured) == (0, 0) and few[0].links == tpl.links


@pytest.fixture
def first_part(data):
    """The first 30 % of the PiG walk as the template, the rest shuffled with ghosts."""
    full = read(data(PIG))
    k = int(0.3 * full.n_frames)
    part, rest = _cut(full, 0, k), _cut(full, k, full.n_frames)
    templates = build_template(part)
    case = corrupt(rest, templates, ghosts=3, drop=5, mode="shuffle", seed=0)
    return templates, case, rest


def test_relearning_labels_more_of_a_trial_beyond_the_templates_poses(first_part):
    templates, case, _ = first_part
    truth = truth_names(case, templates[0])
    once = label(case.data, templates, relearn=False)
    twice = label(case.data, templates)
    m1, m2 = name_metrics(once, truth), name_metrics(twice, truth)
    info = twice.stats["relearned"]
    assert info["links_widened"] >= 0.1 * info["links"] and info["merged_labeled"] > 0
    # then labeled again with the template learned from the merged labels
    again = twice.stats["relabeled"]
    assert again["kept"] == "merged" and again["learned_markers"] == templates[0].n_markers
    assert again["merged_labeled"] == int((twice.labels >= 0).sum())
    # measured on this case: 95.4 % -> 98.0 % (wider ranges) -> 99.8 % right (and the
    # learned template), 0.03 % wrong throughout
    assert m2["accuracy"] >= m1["accuracy"] + 0.015
    assert m2["wrong_rate"] <= max(m1["wrong_rate"], 0.001)
    # the result holds the wider ranges (what --save-template and the C3D keep)
    wide = {ln.pair: ln for ln in twice.templates[0].links}
    assert any(wide[ln.pair].max > ln.max + 1.0 for ln in templates[0].links)


def test_a_template_learned_on_the_frames_is_not_relabeled(first_part):
    _, case, rest = first_part
    res = label(case.data, build_template(rest))
    info = res.stats["relearned"]
    assert info["links"] > 0 and info["links_widened"] < 0.1 * info["links"]
    assert "merged_labeled" not in info and "relabeled" not in res.stats  # labeled once


def test_a_static_trials_labeling_is_relabeled_with_the_template_it_learned():
    """Static trial -> walk (the demo's pair): the calibrated labeling's own template (its
    links, ranges and rigid groups of this motion) labels the walk again."""
    import mocapkit.data

    sample = mocapkit.data.sample()  # the static trial's left wrist bar labeled right
    static, motion = read(sample["static"]), read(sample["motion"])
    templates = build_template(static)
    case = corrupt(motion, templates, ghosts=3, drop=5, mode="shuffle", seed=0)
    truth = truth_names(case, templates[0])
    once = label(case.data, templates, relearn=False)
    twice = label(case.data, templates)
    assert "calibrated" in once.stats and "calibrated" in twice.stats
    info = twice.stats["relabeled"]
    assert info["kept"] == "merged" and info["learned_markers"] == 35
    assert info["merged_labeled"] == int((twice.labels >= 0).sum())
    m1, m2 = name_metrics(once, truth), name_metrics(twice, truth)
    # measured: 91.83 % -> 99.81 % right, 0.11 % -> 0.06 % wrong: the markers the
    # calibrated labeling found in part (the right foot, the left wrist bar) are found
    # in every frame with the template learned from it
    assert m2["accuracy"] >= m1["accuracy"] + 0.05
    assert m2["wrong_rate"] <= m1["wrong_rate"] + 0.0005
    assert twice.names == once.names and twice.templates[0].name == templates[0].name


def test_markers_never_labeled_join_the_learned_template_by_their_nearest_links():
    from mocapkit.track._relearn import learned_template

    # a, b, c learned from the labeling; d (never labeled) sits 50 mm from c, far from a
    ref = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 150, 0]])
    tpl = Template(
        "T",
        [Marker(m) for m in "abcd"],
        [
            Link("a", "b", 100, 100),
            Link("a", "c", 100, 100),
            Link("b", "c", 141, 142),
            Link("c", "d", 50, 50),
            Link("a", "d", 150, 150),
        ],
        reference=ref,
        rigid_groups=[["c", "d"]],
    )
    rng = np.random.default_rng(1)
    pos = np.repeat(ref[None], 100, axis=0) + rng.normal(0, 0.5, (100, 4, 3))
    pos[:, 3] = np.nan  # d never labeled
    out = learned_template(tpl, pos, rate=100.0, units="mm")
    assert out.marker_names == ["a", "b", "c", "d"] and out.name == "T"
    to_d = {ln.pair: ln for ln in out.links if "d" in ln.pair}
    # c-d kept (the nearest, loosened by 4 mm + 5 %), a-d dropped (3 times farther)
    assert set(to_d) == {frozenset("cd")}
    assert to_d[frozenset("cd")].min == pytest.approx(50 - 4 - 2.5)
    assert np.isnan(out.reference[3]).all() and np.isfinite(out.reference[:3]).all()
