"""``fill``: guarantees, method choice, report, PCA and model averaging."""

import numpy as np
import pytest
from fill_testutil import with_gaps

from mocapkit.errors import MocapkitError
from mocapkit.fill import METHOD_NAMES, analyze_gaps, fill, learn_segments, project_bones
from mocapkit.fill._pca import train_pca


@pytest.mark.parametrize("method", [m for m in METHOD_NAMES if m != "lstm"])
def test_observed_samples_never_change_and_filled_is_marked(body_trial, method):
    trial, mask = with_gaps(body_trial, [(1, 50, 8), (6, 100, 60), (13, 20, 30)])
    out, report = fill(trial, method=method)
    observed = ~trial.missing
    assert np.array_equal(out.positions[observed], trial.positions[observed])
    assert np.array_equal(out.filled, mask)  # every gap is interior and fillable here
    assert report["gaps_filled"] == 3 and report["samples_filled"] == mask.sum()
    assert out.log[-1]["step"] == "fill" and out.log[-1]["params"]["method"] == method
    assert trial.missing[mask].all()  # the input is untouched


def test_no_fill_before_first_or_after_last_observation(body_trial):
    trial, _ = with_gaps(body_trial, [(2, 0, 10), (3, 280, 20), (4, 100, 5)])
    out, report = fill(trial, method="spline")
    assert out.missing[:10, 2].all() and out.missing[280:, 3].all()
    assert not out.missing[:, 4].any()
    notes = {g["marker"]: g["note"] for g in report["left"]}
    assert "first or after the last" in notes[2] and report["gaps_filled"] == 1


def test_max_gap_leaves_long_gaps_and_reports_them(body_trial):
    trial, _ = with_gaps(body_trial, [(1, 50, 8), (6, 100, 60)])
    out, report = fill(trial, method="auto", max_gap=30)
    assert out.missing[100:160, 6].all() and not out.missing[:, 1].any()
    assert report["left"][0]["length"] == 60 and "max_gap" in report["left"][0]["note"]
    with pytest.raises(MocapkitError, match="max_gap"):
        fill(trial, max_gap=0)
    with pytest.raises(MocapkitError, match="unknown fill method"):
        fill(trial, method="magic")


def test_auto_uses_spline_short_and_averaging_long(body_trial):
    trial, mask = with_gaps(body_trial, [(1, 50, 8), (6, 100, 80)])
    out, report = fill(trial, method="auto")
    methods = {g["marker"]: g["method"] for g in report["filled"]}
    assert methods[1] in ("spline", "woltring")
    assert methods[6].startswith("average(")
    err = np.linalg.norm(out.positions[mask] - body_trial.positions[mask], axis=1)
    spline, _ = fill(trial, method="spline")
    err_s = np.linalg.norm(spline.positions[mask] - body_trial.positions[mask], axis=1)
    assert err.mean() < 0.2 * err_s.mean()  # rigid segments: averaging is near exact
    assert err.max() < 5.0  # mm


def test_long_gap_methods_beat_interpolation(body_trial):
    trial, mask = with_gaps(body_trial, [(5, 120, 100), (10, 60, 100)])
    err = {}
    for method in ("linear", "rigid", "pca", "average"):
        out, _ = fill(trial, method=method)
        err[method] = np.sqrt(
            np.mean(np.sum((out.positions[mask] - body_trial.positions[mask]) ** 2, axis=1))
        )
    assert err["rigid"] < 1e-3  # the synthetic segments are exactly rigid
    assert err["pca"] < err["linear"]
    assert err["average"] < 0.1 * err["linear"]


def test_pca_needs_training_frames():
    rng = np.random.default_rng(0)
    assert train_pca(rng.normal(size=(10, 4, 3)), np.arange(4.0)) is None
    model = train_pca(rng.normal(size=(200, 4, 3)), np.arange(4.0))
    assert model is not None and model.basis.shape[0] == 12


def test_gap_analysis_lists_visible_segment_neighbours(body_trial):
    trial, _ = with_gaps(body_trial, [(1, 50, 8), (2, 52, 3)])
    gaps = analyze_gaps(trial, learn_segments(body_trial))
    g1 = next(g for g in gaps if g.marker == 1)
    assert g1.visible_neighbours == ["S0M0", "S0M3"]  # S0M2 is missing inside the gap
    assert g1.frame == trial.first_frame + 50 and g1.interior


def test_bone_projection_restores_lengths():
    partners = np.array([[[0.0, 0, 0], [100.0, 0, 0]]] * 5)
    est = np.array([[50.0, 80.0, 0.0]] * 5)  # 94 mm from both: the bones are 60 long
    out = project_bones(est, partners, [(59.0, 61.0), (59.0, 61.0)])
    d = np.linalg.norm(out[:, None] - partners, axis=2)
    assert np.all((d > 58.9) & (d < 61.1))


def test_auto_weighs_a_matching_lstm_by_its_validation(body_trial, monkeypatch):
    lstm = pytest.importorskip("mocapkit.fill.lstm")
    calls = []

    def oracle(trial, mask=None, model=None):  # a perfect "network": the ground truth
        calls.append(int(mask.sum()))
        out = trial.copy()
        out.positions[mask] = body_trial.positions[mask]
        out.filled[mask] = True
        return out

    monkeypatch.setattr(lstm, "model_matches", lambda trial, model=None: True)
    monkeypatch.setattr(lstm, "fill_lstm", oracle)
    trial, mask = with_gaps(body_trial, [(6, 100, 80), (9, 150, 60)])
    out, report = fill(
        trial, method="auto", candidates=["spline", "pca"], bones=False, sigma=False
    )
    assert len(calls) == 2  # the gaps, then the validation stretches (no sigma refill)
    assert all("lstm" in g["method"] for g in report["filled"])
    assert np.abs(out.positions[mask] - body_trial.positions[mask]).max() < 1e-6
    only, _ = fill(trial, method="lstm")
    assert np.allclose(only.positions[mask], body_trial.positions[mask])
    off, rep_off = fill(trial, method="auto", lstm=False)
    assert not any("lstm" in g["method"] for g in rep_off["filled"])


def test_template_groups_and_links_guide_the_fill(body_trial):
    from mocapkit.template import Link, Marker, Template

    names = body_trial.labels
    tpl = Template(
        "body",
        [Marker(n) for n in names],
        links=[Link("S1M0", "S1M1", 0.0, 1.0)],  # a deliberately wrong length
        rigid_groups=[names[4 * s : 4 * s + 4] for s in range(5)],
    )
    trial, mask = with_gaps(body_trial, [(5, 120, 60)])
    out, report = fill(trial, method="rigid", template=tpl)
    assert report["filled"][0]["visible_neighbours"] == ["S1M0", "S1M2", "S1M3"]
    assert np.abs(out.positions[mask] - body_trial.positions[mask]).max() < 1e-6
    # with bones on, the template link (not the trial's lengths) is enforced
    out, _ = fill(trial, method="rigid", template=tpl, bones=True)
    d = np.linalg.norm(out.positions[mask] - out.positions[120:180, 4], axis=1)
    assert d.max() < 1.0 + 1e-6


def test_nothing_to_fill_and_absurd_coordinates_are_refused(body_trial):
    empty = body_trial.copy()
    empty.positions[:] = np.nan
    with pytest.raises(MocapkitError, match="nothing to fill"):
        fill(empty)
    huge, _ = with_gaps(body_trial, [(1, 50, 10)])
    huge.positions[5, 0, 0] = 1e308
    with pytest.raises(MocapkitError, match="not a physical"):
        fill(huge)
    with pytest.raises(MocapkitError, match="smoothing"):
        fill(body_trial, method="woltring", smoothing=float("nan"))


def test_short_gaps_pick_the_spline_from_tests_over_the_whole_trial(body_trial):
    """Short gaps get the cubic spline unless the Woltring spline wins clearly on hidden
    samples spread over the trial (also where dropouts leave no long whole stretch)."""
    from mocapkit.fill._fill import Problem, _short_method

    rng = np.random.default_rng(0)
    clean = body_trial.copy()
    clean.positions[rng.random(clean.missing.shape) < 0.3] = np.nan
    assert _short_method(Problem(clean), 3, 1) == "spline"
    noisy = body_trial.copy()
    noisy.positions += rng.normal(0.0, 5.0, noisy.positions.shape)  # 5 mm of noise
    noisy.positions[rng.random(noisy.missing.shape) < 0.1] = np.nan
    assert _short_method(Problem(noisy), 3, 1) == "woltring"


def test_averaging_trusts_the_learned_model_where_the_tests_are_too_short(body_trial):
    """A gap whose observed stretches beside it are under half its length cannot be judged
    on them: with the learned model first in line, it is taken alone; a gap with long
    enough stretches is averaged as before."""
    from mocapkit.fill._fill import Problem, average_fill

    def case(start, length):
        trial = body_trial.copy()
        m = trial.index("S2M1")
        trial.positions[start : start + length, m] = np.nan
        p = Problem(trial)
        truth = body_trial.positions[start : start + length, m]
        p.external["lstm"] = {(m, start, start + length): truth + 1.0}  # 1 mm off
        w = p.window(m, start, start + length, 2 * length + 30)
        return average_fill(p, w, ("lstm", "pattern", "rigid", "pca"))

    # 300 frames: a 150-frame gap at 40 leaves one 37-frame test stretch after it
    est, info = case(40, 150)
    assert info["weights"] == {"lstm": 1.0} and not info["errors"]
    np.testing.assert_allclose(est, body_trial.positions[40:190, body_trial.index("S2M1")] + 1.0)
    # a 60-frame gap at 120: 60-frame stretches on both sides; the model, which has no
    # estimate on them here, is left out of the average
    est, info = case(120, 60)
    assert info["errors"] and "lstm" not in info["weights"]
