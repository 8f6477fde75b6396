"""Training, saving, loading and filling with LSTM models (tiny models, few steps)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lstm_testutil import TINY, body_chains, make_body_trial

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm import (
    DEFAULT_DIR,
    TrainOptions,
    fill_lstm,
    load_model,
    model_matches,
    train,
)
from mocapkit.trial import Trial


def _gappy(seed=5, n=300):
    truth = make_body_trial(n, rate=100.0, seed=seed, n_segments=3, markers_per_segment=3)
    trial = truth.copy()
    trial.positions[100:140, trial.index("S2M2")] = np.nan
    trial.positions[30:35, trial.index("S1M1")] = np.nan
    trial.positions[200:260, trial.index("S0M1")] = np.nan
    return truth, trial


def test_fill_keeps_observed_and_marks_filled(tiny_model):
    truth, trial = _gappy()
    before = trial.copy()
    out = fill_lstm(trial, model=tiny_model)
    missing = before.missing
    np.testing.assert_array_equal(out.positions[~missing], before.positions[~missing])
    np.testing.assert_array_equal(trial.positions[~missing], before.positions[~missing])
    assert np.isnan(trial.positions[missing]).all()  # the input is not modified
    assert not out.missing.any()
    np.testing.assert_array_equal(out.filled, missing)
    assert out.log[-1]["step"] == "fill_lstm" and out.log[-1]["params"]["samples"] == missing.sum()
    # edge matching: the fill starts and ends near the observed neighbours
    k = trial.index("S2M2")
    assert np.linalg.norm(out.positions[100, k] - truth.positions[99, k]) < 100


def test_mask_limits_what_is_filled(tiny_model):
    _, trial = _gappy()
    mask = np.zeros(trial.missing.shape, dtype=bool)
    mask[:, trial.index("S1M1")] = True
    out = fill_lstm(trial, mask=mask, model=tiny_model)
    assert out.filled.sum() == 5 and out.filled[:, trial.index("S1M1")].sum() == 5
    assert np.isnan(out.positions[100:140, trial.index("S2M2")]).all()
    with pytest.raises(MocapkitError, match="mask must have shape"):
        fill_lstm(trial, mask=mask[:10], model=tiny_model)


def test_bone_lengths_of_filled_markers_stay_close(tiny_model):
    truth, trial = _gappy()
    out = fill_lstm(trial, model=tiny_model, match_edges=False)
    a, b = trial.index("S2M1"), trial.index("S2M2")
    d = np.linalg.norm(out.positions[100:140, b] - out.positions[100:140, a], axis=1)
    true = np.median(np.linalg.norm(truth.positions[:, b] - truth.positions[:, a], axis=1))
    np.testing.assert_allclose(d, true, rtol=1e-6)  # Eq. 4 enforced at the subject's length


def test_save_load_round_trip_weights_only(tiny_model, tmp_path):
    import torch

    model = load_model(tiny_model.path)
    state = torch.load(tiny_model.path / "model.pt", weights_only=True)
    assert set(state) == set(model.net.state_dict())
    cfg = json.loads((tiny_model.path / "config.json").read_text())
    assert cfg["format"] == "mocapkit-lstm" and cfg["model"] == "bilstm"
    assert cfg["training"]["steps"] == 6 and cfg["training"]["split"]
    _, trial = _gappy()
    a = fill_lstm(trial, model=tiny_model)
    b = fill_lstm(trial, model=str(tiny_model.path))
    np.testing.assert_allclose(a.positions, b.positions)


def test_units_are_converted(tiny_model):
    _, trial = _gappy()
    metres = trial.copy()
    metres.positions = metres.positions / 1000.0
    metres.units = "m"
    a = fill_lstm(trial, model=tiny_model)
    b = fill_lstm(metres, model=tiny_model)
    np.testing.assert_allclose(b.positions * 1000.0, a.positions, atol=1e-6)


def test_two_subjects_are_filled_separately(tiny_model):
    _, one = _gappy(seed=5)
    _, two = _gappy(seed=6)
    both = Trial(
        np.concatenate([one.positions, two.positions + 2000.0], axis=1),
        [f"A:{s}" for s in one.labels] + [f"B:{s}" for s in two.labels],
        rate=100.0,
    )
    out = fill_lstm(both, model=tiny_model)
    assert not out.missing.any()
    solo = fill_lstm(one, model=tiny_model)
    np.testing.assert_allclose(out.positions[:, : one.n_markers], solo.positions, atol=1e-6)


def test_mismatched_marker_set_is_a_clear_error(tiny_model):
    trial = Trial(np.zeros((10, 2, 3)), ["LWRA", "RWRA"], rate=100.0)
    assert not model_matches(trial, tiny_model)
    with pytest.raises(MocapkitError, match="does not match.*lacks"):
        fill_lstm(trial, model=tiny_model)
    _, ok = _gappy()
    assert model_matches(ok, tiny_model)


def test_all_nan_marker_is_a_clear_error(tiny_model):
    _, trial = _gappy()
    trial.positions[:, trial.index("S1M2")] = np.nan
    assert not model_matches(trial, tiny_model)  # so that `auto` can skip the network
    with pytest.raises(MocapkitError, match="'S1M2' is missing in every frame"):
        fill_lstm(trial, model=tiny_model)


def test_missing_or_damaged_model_files(tmp_path, tiny_model):
    with pytest.raises(MocapkitError, match="config.json"):
        load_model(tmp_path / "nowhere")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text(json.dumps({"format": "other"}))
    (bad / "model.pt").write_bytes(b"not torch")
    with pytest.raises(MocapkitError, match="not a mocapkit-lstm"):
        load_model(bad)
    (bad / "config.json").write_text((tiny_model.path / "config.json").read_text())
    with pytest.raises(MocapkitError, match="cannot read model weights"):
        load_model(bad)


def test_training_is_reproducible_and_resumes(tmp_path):
    trials = [make_body_trial(300, rate=100.0, seed=3, n_segments=3, markers_per_segment=3)]
    opts = TrainOptions(model="raw-lstm", **{**TINY, "max_steps": 3, "eval_every": 3})
    a = train(trials, tmp_path / "a", body_chains(), options=opts, progress=False)
    b = train(trials, tmp_path / "b", body_chains(), options=opts, progress=False)
    for (ka, va), (kb, vb) in zip(
        a.net.state_dict().items(), b.net.state_dict().items(), strict=True
    ):
        assert ka == kb and bool((va == vb).all())
    assert (tmp_path / "a" / "checkpoint.pt").is_file()
    more = TrainOptions(model="raw-lstm", **{**TINY, "max_steps": 6, "eval_every": 3})
    c = train(trials, tmp_path / "a", body_chains(), options=more, resume=True, progress=False)
    assert c.config["training"]["steps"] == 6
    assert [h["step"] for h in c.config["training"]["history"]] == [3, 6]
    record = c.config["training"]
    # CPU time of all threads is recorded, and counted across the resume like wall time
    assert record["threads"] == 1 and record["cpu_seconds"] > 0
    assert record["history"][1]["cpu_seconds"] >= record["history"][0]["cpu_seconds"]


def test_bad_training_options(tmp_path):
    trials = [make_body_trial(100, rate=100.0, seed=3, n_segments=2, markers_per_segment=2)]
    chains = body_chains(2, 2)
    with pytest.raises(MocapkitError, match="unknown model"):
        train(trials, tmp_path, chains, options=TrainOptions(model="gru"), progress=False)
    with pytest.raises(MocapkitError, match="width must be at least 1"):
        train(trials, tmp_path, chains, options=TrainOptions(width=0), progress=False)
    with pytest.raises(MocapkitError, match="lacks markers"):
        train([Trial(np.zeros((50, 1, 3)), ["X"])], tmp_path, chains, progress=False)


def test_shipped_default_model_fills_a_short_cmu_clip(data):
    from mocapkit.io import read

    if not (DEFAULT_DIR / "model.pt").is_file():
        pytest.skip("the default model is not installed")
    truth = read(data("mocaprecovery/data/85_12.c3d"))
    clip = truth.copy()
    clip.positions = clip.positions[3600:4200].copy()  # inside the held-out test part
    clip.filled = clip.filled[3600:4200].copy()
    ref = clip.positions.copy()
    k = clip.index("LWRA")
    clip.positions[200:320, k] = np.nan
    out = fill_lstm(clip)
    assert model_matches(clip)
    rmse = np.sqrt(np.mean((out.positions[200:320, k] - ref[200:320, k]) ** 2))
    # a one-second wrist gap in breakdance: linear interpolation is off by ~40 cm
    t = np.arange(clip.n_frames)
    ok = ~np.isnan(clip.positions[:, k, 0])
    linear = np.stack([np.interp(t, t[ok], clip.positions[ok, k, i]) for i in range(3)], 1)
    rmse_linear = np.sqrt(np.mean((linear[200:320] - ref[200:320, k]) ** 2))
    assert rmse < 0.5 * rmse_linear
    np.testing.assert_array_equal(
        out.positions[~np.isnan(clip.positions)], clip.positions[~np.isnan(clip.positions)]
    )
    config = json.loads((DEFAULT_DIR / "config.json").read_text())
    assert config["markers"] == load_model().markers and len(config["markers"]) == 41


def test_interpolated_inputs_option(tmp_path):
    trials = [make_body_trial(300, rate=100.0, seed=3, n_segments=3, markers_per_segment=3)]
    opts = TrainOptions(model="lstm", inputs="interp", **{**TINY, "max_steps": 3})
    model = train(trials, tmp_path, body_chains(), options=opts, progress=False)
    assert model.config["inputs"] == "interp" and model.config["net"]["residual"]
    _, trial = _gappy()
    out = fill_lstm(trial, model=tmp_path)
    assert not out.missing.any() and out.filled.sum() == trial.missing.sum()
    with pytest.raises(MocapkitError, match="unknown inputs"):
        train(
            trials,
            tmp_path / "x",
            body_chains(),
            options=TrainOptions(inputs="hold", **TINY),
            progress=False,
        )


def test_group_occlusions_hide_several_markers_together():
    """``group``: that share of training chunks also loses 3 or more markers over the same
    frames; with 0 (the default) it draws nothing, so the shipped model's recipe gives the
    masks it was trained on."""
    from mocapkit.fill.lstm import bone_tree
    from mocapkit.fill.lstm._features import Featurizer
    from mocapkit.fill.lstm._skeleton import occlusion_weights
    from mocapkit.fill.lstm._train import _Sampler, _Sequence

    chains = body_chains(5, 4)
    trial = make_body_trial(300, rate=100.0, seed=3, n_segments=5, markers_per_segment=4)
    tree = bone_tree(trial.labels, chains)
    feat = Featurizer("bone", tree, np.ones(tree.n_markers), [0])
    weights = occlusion_weights(trial.labels)

    def masks(group):
        opts = TrainOptions(**{**TINY, "group": group})
        sampler = _Sampler([_Sequence(trial.positions, "t")], feat, opts, 2, weights)
        return sampler.masks(np.random.default_rng(0), 200)

    plain, grouped = masks(0.0), masks(1.0)
    # per chunk, the most markers hidden in one frame: at most 2 per plain gap (a marker
    # and a neighbour) and 4 gaps, up to 30 (here 19) with a group
    most = lambda m: m.sum(axis=2).max(axis=1)  # noqa: E731
    assert most(plain).max() <= 8
    assert most(grouped).min() >= 3 and most(grouped).max() > 8
    assert grouped.mean() > 1.5 * plain.mean()
    # a share that never comes up still draws a number per chunk: other masks follow;
    # with 0 nothing is drawn
    assert not np.array_equal(masks(1e-12), plain)
    with pytest.raises(MocapkitError, match="share of chunks"):
        train([trial], "unused", chains, options=TrainOptions(group=1.5), progress=False)
