"""Benchmark the LSTM fills against interpolation and the classical suite.

Every method is scored on the same masks, on the held-out test part (the last 20 %) of each
CMU capture the default model was trained on (the issue's held-out trials, jump turn 85_02
and basketball, are not in ../shared/data).  Protocols: the seed's (Table 13: 2 or 4
markers for 0.1 s; Fig. 20: 100-300 frames) and Kucherenko et al.'s.  Also: how much bone
lengths change in filled markers, and the inference speed on one minute of 41-marker
120 Hz data.  Prints JSON.

    python benchmarks/bench_lstm.py [--methods linear,spline,bilstm] [--model NAME=DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
FILES = {
    "135_02": "mocaprecovery/data/135_02.c3d",
    "85_12": "mocaprecovery/data/85_12.c3d",
    "cmu_02_05": "nimblephysics/data/c3d/cmu_02_05.c3d",
}
METHODS = ("linear", "spline", "average", "auto", "raw-lstm", "lstm", "bilstm", "bilstm-noedge")


def test_part(trial):
    from mocapkit.fill.lstm._train import split_ranges

    a, b = split_ranges(trial.n_frames, 0.1, 0.2)["test"]
    out = trial.copy()
    out.positions = np.ascontiguousarray(trial.positions[a:b])
    out.filled = trial.filled[a:b].copy()
    out.residuals = None if trial.residuals is None else trial.residuals[a:b].copy()
    out.first_frame = trial.first_frame + a
    return out


def bone_deviation(truth, filled, mask, tree_cols) -> float:
    """Mean |filled length - true length| (mm) of bones with a hidden end, hidden frames."""
    dev = []
    for k, p in tree_cols:
        rows = mask[:, k] | mask[:, p]
        if rows.any():
            d = np.linalg.norm(filled.positions[rows, k] - filled.positions[rows, p], axis=1)
            t = np.linalg.norm(truth.positions[rows, k] - truth.positions[rows, p], axis=1)
            dev.append(np.abs(d - t))
    return float(np.nanmean(np.concatenate(dev))) if dev else float("nan")


def scenarios(truth, protocol, repeats):
    """The protocol's scenarios, ``repeats`` placements each, leaving out gaps too long
    for a short test part."""
    from mocapkit.errors import MocapkitError
    from mocapkit.evaluate.protocols import SEED_LONG_GAPS, build_scenarios, seed_scenarios

    if protocol != "seed":  # another random marker set (and dropout) per repeat
        return [
            sc
            for seed in range(repeats)
            for sc in build_scenarios(truth, protocol, seed=seed, repeats=repeats)
        ]
    out = seed_scenarios(truth, 0, long_gaps=(), repeats=repeats)
    for g in SEED_LONG_GAPS:
        # a gap length of context on each side where the test part allows, else 2/3 of it
        # (300 frames need 1050 of the 1040 and 900 frames of the two long test parts)
        for context in (1.0, 2 / 3):
            try:
                more = seed_scenarios(truth, 0, long_gaps=(g,), repeats=repeats, context=context)[
                    2:
                ]
            except MocapkitError:
                more = []
            if more:
                out += more
                break
    return out


def run(truth, protocol, methods, tree_cols, repeats=6):
    from mocapkit.evaluate.protocols import prepare_truth, score_methods

    truth = prepare_truth(truth, protocol)

    def bones(t, filled, mask):
        return {"bone_dev_mm": round(bone_deviation(t, filled, mask, tree_cols), 2)}

    rows = []
    for sc in score_methods(truth, scenarios(truth, protocol, repeats), methods, extra=bones):
        res = {
            name: {
                "rmse_cm": round(r["rmse_cm"], 3),
                "rmse_coord_cm": round(r["rmse_coord_cm"], 3),
                "bone_dev_mm": r["bone_dev_mm"],
                "seconds": r["seconds"],
            }
            for name, r in sc["results"].items()
        }
        rows.append(
            {
                "scenario": sc["name"],
                "group": sc["group"],
                "gap_frames": sc["gap_frames"],
                "results": res,
            }
        )
        print(json.dumps({"protocol": protocol, **rows[-1]}), file=sys.stderr)
    return rows


def speed(repeats: int = 5) -> dict:
    """Seconds to fill one minute of 41-marker 120 Hz data (135_02 tiled), 10 % hidden
    (medians of ``repeats`` runs)."""
    import torch

    from mocapkit.evaluate.corruption import random_gap_mask
    from mocapkit.evaluate.protocols import METHODS as REGISTRY
    from mocapkit.evaluate.protocols import hide
    from mocapkit.fill.lstm import fill_lstm, load_model
    from mocapkit.io import read

    base = read(DATA / FILES["135_02"])
    truth = base.copy()
    reps = int(np.ceil(7200 / base.n_frames))
    truth.positions = np.ascontiguousarray(np.concatenate([base.positions] * reps)[:7200])
    truth.filled = np.zeros(truth.positions.shape[:2], dtype=bool)
    mask = random_gap_mask(truth.missing.shape, 60, 0.1, np.random.default_rng(0))
    trial = hide(truth, mask, note="speed")
    model = load_model()
    fill_lstm(trial, model=model)  # warm up
    out = {
        "frames": 7200,
        "markers": 41,
        "rate": 120.0,
        "torch_threads": torch.get_num_threads(),
        "hidden_fraction": round(float(mask.mean()), 3),
        "repeats": repeats,
    }

    def timed(run) -> float:  # the median of `repeats` runs: the machine is shared
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        return round(float(np.median(times)), 3)

    out["bilstm_seconds"] = timed(lambda: fill_lstm(trial, model=model))
    out["bilstm_all_phases_seconds"] = timed(lambda: fill_lstm(trial, model=model, phases=None))
    # the fast path: no neighbourhood fit
    out["bilstm_no_fit_seconds"] = timed(lambda: fill_lstm(trial, model=model, fit=False))
    out["linear_seconds"] = timed(lambda: REGISTRY["linear"](trial))
    out["x_real_time"] = round(60.0 / out["bilstm_seconds"], 1)
    for key in ("bilstm", "bilstm_no_fit"):
        out[f"{key}_vs_linear"] = round(
            out[f"{key}_seconds"] / max(out["linear_seconds"], 1e-9), 1
        )
    out["bilstm_seconds_with_load"] = timed(lambda: fill_lstm(trial))  # loading the model
    return out


def summarize(results: dict, methods) -> dict:
    """Mean RMSE (cm) per method over files, by scenario."""
    table: dict[str, dict[str, list]] = {}
    for rows in results.values():
        for r in rows:
            for m, v in r["results"].items():
                table.setdefault(r["scenario"], {}).setdefault(m, []).append(v["rmse_cm"])
    return {sc: {m: round(float(np.mean(v)), 3) for m, v in d.items()} for sc, d in table.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        help="NAME=DIR: evaluate a model directory as NAME (and NAME-noedge)",
    )
    ap.add_argument("--files", default=",".join(FILES))
    ap.add_argument("--protocols", default="seed,kucherenko")
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    from functools import partial

    from mocapkit.evaluate.protocols import register_method
    from mocapkit.fill.lstm import CMU41_CHAINS, bone_tree
    from mocapkit.fill.lstm._evaluate import _fill
    from mocapkit.io import read

    for spec in args.model:
        name, path = spec.split("=", 1)
        register_method(name, partial(_fill, Path(path)))
        register_method(f"{name}-noedge", partial(_fill, Path(path), match_edges=False))
    methods = args.methods.split(",")
    report = {
        "data": "last 20 % of each file (the default model's test split)",
        "methods": methods,
        "protocols": {},
    }
    for protocol in filter(None, args.protocols.split(",")):  # "": the speed alone
        per_file = {}
        for key in args.files.split(","):
            truth = test_part(read(DATA / FILES[key]))
            tree = bone_tree([s for s in truth.stripped_labels], CMU41_CHAINS)
            tree_cols = [(k, int(p)) for k, p in enumerate(tree.parent) if p >= 0]
            per_file[key] = run(truth, protocol, methods, tree_cols, args.repeats)
        report["protocols"][protocol] = {
            "mean_rmse_cm": summarize(per_file, methods),
            "per_file": per_file,
        }
    if not args.no_speed:
        report["speed"] = speed()
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
