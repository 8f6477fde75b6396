"""Gap-filling benchmark: accuracy on complete CMU and tennis captures, and speed.

Prints one JSON object:

- ``seed``: the seed paper's protocol (wrist + ankle, or both wrists and ankles, 0.1 s;
  wrist + ankle 100-300 frames) on each CMU file, every method on the same masks; RMSE in
  cm both as the seed defines it (Euclidean, Table 13) and over coordinates (the figure
  the issue quotes for MocapRecovery and the PCA implementations).
- ``kucherenko``: Kucherenko et al. 2018's protocol on one CMU file.
- ``tennis``: the real-looking gaps of ``kinematics_tennis_serve_nan.c3d`` scored against
  the complete file.
- ``speed``: a synthetic 10-minute, 60-marker, 100 Hz trial with 2 % missing in gaps of
  0.05-3 s, filled by ``auto`` on one thread, and the ratio to a plain cubic spline run of
  the same trial.

Usage: ``python benchmarks/bench_fill.py [--quick] [--data DIR] [--png OUT.png]``
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # the speed target is for one core

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from mocapkit.evaluate import protocols  # noqa: E402
from mocapkit.evaluate.metrics import fill_errors  # noqa: E402
from mocapkit.fill import fill  # noqa: E402
from mocapkit.io import read  # noqa: E402
from mocapkit.trial import Trial  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CMU = (
    "mocaprecovery/data/85_12.c3d",
    "mocaprecovery/data/135_02.c3d",
    "nimblephysics/data/c3d/cmu_02_05.c3d",
)
METHODS = ("linear", "spline", "woltring", "pattern", "rigid", "pca", "average", "auto")


def _r(value: float | None, digits: int) -> float | None:
    """Rounded; ``None`` (a method that filled nothing) stays ``None``."""
    return None if value is None else round(value, digits)


def _summary(result: dict) -> dict:
    out = {}
    for sc in result["scenarios"]:
        out[sc["name"]] = {
            m: {
                "rmse_cm": _r(r["rmse_cm"], 3),
                "rmse_coord_cm": _r(r["rmse_coord_cm"], 3),
                "mean_error_mm": _r(r["mean_error_mm"], 2),
                "unfilled": r["n_unfilled"],
                "seconds": r["seconds"],
            }
            for m, r in sc["results"].items()
        }
    return out


def _synthetic_long_trial(minutes: float = 10.0, rate: float = 100.0, seed: int = 0) -> Trial:
    """60 markers on 6 rigid segments of an articulated chain, with skin-like noise."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from conftest import make_body_trial

    t = make_body_trial(
        n_frames=int(minutes * 60 * rate),
        rate=rate,
        seed=seed,
        n_segments=6,
        markers_per_segment=10,
    )
    rng = np.random.default_rng(seed)
    t.positions += rng.normal(scale=0.5, size=t.positions.shape)
    return t


def _with_gaps(t: Trial, fraction: float, seed: int = 0) -> tuple[Trial, np.ndarray]:
    rng = np.random.default_rng(seed)
    mask = np.zeros(t.missing.shape, dtype=bool)
    lengths = np.concatenate([np.full(8, 5), np.full(4, 20), [60, 150, 300]])
    n_gap = int(fraction * mask.size / lengths.mean())
    for _ in range(n_gap):
        n = int(rng.choice(lengths))
        s = int(rng.integers(1, t.n_frames - n - 1))
        mask[s : s + n, int(rng.integers(t.n_markers))] = True
    out = t.copy()
    out.positions[mask] = np.nan
    return out, mask


def speed(quick: bool) -> dict:
    truth = _synthetic_long_trial(minutes=2.0 if quick else 10.0)
    trial, mask = _with_gaps(truth, 0.02)
    t0, c0 = time.perf_counter(), time.process_time()
    ref, _ = fill(trial, method="spline")
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    out, report = fill(trial, method="auto", lstm=False)
    t_auto, c_auto = time.perf_counter() - t0, time.process_time() - c0
    # CPU time is the one-core figure: the machine is shared, wall time includes waiting
    return {
        "frames": truth.n_frames,
        "markers": truth.n_markers,
        "rate": truth.rate,
        "gaps": report["n_gaps"],
        "missing_fraction": round(float(mask.mean()), 4),
        "auto_cpu_seconds": round(c_auto, 2),
        "auto_wall_seconds": round(t_auto, 2),
        "spline_cpu_seconds": round(c_ref, 2),
        "spline_wall_seconds": round(t_ref, 2),
        "auto_over_spline_cpu": round(c_auto / c_ref, 2),
        "auto_rmse_mm": round(fill_errors(truth, out, mask)["rmse_cm"] * 10, 2),
        "spline_rmse_mm": round(fill_errors(truth, ref, mask)["rmse_cm"] * 10, 2),
    }


def tennis(data: Path) -> dict:
    truth = read(data / "kineticstoolkit/data/kinematics_tennis_serve.c3d")
    holes = read(data / "kineticstoolkit/data/kinematics_tennis_serve_nan.c3d")
    mask = holes.missing & ~truth.missing
    out = {}
    for m in METHODS:
        t0 = time.perf_counter()
        filled, _ = fill(holes, method=m)
        e = fill_errors(truth, filled, mask)
        out[m] = {
            "rmse_cm": _r(e["rmse_cm"], 3),
            "rmse_coord_cm": _r(e["rmse_coord_cm"], 3),
            "mean_error_mm": _r(e["mean_error_mm"], 2),
            "unfilled": e["n_unfilled"],
            "seconds": round(time.perf_counter() - t0, 2),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one CMU file, 2 repeats, 2 minutes")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--png", help="plot of error against gap length (first CMU file)")
    args = ap.parse_args(argv)
    result: dict = {"speed": speed(args.quick)}
    if not args.data.is_dir():
        result["skipped"] = f"real data not found at {args.data}"
        print(json.dumps(result, indent=1))
        return 0
    result["tennis"] = tennis(args.data)
    result["seed"] = {}
    for k, rel in enumerate(CMU[:1] if args.quick else CMU):
        res = protocols.run_protocol(
            read(args.data / rel), "seed", list(METHODS), repeats=2 if args.quick else 6, seed=0
        )
        result["seed"][rel] = _summary(res)
        if k == 0 and args.png:
            import matplotlib

            matplotlib.use("Agg")
            from mocapkit.plot import plot_fill_errors

            fig, _ = plot_fill_errors(res, metric="rmse_coord_cm")
            fig.savefig(args.png, dpi=110, bbox_inches="tight")
    res = protocols.run_protocol(
        read(args.data / CMU[0]),
        "kucherenko",
        ["linear", "spline", "woltring", "pca", "auto"],
        seed=0,
    )
    result["kucherenko"] = {CMU[0]: _summary(res)}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
