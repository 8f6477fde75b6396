"""Placing a missing marker by fitting the predicted neighbourhood onto the observed one."""

from __future__ import annotations

import numpy as np
import pytest

from mocapkit.fill.lstm import bone_lengths, bone_tree
from mocapkit.fill.lstm._features import Featurizer
from mocapkit.fill.lstm._fit import neighbourhood
from mocapkit.fill.lstm._skeleton import BoneTree


def _setup(body_trial, segment):
    chains = [[f"S{s}M{k}" for k in range(4)] for s in range(5)]
    chains += [[f"S{s}M0", f"S{s + 1}M0"] for s in range(4)]
    tree = bone_tree(body_trial.stripped_labels, chains)
    Y = body_trial.positions
    L = np.zeros(tree.n_markers)
    L[tree.bones] = np.nanmedian(bone_lengths(Y, tree)[:, tree.bones], axis=0)
    return Featurizer("bone", tree, L, [0, 1, 2, 3], segment=segment), Y


def _turned(Y, degrees=35.0):
    """The pose turned about the x axis: right bone lengths, wrong directions."""
    a = np.radians(degrees)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return Y @ R.T


def test_neighbourhood_walks_outward_over_the_tree():
    tree = BoneTree(["a", "b", "c", "d", "e"], np.array([-1, 0, 1, 2, 1]), np.arange(5))
    reach = neighbourhood(tree, 2, 2)
    assert {j for j, _, _ in reach} == {0, 1, 3, 4}
    assert (3, 2, True) in reach and (1, 2, False) in reach and (4, 1, True) in reach
    assert [j for j, _, _ in neighbourhood(tree, 2, 1)] == [3, 1]


def test_fit_from_true_features_is_exact(body_trial):
    feat, Y = _setup(body_trial, segment=2)
    centre = feat.centre(Y)
    X, _ = feat.features(Y, centre)
    fill = np.zeros(Y.shape[:2], dtype=bool)
    fill[80:200, body_trial.index("S1M2")] = True
    out = feat.positions(X, np.where(fill[..., None], np.nan, Y), centre, fill, match_edges=False)
    np.testing.assert_allclose(out[fill], Y[fill], atol=1e-6)
    np.testing.assert_array_equal(out[~fill], Y[~fill])


@pytest.mark.parametrize("segment", [0, 2])
def test_fit_undoes_a_wrongly_oriented_prediction(body_trial, segment):
    """A prediction turned as a whole keeps the local shape: the rigid fit recovers the
    marker exactly, hanging it from its parent along the turned bone does not."""
    feat, Y = _setup(body_trial, segment)
    centre = feat.centre(Y)
    X_turned, _ = feat.features(_turned(Y - centre[:, None]), np.zeros_like(centre))
    fill = np.zeros(Y.shape[:2], dtype=bool)
    fill[80:200, body_trial.index("S1M2")] = True
    out = feat.positions(
        X_turned, np.where(fill[..., None], np.nan, Y), centre, fill, match_edges=False
    )
    err = np.abs(out[fill] - Y[fill]).max()
    if segment:
        assert err < 1e-6
    else:
        assert err > 10.0


def test_too_few_neighbours_falls_back_to_parent_and_children(body_trial):
    """A gap is fitted only to neighbours seen all through it and at its edges: with
    fewer than 3 of them the whole gap is placed from the parent and children."""
    feat, Y = _setup(body_trial, segment=2)
    plain, _ = _setup(body_trial, segment=0)
    centre = feat.centre(Y)
    X_turned, _ = feat.features(_turned(Y - centre[:, None]), np.zeros_like(centre))
    fill = np.zeros(Y.shape[:2], dtype=bool)
    k = body_trial.index("S1M2")
    fill[80:200, k] = fill[230:270, k] = True
    # only S1M1 stays seen within two bones of S1M2 in frames 100-150
    fill[100:150, [body_trial.index("S1M3"), body_trial.index("S1M0")]] = True
    hidden = np.where(fill[..., None], np.nan, Y)
    a = feat.positions(X_turned, hidden, centre, fill, match_edges=False)
    b = plain.positions(X_turned, hidden, centre, fill, match_edges=False)
    np.testing.assert_array_equal(a[80:200, k], b[80:200, k])
    assert np.abs(b[230:270, k] - Y[230:270, k]).max() > 10.0
    assert np.abs(a[230:270, k] - Y[230:270, k]).max() < 1e-6  # the fit where it can be


def test_onto_bones_meets_the_lengths_it_can():
    from mocapkit.fill.lstm._fit import onto_bones

    x = np.array([[3.0, 4.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]])
    parent = np.zeros((3, 3))
    one = onto_bones(x, [(parent, 10.0)], 1)
    np.testing.assert_allclose(one[0], [6.0, 8.0, 0.0])  # straight out to the sphere
    np.testing.assert_array_equal(one[1:], x[1:])  # unknown, or on the end: kept
    # two ends 10 apart, lengths 6 and 8: the points at both distances form a circle
    child = np.tile([10.0, 0.0, 0.0], (3, 1))
    child[2] = np.nan  # the child unseen in this frame: only the parent counts
    two = onto_bones(
        np.array([[5.0, 3.0, 0.0], [5.0, 3.0, 0.0], [0.0, 3.0, 4.0]]),
        [(parent, 6.0), (child, 8.0)],
        200,
    )
    np.testing.assert_allclose(np.linalg.norm(two[:2] - parent[:2], axis=1), 6.0, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(two[:2] - child[:2], axis=1), 8.0, atol=1e-3)
    np.testing.assert_allclose(two[2], [0.0, 3.6, 4.8])


def test_decoding_comes_from_the_model_config(tiny_model, tmp_path):
    import json

    from mocapkit.errors import MocapkitError
    from mocapkit.fill.lstm import DEFAULT_DIR, load_model, save_model

    assert tiny_model.featurizer.segment == 3 and tiny_model.featurizer.bone_iterations > 0
    if (DEFAULT_DIR / "model.pt").is_file():
        assert load_model().featurizer.segment == 3
    old = dict(tiny_model.config)
    old.pop("decode")  # a model written before the fit: parent and children only
    save_model(type(tiny_model)(old, tiny_model.net, tiny_model.featurizer), tmp_path)
    assert load_model(tmp_path).featurizer.segment == 0
    old["decode"] = {"segment_radius": "three"}
    (tmp_path / "config.json").write_text(json.dumps(old))
    with pytest.raises(MocapkitError, match="incomplete model config"):
        load_model(tmp_path)


def test_fitted_marker_meets_its_observations_with_a_fading_shift(body_trial):
    feat, Y = _setup(body_trial, segment=2)
    feat.edge_decay = 0.05  # 5 frames at 100 Hz
    centre = feat.centre(Y)
    X, _ = feat.features(Y, centre)
    k = body_trial.index("S1M2")
    X[:, k, 0] += 0.3 * np.abs(X[:, k]).max()  # a wrong bone direction: the fit is off
    fill = np.zeros(Y.shape[:2], dtype=bool)
    fill[80:200, k] = True
    hidden = np.where(fill[..., None], np.nan, Y)
    base = feat.positions(X, hidden, centre, fill, match_edges=False)
    linear = feat.positions(X, hidden, centre, fill, True)  # no rate: a linear shift
    faded = feat.positions(X, hidden, centre, fill, True, rate=body_trial.rate)
    shift = linear[:, k] - base[:, k]
    assert np.abs(shift[80:200]).max() > 1.0
    t = np.arange(len(Y))
    fade = np.where(fill[:, k], np.exp(-np.minimum(t - 79, 200 - t) / 5.0), 1.0)[:, None]
    np.testing.assert_allclose(faded[:, k] - base[:, k], fade * shift, atol=1e-9)
    np.testing.assert_array_equal(faded[~fill], Y[~fill])


def test_fast_path_skips_the_fit(tiny_model):
    import dataclasses

    from lstm_testutil import make_body_trial

    from mocapkit.fill.lstm import fill_lstm

    trial = make_body_trial(300, rate=100.0, seed=5, n_segments=3, markers_per_segment=3)
    trial.positions[100:160, trial.index("S1M1")] = np.nan
    plain = type(tiny_model)(
        tiny_model.config, tiny_model.net, dataclasses.replace(tiny_model.featurizer, segment=0)
    )
    fast = fill_lstm(trial, model=tiny_model, fit=False)
    np.testing.assert_array_equal(fast.positions, fill_lstm(trial, model=plain).positions)
    fitted = fill_lstm(trial, model=tiny_model)
    assert not np.array_equal(fitted.positions, fast.positions)
    assert fitted.log[-1]["params"]["fit"] and not fast.log[-1]["params"]["fit"]


@pytest.mark.parametrize("widen", [{"max_segment": 3}, {"rigid_partner": 1.0}])
def test_a_thin_neighbourhood_widens_or_takes_rigid_partners(body_trial, widen):
    """S1M3 ends its chain: one bone away it has one neighbour, too few to fit. Widening
    the radius while fewer than 3 are seen, or taking the markers that move rigidly with
    it (its segment's), gives the fit its neighbours back."""
    import dataclasses

    plain, Y = _setup(body_trial, segment=1)
    wide = dataclasses.replace(plain, **widen)
    centre = plain.centre(Y)
    X_turned, _ = plain.features(_turned(Y - centre[:, None]), np.zeros_like(centre))
    fill = np.zeros(Y.shape[:2], dtype=bool)
    k = body_trial.index("S1M3")
    fill[80:200, k] = True
    hidden = np.where(fill[..., None], np.nan, Y)
    a = plain.positions(X_turned, hidden, centre, fill, match_edges=False)
    b = wide.positions(X_turned, hidden, centre, fill, match_edges=False)
    assert np.abs(a[fill] - Y[fill]).max() > 10.0
    np.testing.assert_allclose(b[fill], Y[fill], atol=1e-6)
    np.testing.assert_array_equal(b[~fill], Y[~fill])


def test_the_radius_widens_only_for_the_gaps_that_need_it(body_trial):
    plain, Y = _setup(body_trial, segment=1)
    import dataclasses

    wide = dataclasses.replace(plain, max_segment=4, min_neighbours=3)
    observed = np.ones(Y.shape[:2], dtype=bool)
    k = body_trial.index("S1M1")  # one bone away: S1M0 and S1M2; two: S1M3, S0M0, S2M0
    observed[10:20, k] = observed[50:60, k] = False
    for name in ("S1M0", "S1M3", "S0M0"):  # hidden around the second gap
        observed[45:65, body_trial.index(name)] = False
    gaps = np.array([[10, 20], [50, 60]])
    unseen = np.vstack([np.zeros((1, observed.shape[1]), int), np.cumsum(~observed, axis=0)])
    np.testing.assert_array_equal(wide._gap_radius(k, unseen, gaps, []), [2, 3])
    np.testing.assert_array_equal(plain._gap_radius(k, unseen, gaps, []), [1, 1])
