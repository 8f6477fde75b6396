"""Learning templates from labeled trials: acceptance, tight ranges, graph shape, subjects."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from mocapkit.errors import MocapkitError
from mocapkit.io import read
from mocapkit.template import (
    acceptance,
    build_template,
    raw_marker_columns,
    read_template,
    template_columns,
    validate_template,
)
from mocapkit.template._lengths import pair_lengths, virtual_points
from mocapkit.trial import Trial

REAL_TRIALS = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "kineticstoolkit/data/kinematics_tennis_serve.c3d",
    "libmocap/box.trc",
    "mocaprecovery/data/85_12.c3d",
]


def noisy_body(make_trial, seed=0, noise=0.5, **kw) -> Trial:
    trial = make_trial(**kw)
    rng = np.random.default_rng(seed)
    trial.positions += rng.normal(0, noise, trial.positions.shape)
    return trial


def is_k_connected(t, k: int) -> bool:
    """No set of fewer than k markers splits the link graph (brute force, small graphs)."""
    import itertools

    n = t.n_markers
    ij = t.link_index
    for r in range(k):
        for cut in itertools.combinations(range(n), r):
            keep = np.setdiff1d(np.arange(n), cut)
            adj = np.zeros((n, n), bool)
            adj[ij[:, 0], ij[:, 1]] = adj[ij[:, 1], ij[:, 0]] = True
            if connected_components(csr_matrix(adj[np.ix_(keep, keep)]))[0] > 1:
                return False
    return True


def test_synthetic_body_template(make_trial):
    trial = noisy_body(make_trial, n_frames=400)
    (t,) = build_template(trial)
    assert t.marker_names == trial.labels and t.units == "mm"
    assert not [i for i in validate_template(t)]  # no errors, no warnings
    assert is_k_connected(t, 3)
    acc = acceptance(t, trial)
    assert acc["frames"] == 400 and acc["rate"] >= 0.999
    # every chain step is a link and every marker is on a chain
    pairs = {l.pair for l in t.links}
    assert all(frozenset(s) in pairs for c in t.chains for s in zip(c, c[1:], strict=False))
    assert {m for c in t.chains for m in c} == set(t.marker_names)
    # the four markers of each rigid segment form one group
    assert sorted(map(sorted, t.rigid_groups)) == [
        [f"S{s}M{k}" for k in range(4)] for s in range(5)
    ]
    assert t.reference.shape == (20, 3) and np.isfinite(t.reference).all()


def tight_at_every_end(t, trial) -> bool:
    """Every range end (tolerance aside) is an observed length of its link: moving it inward
    by a hair leaves one more sample out. No range is wider than needed."""
    d = pair_lengths(trial.positions[:, template_columns(t, trial)], t.link_index)
    mins = np.array([l.min for l in t.links])
    maxs = np.array([l.max for l in t.links])
    eps = 1e-9 * np.nanmax(d)
    with np.errstate(invalid="ignore"):
        out = np.sum((d < mins) | (d > maxs), axis=0)
        low = np.sum((d < mins + eps) | (d > maxs), axis=0)
        high = np.sum((d < mins) | (d > maxs - eps), axis=0)
    return bool((low > out).all() and (high > out).all())


def test_ranges_are_no_wider_than_needed(make_trial):
    trial = noisy_body(make_trial, n_frames=4000, noise=1.0)
    (t,) = build_template(trial)
    d = pair_lengths(trial.positions, t.link_index)
    mins = np.array([l.min for l in t.links])
    maxs = np.array([l.max for l in t.links])
    assert (mins >= d.min(axis=0)).all() and (maxs <= d.max(axis=0)).all()
    acc = acceptance(t.with_tolerance(0.0), trial)
    assert acc["accepted"] == 4000 - 4  # exactly the 0.1 % budget is let go
    assert tight_at_every_end(t, trial)


def test_outlier_samples_do_not_widen_the_ranges(make_trial):
    trial = noisy_body(make_trial, n_frames=1000)
    clean = build_template(trial)[0]
    trial.positions[500, 3] += 400.0  # one mislabeled sample
    (t,) = build_template(trial)
    widths = [l.max - l.min for l in t.links]
    assert max(widths) < max(l.max - l.min for l in clean.links) + 5.0
    assert acceptance(t, trial)["rate"] >= 0.999


def test_stretch_sets_the_tolerance_in_mm(make_trial):
    trial = noisy_body(make_trial, n_frames=200)
    (t,) = build_template(trial, stretch=7.5)
    assert t.tolerance == 7.5 and t.tolerance_mode == "absolute"
    trial.positions /= 1000.0
    trial.units = "m"
    (tm,) = build_template(trial, stretch=7.5)
    assert tm.tolerance == pytest.approx(0.0075) and tm.units == "m"


def test_subjects_become_templates_and_unlabeled_are_ignored(make_trial):
    a = noisy_body(make_trial, n_frames=200, seed=1)
    b = noisy_body(make_trial, n_frames=200, seed=2, n_segments=3)
    ghost = np.random.default_rng(3).normal(0, 500, (200, 2, 3))
    pos = np.concatenate([a.positions, b.positions + 2000.0, ghost], axis=1)
    labels = [f"Ann:{s}" for s in a.labels] + [f"Bob:{s}" for s in b.labels] + ["*1", "*2"]
    trial = Trial(pos, labels)
    ts = build_template(trial)
    assert [t.name for t in ts] == ["Ann", "Bob"]
    assert ts[0].n_markers == 20 and ts[1].n_markers == 12
    assert list(template_columns(ts[1], trial)) == list(range(20, 32))
    assert all(acceptance(t, trial)["rate"] >= 0.999 for t in ts)


def test_missing_samples_and_all_nan_markers(make_trial):
    trial = noisy_body(make_trial, n_frames=300)
    rng = np.random.default_rng(0)
    trial.positions[rng.random((300, 20)) < 0.05] = np.nan
    trial.positions[:, 7] = np.nan  # never seen: not part of the template
    (t,) = build_template(trial)
    assert "S1M3" not in t.marker_names and t.n_markers == 19
    assert acceptance(t, trial)["frames"] > 0
    assert np.isfinite(t.reference).sum() >= 3 * 18  # the most complete frame


def test_given_links_are_used(make_trial, tmp_path):
    trial = noisy_body(make_trial, n_frames=200)
    pairs = [
        ("S0M0", "S0M1"),
        ("S0M1", "S0M2"),
        ("S0M0", "S0M2"),
        ("S0M2", "S0M3"),
        ("S0M3", "S0M0"),
    ]
    (t,) = build_template(trial, links=pairs)
    assert t.marker_names == ["S0M0", "S0M1", "S0M2", "S0M3"]
    assert [tuple(sorted((l.a, l.b))) for l in t.links] == sorted(tuple(sorted(p)) for p in pairs)


def test_links_from_a_file_with_names_only(make_trial, write):
    trial = noisy_body(make_trial, n_frames=200)
    names = "".join(f"<Trajectory><Name>S1M{k}</Name></Trajectory>" for k in range(4))
    path = write(
        "labels.xml",
        f"<QTM_Label_List_Ver_1.00><Trajectories>{names}</Trajectories></QTM_Label_List_Ver_1.00>",
    )
    (t,) = build_template(trial, links=path)
    assert t.marker_names == [f"S1M{k}" for k in range(4)] and len(t.links) == 6


def test_bad_builds_say_why(make_trial):
    trial = make_trial(n_frames=50)
    with pytest.raises(MocapkitError, match="no labeled markers"):
        build_template(Trial(trial.positions, [f"*{k}" for k in range(20)]))
    with pytest.raises(MocapkitError, match="percentile"):
        build_template(trial, percentile=60)
    with pytest.raises(MocapkitError, match="matches the link file"):
        build_template(trial, links=[("zz", "yy")])
    never = trial.copy()
    never.positions[:25, 0] = np.nan
    never.positions[25:, 1] = np.nan
    with pytest.raises(MocapkitError, match="never seen together"):
        build_template(never, links=[("S0M0", "S0M1")])


def test_virtual_points_are_recognised():
    labels = ["LASI", "PELO", "PELA", "PELL", "PELP", "LHJC", "CentreOfMass", "LKNE", "LKneeJC"]
    assert virtual_points(labels) == {
        "PELO",
        "PELA",
        "PELL",
        "PELP",
        "LHJC",
        "CentreOfMass",
        "LKneeJC",
    }


@pytest.fixture(scope="module")
def built():
    cache = {}

    def get(path):
        if path not in cache:
            trial = read(path)
            cache[path] = (trial, build_template(trial))
        return cache[path]

    return get


@pytest.mark.parametrize("rel", REAL_TRIALS)
def test_real_trials_accept_their_own_frames(data, built, rel):
    trial, (t,) = built(data(rel))
    acc = acceptance(t, trial)
    assert acc["frames"] > 200 and acc["rate"] >= 0.999
    assert not [i for i in validate_template(t) if i.severity == "error"]
    assert is_k_connected(t, 3)  # one or two missing markers never split it
    assert t.tolerance == pytest.approx(1e-3 if t.units == "m" else 1.0)  # 1 mm of noise
    assert tight_at_every_end(t, trial)


def test_pig_template_skips_model_outputs(data, built):
    trial, (t,) = built(data("btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"))
    assert t.n_markers == 35 and "PELO" not in t.marker_names and "RBAK" in t.marker_names
    assert len(raw_marker_columns(trial)) == 35


def test_build_with_vsk_sticks(data):
    trial = read(data("pycgm/SampleData/ROM/Sample_Static.c3d"))
    vsk = data("pycgm/SampleData/ROM/Sample_SM.vsk")
    (t,) = build_template(trial, links=vsk)
    (v,) = read_template(vsk)
    assert len(t.links) == len(v.links) + len(v.extra["vsk"]["unmeasured"])
    assert t.rigid_groups == [g for g in v.rigid_groups if all(m in t.marker_names for m in g)]
    assert acceptance(t, trial)["rate"] >= 0.999


def test_computed_points_and_unobserved_samples_are_left_out(make_trial):
    trial = noisy_body(make_trial, n_frames=200)
    n = trial.n_markers
    scalar = np.zeros((200, 1, 3))
    scalar[:, 0, 2] = np.linspace(0, 1, 200)  # a scalar output stored as a point
    corner = np.full((200, 1, 3), 250.0)  # a force-plate corner: never moves
    copy = trial.positions[:, 3:4]  # a model point written twice
    pos = np.concatenate([trial.positions, scalar, corner, copy], axis=1)
    labelled = Trial(pos, [*trial.labels, "LArchHeight", "fp0corner0", "S0M3copy"])
    assert raw_marker_columns(labelled) == list(range(n))
    # exporters' (0, 0, 0) for missing, and mocapkit's filled samples, are not lengths
    labelled.positions[10, 0] = 0.0
    labelled.positions[20, 1] += 300.0
    labelled.filled[20, 1] = True
    (t,) = build_template(labelled)
    acc = acceptance(t, labelled)
    assert acc["frames"] == 198 and acc["rate"] == 1.0
    plain = trial.copy()
    plain.positions[10, 0] = plain.positions[20, 1] = np.nan
    (expected,) = build_template(plain)
    assert t.links == expected.links


def test_a_motion_template_holds_its_typical_posture(data, tmp_path):
    """A template built from motion holds the trial's typical posture (the frame whose
    distances between every two markers are nearest their medians) beside its reference
    (the frame typical by its links, the least varying distances, which say little of
    the posture): CMU 135_02's reference is a crouch 1.36 m high, its subject stands
    1.71 m (another subject's walk, cmu_02_05, labeled by pose from it: 37 % right;
    from the posture, 1.61 m high: 85 %). A static trial has none; TOML keeps it."""
    from mocapkit.template import read_template, write_template

    trial = read(data("mocaprecovery/data/135_02.c3d"))
    t = build_template(trial)[0]
    up = int(np.argmax(np.nanmax(np.ptp(trial.positions, axis=1), axis=0)))  # vertical
    standing = float(np.nanpercentile(np.ptp(trial.positions[..., up], axis=1), 90))
    assert np.ptp(t.posture[:, up]) > 0.9 * standing  # measured 1608 of 1709 mm
    assert np.ptp(t.reference[:, up]) < 0.85 * standing  # measured 1361: the crouch
    path = tmp_path / "t.toml"
    write_template([t], path)
    back = read_template(path)[0]
    assert back == t and np.array_equal(back.posture, t.posture, equal_nan=True)
    static = build_template(
        read(data("btkdata/Input/C3DSamples/PiG/PiG_Calibration-FlatFoot-Full.c3d"))
    )[0]
    assert static.posture is None
