"""Fill uncertainty benchmark: is the stated sigma of filled samples calibrated?

Every method of :func:`mocapkit.fill.fill` fills the same masks; for each it reports the
RMSE (cm, over coordinates), the coverage of the 95 % radius (the share of hidden samples
whose 3D error is at most ``2.795 * sigma``) and the median stated sigma (mm). Scenarios:

- ``test_parts``: the seed and Kucherenko protocols on the held-out last 20 % of each CMU
  file (:func:`bench_lstm.test_part`, :func:`bench_lstm.scenarios`), captures the learned
  model never saw;
- ``whole_files``: the scenarios of ``bench_fill.py`` (the seed protocol on each CMU file,
  Kucherenko's on the first, the tennis serve's own gaps);
- ``calibration`` (``--parts calibration``): random gaps in captures that neither a
  benchmark nor a test scores (two runs, a sprint, a stair descent, a sprint start), where
  :data:`mocapkit.fill._sigma.INFLATION` and ``TRIAL_WEIGHT`` were chosen.

``--png`` draws the reliability diagram (RMS error per coordinate against the stated
sigma, samples binned by sigma) of the test parts.

Usage: ``python benchmarks/bench_fill_uncertainty.py [--quick] [--png docs/fill_uncertainty.png]``
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_fill  # noqa: E402
import bench_lstm  # noqa: E402
from mocapkit.evaluate import protocols  # noqa: E402
from mocapkit.evaluate.corruption import hide, random_gap_mask  # noqa: E402
from mocapkit.fill import fill  # noqa: E402
from mocapkit.fill._sigma import RADIUS_95  # noqa: E402
from mocapkit.io import read  # noqa: E402
from mocapkit.units import mm_per_unit  # noqa: E402

METHODS = bench_fill.METHODS[:-1] + ("lstm", "auto")
# where INFLATION was chosen; the tests' capture (ezc3d-testFiles/Qualisys.c3d) is not here
CALIBRATION = (
    "opensim-models/Pipelines/Rajagopal/ExpData/motion_capture_run.trc",
    "btkdata/Input/TRCSamples/SprintMotion.trc",
    "addbiomechanics/server/engine/tests/data/stairdown/markers.trc",
    "nimblephysics/data/c3d/JA1Gait35.c3d",
    "opensim-models/Pipelines/Hamner/subject02_running.trc",
)


class Pool:
    """(error, sigma) pairs in mm of every scored sample, per method."""

    def __init__(self):
        self.pairs: dict[str, list[np.ndarray]] = {}

    def add(self, method: str, err: np.ndarray, sig: np.ndarray) -> None:
        self.pairs.setdefault(method, []).append(np.column_stack([err, sig]))

    def get(self, method: str) -> np.ndarray:
        return np.concatenate(self.pairs.get(method) or [np.empty((0, 2))])


def score(truth, trial, mask, method: str, pool: Pool | None) -> dict:
    """Fill ``trial`` with ``method`` and score the ``mask`` samples against ``truth``."""
    t0 = time.perf_counter()
    try:
        out, _ = fill(trial, method=method)
    except Exception as exc:  # noqa: BLE001 - a method that cannot run is reported
        return {"error": str(exc).splitlines()[0]}
    seconds = time.perf_counter() - t0
    mm = mm_per_unit(truth.units)
    err = np.linalg.norm(out.positions[mask] - truth.positions[mask], axis=1) * mm
    sig = out.fill_sigma[mask] * mm if out.fill_sigma is not None else np.full(err.size, np.nan)
    ok = np.isfinite(err)
    if pool is not None:
        pool.add(method, err[ok], sig[ok])
    return summary(err[ok], sig[ok]) | {"unfilled": int((~ok).sum()), "seconds": round(seconds, 2)}


def summary(err: np.ndarray, sig: np.ndarray) -> dict:
    if err.size == 0:
        return {"rmse_coord_cm": None, "coverage_95": None, "median_sigma_mm": None, "n": 0}
    # the factor on sigma that would make the coverage exactly 95 % here
    factor = float(np.nanquantile(err / np.maximum(sig, 1e-12), 0.95)) / RADIUS_95
    return {
        "rmse_coord_cm": round(float(np.sqrt(np.mean(err**2) / 3)) / 10, 3),
        "coverage_95": round(float(np.mean(err <= RADIUS_95 * sig)), 3),
        "median_sigma_mm": round(float(np.nanmedian(sig)), 2),
        "n": int(err.size),
        "factor_for_95": round(factor, 3),
    }


def run_scenarios(truth, scenarios, methods, pool: Pool | None) -> dict:
    out = {}
    for sc in scenarios:
        mask = sc.mask & ~truth.missing
        trial = hide(truth, mask, note=sc.name)
        res = {m: score(truth, trial, mask, m, pool) for m in methods}
        out[sc.name] = res
        print(
            json.dumps({"scenario": sc.name, **{m: r.get("coverage_95") for m, r in res.items()}}),
            file=sys.stderr,
        )
    return out


def test_parts(
    data: Path, methods, repeats: int, files, pool: Pool, protocol_names=("seed", "kucherenko")
) -> dict:
    out = {}
    for key in files:
        truth = bench_lstm.test_part(read(data / bench_lstm.FILES[key]))
        for protocol in protocol_names:
            t = protocols.prepare_truth(truth, protocol)
            out[f"{key} {protocol}"] = run_scenarios(
                t, bench_lstm.scenarios(t, protocol, repeats), methods, pool
            )
    return out


def whole_files(data: Path, methods, repeats: int, files, pool: Pool) -> dict:
    out = {}
    for rel in files:
        truth = read(data / rel)
        out[f"{rel} seed"] = run_scenarios(
            truth, protocols.build_scenarios(truth, "seed", 0, repeats=repeats), methods, pool
        )
    truth = protocols.prepare_truth(read(data / bench_fill.CMU[0]), "kucherenko")
    out[f"{bench_fill.CMU[0]} kucherenko"] = run_scenarios(
        truth, protocols.build_scenarios(truth, "kucherenko", 0), methods, pool
    )
    truth = read(data / "kineticstoolkit/data/kinematics_tennis_serve.c3d")
    holes = read(data / "kineticstoolkit/data/kinematics_tennis_serve_nan.c3d")
    mask = holes.missing & ~truth.missing
    out["tennis serve, its own gaps"] = {m: score(truth, holes, mask, m, pool) for m in methods}
    return out


def calibration(data: Path, methods, pool: Pool, lengths=(6, 30, 120)) -> dict:
    out = {}
    for rel in CALIBRATION:
        truth = read(data / rel)
        keep = ~truth.missing.any(axis=0)  # markers complete enough to score
        for length in lengths:
            rng = np.random.default_rng([1, length])
            cols = np.flatnonzero(keep)
            mask = random_gap_mask(truth.missing.shape, length, 0.02, rng, markers=cols)
            mask &= ~truth.missing
            trial = hide(truth, mask)
            out[f"{rel} {length}"] = {m: score(truth, trial, mask, m, pool) for m in methods}
    return out


def pooled(pool: Pool, methods) -> dict:
    return {m: summary(*pool.get(m).T) for m in methods if pool.get(m).size}


def reliability_png(pool: Pool, methods, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    top = 1.0
    for m in methods:
        pairs = pool.get(m)
        pairs = pairs[np.isfinite(pairs).all(axis=1) & (pairs[:, 1] > 0)]
        if len(pairs) < 50:
            continue
        order = np.argsort(pairs[:, 1])
        bins = np.array_split(pairs[order], 10)
        s = [b[:, 1].mean() for b in bins]
        e = [np.sqrt(np.mean(b[:, 0] ** 2) / 3) for b in bins]
        ax.loglog(
            s,
            e,
            "o-" if m == "auto" else ".-",
            lw=2.2 if m == "auto" else 1,
            label=m,
            ms=5 if m == "auto" else 3,
        )
        top = max(top, max(s), max(e))
    ax.loglog([0.1, top * 1.5], [0.1, top * 1.5], "k--", lw=0.8, label="calibrated")
    ax.set_xlabel("stated sigma, mm (mean of a decile)")
    ax.set_ylabel("RMS error per coordinate, mm")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one CMU file, 2 repeats")
    ap.add_argument("--data", type=Path, default=bench_fill.DATA)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument(
        "--parts",
        default="test_parts,whole_files",
        help="test_parts, whole_files, calibration (comma-separated)",
    )
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--protocols", default="seed,kucherenko", help="of the test parts")
    ap.add_argument("--png", help="reliability diagram of the test parts")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(json.dumps({"skipped": f"real data not found at {args.data}"}))
        return 0
    methods = args.methods.split(",")
    repeats = 2 if args.quick else args.repeats
    keys = list(bench_lstm.FILES)[:1] if args.quick else list(bench_lstm.FILES)
    cmu = bench_fill.CMU[:1] if args.quick else bench_fill.CMU
    parts = args.parts.split(",")
    result: dict = {
        "radius_95_sigmas": RADIUS_95,
        "methods": methods,
        "coverage": "share of hidden samples with 3D error <= 2.795 sigma",
    }
    pools = {}
    for part in parts:
        pools[part] = Pool()
        t0 = time.perf_counter()
        if part == "test_parts":
            rows = test_parts(
                args.data, methods, repeats, keys, pools[part], args.protocols.split(",")
            )
        elif part == "whole_files":
            rows = whole_files(args.data, methods, repeats, cmu, pools[part])
        else:
            rows = calibration(args.data, methods, pools[part])
        result[part] = {
            "pooled": pooled(pools[part], methods),
            "scenarios": rows,
            "seconds": round(time.perf_counter() - t0, 1),
        }
    if args.png and "test_parts" in pools:
        reliability_png(
            pools["test_parts"],
            methods,
            args.png,
            "CMU test parts (never seen by the learned model), seed + Kucherenko masks",
        )
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
