"""The seed's bone-length representation: Algorithm 2, Eqs. 1-5."""

from __future__ import annotations

import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm import (
    CMU41_CHAINS,
    CMU41_MARKERS,
    bone_lengths,
    bone_tree,
    decode,
    encode,
    inherit_signs,
    integrate,
    local_differences,
    signed_sqrt,
    signed_square,
    standardize_bones,
)
from mocapkit.fill.lstm._infer import subject_columns
from mocapkit.fill.lstm._representation import standardized_f1


def _chains(n_segments, per_segment):
    chains = [[f"S{s}M{k}" for k in range(per_segment)] for s in range(n_segments)]
    return chains + [[f"S{s}M0", f"S{s + 1}M0"] for s in range(n_segments - 1)]


def _cmu(data, relpath, frames=600):
    from mocapkit.io import read

    trial = read(data(relpath))
    cols = subject_columns(trial, CMU41_MARKERS)[0][0]
    # cmu_02_05 misses RSHN in its first 3 frames: start after them
    return trial.positions[10 : 10 + frames, cols], bone_tree(CMU41_MARKERS, CMU41_CHAINS)


def _reference(Y, tree):
    L = np.zeros(tree.n_markers)
    L[tree.bones] = np.nanmedian(bone_lengths(Y, tree)[:, tree.bones], axis=0)
    return L


def test_tree_of_cmu_set_has_one_root_and_parents_first():
    tree = bone_tree(CMU41_MARKERS, CMU41_CHAINS)
    assert tree.n_markers == 41 and (~tree.bones).sum() == 1
    pos = np.argsort(tree.order)
    assert all(pos[p] < pos[k] for k, p in enumerate(tree.parent) if p >= 0)


@pytest.mark.parametrize(
    "chains, match",
    [
        ([["A", "B"], ["C", "B"]], "two parents"),
        ([["A", "B"], ["B", "A"]], "two parents|cycle"),
        ([["A", "B", "C"], ["C", "A"]], "cycle"),
        ([["A", "Z"]], "'Z'"),
    ],
)
def test_bad_chains_are_named(chains, match):
    with pytest.raises(MocapkitError, match=match):
        bone_tree(["A", "B", "C"], chains)


def test_local_differences_and_integrate_are_inverse(body_trial):
    tree = bone_tree(body_trial.stripped_labels, _chains(5, 4))
    F = body_trial.positions
    F1 = local_differences(F, tree)
    k = body_trial.index("S1M2")
    assert np.allclose(F1[:, k], F[:, k] - F[:, body_trial.index("S1M1")])
    np.testing.assert_allclose(integrate(F1, tree), F, atol=1e-9)


def test_signed_square_keeps_signs():
    F1 = np.array([[[-2.0, 0.0, 3.0]]])
    np.testing.assert_array_equal(signed_square(F1), [[[-4.0, 0.0, 9.0]]])
    np.testing.assert_array_equal(signed_sqrt(signed_square(F1)), F1)


def test_algorithm2_gives_reference_lengths_and_eq1_shortcut(body_trial):
    tree = bone_tree(body_trial.stripped_labels, _chains(5, 4))
    Y = body_trial.positions
    L = np.where(tree.bones, 100.0 + np.arange(tree.n_markers), 0.0)
    Ys, dY = standardize_bones(Y, tree, L)
    np.testing.assert_allclose(
        bone_lengths(Ys, tree)[:, tree.bones],
        np.broadcast_to(L[tree.bones], (len(Y), tree.bones.sum())),
    )
    np.testing.assert_allclose(Ys - dY, Y, atol=1e-9)  # Eq. 2
    root = np.flatnonzero(~tree.bones)
    np.testing.assert_array_equal(dY[:, root], 0.0)  # dy_1 = 0
    np.testing.assert_allclose(standardized_f1(Y, tree, L), local_differences(Ys, tree), atol=1e-9)


def test_round_trip_and_eq4_on_synthetic(body_trial):
    tree = bone_tree(body_trial.stripped_labels, _chains(5, 4))
    Y = body_trial.positions
    L = _reference(Y, tree) * 1.1  # a reference that differs from the subject
    enc = encode(Y, tree, L)
    np.testing.assert_allclose(decode(enc.f2, tree, enc.lengths), Y, rtol=0, atol=1e-9)
    s = np.abs(enc.f2).sum(axis=2)
    np.testing.assert_allclose(
        s[:, tree.bones], np.broadcast_to(L[tree.bones] ** 2, s[:, tree.bones].shape)
    )


@pytest.mark.parametrize(
    "relpath", ["mocaprecovery/data/85_12.c3d", "nimblephysics/data/c3d/cmu_02_05.c3d"]
)
def test_round_trip_to_1e9_on_real_cmu_data(data, relpath):
    Y, tree = _cmu(data, relpath)
    Yc = Y - Y[:, :4].mean(axis=1, keepdims=True)
    L = _reference(Yc, tree)
    enc = encode(Yc, tree, L)
    assert enc.known.all()
    assert np.abs(decode(enc.f2, tree, enc.lengths) - Yc).max() < 1e-9
    assert np.abs(decode(enc.f2, tree, enc.lengths, enc.signs) - Yc).max() < 1e-9
    # Eq. 4: sum |F2| over a bone's xyz is its squared (standardised) length, every frame
    s = np.abs(enc.f2).sum(axis=2)[:, tree.bones]
    np.testing.assert_allclose(s, np.broadcast_to(L[tree.bones] ** 2, s.shape), rtol=1e-12)
    # ... and of the raw F1 it is the squared actual length
    raw = np.abs(signed_square(local_differences(Yc, tree))).sum(axis=2)
    np.testing.assert_allclose(np.sqrt(raw[:, tree.bones]), enc.lengths[:, tree.bones])


def test_missing_marker_inherits_signs_from_adjacent_frame(body_trial):
    tree = bone_tree(body_trial.stripped_labels, _chains(5, 4))
    Y = body_trial.positions.copy()
    k = body_trial.index("S2M1")
    Y[50:60, k] = np.nan
    enc = encode(Y, tree, _reference(Y, tree))
    assert not enc.known[50:60, k].any() and enc.known[49, k]
    np.testing.assert_array_equal(enc.signs[50:60, k], np.repeat(enc.signs[49:50, k], 10, 0))
    child = body_trial.index("S2M2")
    assert not enc.known[50:60, child].any()  # its child's bone is unknown too


def test_inherit_signs_uses_later_frame_at_start():
    s = np.ones((5, 1, 3))
    s[3:] = -1
    missing = np.array([[True], [True], [True], [False], [False]])
    np.testing.assert_array_equal(inherit_signs(s, missing)[:, 0, 0], [-1, -1, -1, -1, -1])


def test_random_poses_round_trip():
    rng = np.random.default_rng(3)
    tree = bone_tree(list("ABCDE"), [["A", "B", "C"], ["B", "D"], ["A", "E"]])
    Y = rng.normal(scale=300, size=(50, 5, 3))
    enc = encode(Y, tree, np.array([0, 250.0, 300, 120, 80]))
    np.testing.assert_allclose(decode(enc.f2, tree, enc.lengths), Y, atol=1e-9)


def test_synthetic_helper_markers(make_trial):
    trial = make_trial(20, n_segments=2, markers_per_segment=2)
    assert trial.stripped_labels == ["S0M0", "S0M1", "S1M0", "S1M1"]


@pytest.mark.parametrize("anchors", [True, False])
def test_positions_from_true_features_are_exact_on_rigid_bones(body_trial, anchors):
    from mocapkit.fill.lstm._features import Featurizer

    tree = bone_tree(body_trial.stripped_labels, _chains(5, 4))
    Y = body_trial.positions
    feat = Featurizer("bone", tree, _reference(Y, tree), [0, 1, 2, 3], anchors=anchors)
    centre = feat.centre(Y)
    X, known = feat.features(Y, centre)
    assert known.all()
    fill = np.zeros(Y.shape[:2], dtype=bool)
    k = body_trial.index("S1M1")  # inside a rigid segment: parent S1M0, child S1M2
    fill[100:160, k] = True
    hidden = np.where(fill[..., None], np.nan, Y)
    out = feat.positions(X, hidden, centre, fill, match_edges=True)
    np.testing.assert_allclose(out[fill], Y[fill], atol=1e-6)
    np.testing.assert_array_equal(out[~fill], Y[~fill])
