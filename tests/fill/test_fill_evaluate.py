"""Fill evaluation: metrics, corruption masks, protocols and the error plot."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mocapkit.errors import MocapkitError  # noqa: E402
from mocapkit.evaluate import corruption, metrics, protocols  # noqa: E402
from mocapkit.plot import plot_fill_errors  # noqa: E402


def test_metrics_of_a_known_offset(body_trial):
    mask = np.zeros(body_trial.missing.shape, dtype=bool)
    mask[10:20, 3] = True
    est = body_trial.copy()
    est.positions[mask] += [10.0, 0.0, 0.0]  # 1 cm along x
    e = metrics.fill_errors(body_trial, est, mask)
    assert e["rmse_cm"] == pytest.approx(1.0)
    assert e["rmse_coord_cm"] == pytest.approx(1 / np.sqrt(3))
    assert e["rmse_xyz_cm"] == pytest.approx([1.0, 0.0, 0.0])
    assert e["mean_error_mm"] == pytest.approx(10.0) and e["n_samples"] == 10
    est.positions[12, 3] = np.nan
    assert metrics.fill_errors(body_trial, est, mask)["n_unfilled"] == 1
    est.positions[mask] = np.nan  # nothing filled: null scores and a reason, never NaN
    e = metrics.fill_errors(body_trial, est, mask)
    assert e["rmse_cm"] is None and e["rmse_xyz_cm"] == [None] * 3 and e["error"]
    assert metrics.mm_per_unit("m") == 1000.0
    with pytest.raises(MocapkitError, match="unit"):
        metrics.mm_per_unit("furlong")


def test_masks_are_reproducible_and_valid():
    rng = lambda: np.random.default_rng(7)  # noqa: E731
    a = corruption.spaced_starts(1000, 50, 5, rng())
    assert a == corruption.spaced_starts(1000, 50, 5, rng())
    assert all(b - a_ >= 100 for a_, b in zip(a, a[1:], strict=False)) and a[0] >= 50
    d = corruption.dropout_mask((500, 10), 0.2, rng(), markers=[1, 2, 3])
    assert 0.15 < d[:, 1:4].mean() < 0.25 and not d[:, 4:].any() and not d[[0, -1]].any()
    g = corruption.random_gap_mask((1000, 3), 20, 0.1, rng())
    assert np.allclose(g.mean(axis=0), 0.1, atol=0.03)
    with pytest.raises(MocapkitError, match="too few"):
        corruption.spaced_starts(30, 50, 1, rng())


def test_seed_protocol_scores_every_method_on_the_same_masks(fill_cmu_like):
    res = protocols.run_protocol(
        fill_cmu_like, "seed", methods=["linear", "spline", "auto"], repeats=2
    )
    names = [s["name"] for s in res["scenarios"]]
    assert names[:2] == ["2 markers, 12 frames", "4 markers, 12 frames"]
    assert "2 markers, 150 frames" in names and "2 markers, 300 frames" not in names
    for sc in res["scenarios"]:
        assert set(sc["results"]) == {"linear", "spline", "auto"}
        n = {r["n_samples"] for r in sc["results"].values()}
        assert n == {sc["hidden_samples"]}  # the same samples, all filled
    short = res["scenarios"][0]["results"]
    assert short["auto"]["rmse_cm"] <= short["spline"]["rmse_cm"] * 1.05
    longest = res["scenarios"][-1]["results"]
    assert longest["auto"]["rmse_cm"] < 0.5 * longest["linear"]["rmse_cm"]
    again = protocols.run_protocol(fill_cmu_like, "seed", methods=["linear"], repeats=2)
    assert again["scenarios"][0]["results"]["linear"] == short["linear"] | {
        "seconds": again["scenarios"][0]["results"]["linear"]["seconds"]
    }
    fig, ax = plot_fill_errors(res)
    assert len(ax.lines) == 6  # 3 methods x (2 and 4 markers)


def test_kucherenko_protocol_centres_on_the_pelvis(fill_cmu_like):
    sc = protocols.build_scenarios(
        protocols.prepare_truth(fill_cmu_like, "kucherenko"), "kucherenko", seed=1, gap_frames=100
    )
    assert [s.name for s in sc][:3] == [
        "3 markers, 100 frames",
        "5 markers, 100 frames",
        "15 markers, 100 frames",
    ]
    fixed = sc[0].mask
    assert fixed[120:220].any(axis=0).sum() == 3 and not fixed[:120].any()
    assert not fixed[:, :4].any()  # the pelvis stays
    drop = [s for s in sc if s.group == "dropout"]
    assert [round(s.fraction, 1) for s in drop] == [0.1, 0.2, 0.3]
    res = protocols.run_protocol(fill_cmu_like, "kucherenko", methods=["spline"], gap_frames=100)
    centred = protocols.prepare_truth(fill_cmu_like, "kucherenko")
    assert np.allclose(centred.positions[:, :4].mean(axis=1), 0.0)
    assert all(s["results"]["spline"]["n_unfilled"] == 0 for s in res["scenarios"])


def test_registry_is_extensible(fill_cmu_like):
    def shift(trial):
        out, _ = protocols.METHODS["linear"](trial), None
        return out

    protocols.register_method("shifted-linear", shift)
    try:
        res = protocols.run_protocol(
            fill_cmu_like, "random", methods=["shifted-linear"], gap_frames=10
        )
        assert res["scenarios"][0]["results"]["shifted-linear"]["n_unfilled"] == 0
    finally:
        protocols.METHODS.pop("shifted-linear")
    with pytest.raises(MocapkitError, match="unknown method"):
        protocols.run_protocol(fill_cmu_like, "random", methods=["nope"])
    with pytest.raises(MocapkitError, match="unknown protocol"):
        protocols.run_protocol(fill_cmu_like, "other", methods=["linear"])


def test_seed_long_gaps_fit_shorter_trials_with_less_context(fill_cmu_like):
    """600 frames hold a 150-frame gap with 150 frames of context on each side (3.5 gap
    lengths), not a 200-frame one; with 2/3 of a gap length of context they do."""
    full = protocols.seed_scenarios(fill_cmu_like, long_gaps=(150, 200), repeats=2)
    assert [s.gap_frames for s in full[2:]] == [150]
    less = protocols.seed_scenarios(fill_cmu_like, long_gaps=(200,), repeats=2, context=2 / 3)
    mask = less[2].mask
    rows = np.flatnonzero(mask.any(axis=1))
    assert less[2].gap_frames == 200 and rows.size == 200 * (len(rows) // 200)
    assert rows.min() >= 133 and rows.max() < 600 - 133  # the context on both sides
