"""The stated uncertainty of filled samples (issue 18): ``Trial.fill_sigma``, the report's
``sigma_mm``, C3D round-trip, ``--max-sigma`` and calibration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocapkit.cli import main
from mocapkit.errors import MocapkitError
from mocapkit.fill import fill
from mocapkit.fill._sigma import RADIUS_95, choose_stretches, edge_distance, gap_groups
from mocapkit.io import read, write

CLASSICAL = ("linear", "spline", "woltring", "pattern", "rigid", "pca", "average", "auto")


@pytest.fixture
def noisy(make_trial):
    t = make_trial(n_frames=900, rate=100.0, seed=2)
    t.positions += np.random.default_rng(2).normal(scale=0.3, size=t.positions.shape)
    return t


def _gaps(truth, spec):
    """``truth`` with (marker, start, length) hidden, and the mask."""
    mask = np.zeros(truth.missing.shape, dtype=bool)
    for m, s, n in spec:
        mask[s : s + n, m] = True
    t = truth.copy()
    t.positions[mask] = np.nan
    return t, mask


def _random_spec(truth, n, lengths, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        length = int(rng.choice(lengths))
        out.append(
            (
                int(rng.integers(truth.n_markers)),
                int(rng.integers(20, truth.n_frames - length - 20)),
                length,
            )
        )
    return out


@pytest.mark.parametrize("method", CLASSICAL)
def test_every_method_states_a_sigma_for_every_filled_sample(noisy, method):
    trial, mask = _gaps(noisy, [(1, 100, 12), (4, 300, 40), (7, 600, 90)])
    out, report = fill(trial, method=method)
    assert out.fill_sigma.shape == (trial.n_frames, trial.n_markers)
    assert out.fill_sigma.dtype == np.float64
    assert np.isnan(out.fill_sigma[~out.filled]).all()  # observed: none stated
    got = out.fill_sigma[out.filled]
    assert got.size and np.isfinite(got).all() and (got > 0).all()
    for g in report["filled"]:
        assert len(g["sigma_mm"]) == g["length"]
        assert g["sigma_source"] in ("validation", "pooled", "prior")
    # filling never changes an observed sample
    observed = ~trial.missing
    assert np.array_equal(out.positions[observed], trial.positions[observed])


def test_sigma_grows_away_from_the_gap_edges(noisy):
    trial, _ = _gaps(noisy, [(3, 200, 80)])
    out, report = fill(trial, method="spline")
    s = np.array(report["filled"][0]["sigma_mm"])
    assert s[40] >= s[0] and s[40] >= s[-1]
    assert edge_distance(5).tolist() == [1, 2, 3, 2, 1]


def test_sigma_is_off_on_request_and_max_sigma_needs_it(noisy):
    trial, _ = _gaps(noisy, [(1, 100, 12)])
    out, report = fill(trial, method="spline", sigma=False)
    assert out.fill_sigma is None and report["filled"][0]["sigma_mm"] is None
    with pytest.raises(MocapkitError, match="max_sigma"):
        fill(trial, sigma=False, max_sigma=3.0)
    with pytest.raises(MocapkitError, match="max_sigma"):
        fill(trial, max_sigma=-1.0)


def test_stretches_copy_the_gap_and_stay_apart(noisy):
    trial, _ = _gaps(noisy, [(1, 100, 20), (2, 100, 20), (5, 400, 30)])
    out, report = fill(trial, method="spline")
    from mocapkit.fill._analysis import analyze_gaps

    gaps = [g for g in analyze_gaps(trial) if g.interior]
    groups = gap_groups(gaps)
    assert sorted(len(g) for g in groups) == [1, 2]  # markers 1 and 2 together
    stretches = choose_stretches(~trial.missing, groups)
    assert stretches
    for st in stretches:
        assert (~trial.missing[st.a : st.b, st.markers]).all()  # truth is known there
        assert st.b - st.a in (20, 10, 5, 30, 15, 7)


def test_filled_sample_sigma_round_trips_through_c3d_and_trc(noisy, tmp_path):
    trial, _ = _gaps(noisy, [(1, 100, 12), (4, 300, 40)])
    out, _ = fill(trial, method="auto")
    for name in ("f.c3d", "f.trc"):
        write(out, tmp_path / name)
        back = read(tmp_path / name)
        assert back.fill_sigma is not None
        assert np.array_equal(np.isnan(back.fill_sigma), np.isnan(out.fill_sigma))
        assert np.allclose(back.fill_sigma, out.fill_sigma, rtol=2e-3, equal_nan=True)
    # a trial without sigma written over that file's source drops the stale parameter
    plain = read(tmp_path / "f.c3d")
    plain.fill_sigma = None
    write(plain, tmp_path / "g.c3d")
    assert read(tmp_path / "g.c3d").fill_sigma is None


def test_cli_report_and_max_sigma_leave_uncertain_samples_empty(noisy, tmp_path, capsys):
    trial, mask = _gaps(noisy, [(1, 100, 6), (4, 300, 150)])
    src = tmp_path / "in.c3d"
    write(trial, src)
    assert (
        main(
            [
                "fill",
                str(src),
                "-o",
                str(tmp_path / "a.c3d"),
                "--method",
                "spline",
                "--report",
                str(tmp_path / "a.json"),
            ]
        )
        == 0
    )
    rep = json.loads((tmp_path / "a.json").read_text())
    sig = {g["length"]: g["sigma_mm"] for g in rep["filled"]}
    assert len(sig[6]) == 6 and len(sig[150]) == 150
    cut = float(np.median(sig[150]))  # above the short gap, inside the long one
    assert max(sig[6]) < cut
    assert (
        main(
            [
                "fill",
                str(src),
                "-o",
                str(tmp_path / "b.c3d"),
                "--method",
                "spline",
                "--max-sigma",
                str(cut),
                "--report",
                str(tmp_path / "b.json"),
            ]
        )
        == 0
    )
    rep = json.loads((tmp_path / "b.json").read_text())
    b = read(tmp_path / "b.c3d")
    assert b.filled[100:106, 1].all()  # the sure gap is filled whole
    long = b.missing[300:450, 4]
    assert long.any() and not long.all()  # its uncertain middle is left empty
    left = [g for g in rep["left"] if g["marker"] == 4]
    assert left and all("max_sigma" in g["note"] for g in left)
    assert sum(g["length"] for g in left) == int(long.sum())
    entry = next(g for g in rep["filled"] if g["marker"] == 4)
    assert sum(v is None for v in entry["sigma_mm"]) == int(long.sum())
    assert np.isnan(b.fill_sigma[300:450, 4][long]).all()
    capsys.readouterr()
    assert main(["fill", str(src), "-o", str(tmp_path / "c.c3d"), "--max-sigma", "0"]) == 2
    assert "--max-sigma" in capsys.readouterr().err


def _coverage(truth, out, mask):
    err = np.linalg.norm(out.positions[mask] - truth.positions[mask], axis=1)
    sig = out.fill_sigma[mask]
    ok = np.isfinite(err)
    return float(np.mean(err[ok] <= RADIUS_95 * sig[ok]))


def test_calibrated_on_synthetic_gaps(noisy):
    spec = _random_spec(noisy, 30, (8, 25, 60), seed=5)
    trial, mask = _gaps(noisy, spec)
    for method in ("spline", "auto"):
        out, _ = fill(trial, method=method)
        assert 0.85 <= _coverage(noisy, out, mask) <= 1.0, method


def test_calibrated_on_a_real_capture_it_never_saw(data):
    truth = read(data("ezc3d-testFiles/Qualisys.c3d"))
    keep = np.flatnonzero(~truth.missing.any(axis=0))
    truth = truth.select([truth.labels[c] for c in keep])
    spec = _random_spec(truth, 24, (10, 30), seed=7)
    trial, mask = _gaps(truth, spec)
    out, report = fill(trial, method="auto")
    assert len(report["filled"]) >= 20
    assert 0.90 <= _coverage(truth, out, mask) <= 0.99
