"""Labeling accuracy on real labeled trials (issue 5 target): labels stripped, points
shuffled per frame, 5 markers occluded and 3 ghosts (near the body, short-lived) per
frame. Templates are learned from each trial (``build_template``).

Prints JSON per trial and pooled over all marker-frames: accuracy (target >= 99.5 %),
wrong-label rate (target <= 0.1 %), RF, swaps, frames per second.

    python benchmarks/bench_label_accuracy.py [--frames N] [--mode shuffle|fragment]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mocapkit.evaluate.labeling import evaluate_labeling
from mocapkit.io import read
from mocapkit.template import build_template

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TRIALS = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "nimblephysics/data/c3d/cmu_02_05.c3d",
    "ezc3d-testFiles/Qualisys.c3d",
    "kineticstoolkit/data/kinematics_tennis_serve.c3d",
    "nimblephysics/data/c3d/squat.c3d",
    "btkdata/Input/TRCSamples/SprintMotion.trc",
    "nimblephysics/data/c3d/JA1Gait35.c3d",
    "auto-marker-label/data/transfer_learning_data/KneeltoProne01.c3d",
    "mocaprecovery/data/HDM_mm_01-02_03_120.c3d",
    "mocaprecovery/data/135_02.c3d",
]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1200, help="frames per trial (first N)")
    ap.add_argument("--mode", default="shuffle", choices=("shuffle", "fragment"))
    ap.add_argument("--ghosts", type=int, default=3)
    ap.add_argument("--drop", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--acceleration",
        type=float,
        default=None,
        help="labeler's reachable acceleration, m/s^2 (default of Labeler)",
    )
    ap.add_argument("trials", nargs="*")
    args = ap.parse_args(argv)
    results, pooled = (
        [],
        {"marker_frames": 0, "correct": 0, "wrong": 0, "frames": 0, "seconds": 0.0},
    )
    for rel in args.trials or TRIALS:
        path = DATA / rel
        if not path.exists():
            results.append({"trial": rel, "skipped": "file not found"})
            continue
        trial = read(path)
        trial = trial.select(trial.labels)  # all columns; frames cut below
        trial.positions = trial.positions[: args.frames].copy()
        trial.filled = trial.filled[: args.frames].copy()
        trial.residuals = None
        templates = build_template(trial)
        t0 = time.perf_counter()
        opts = {} if args.acceleration is None else {"acceleration": args.acceleration}
        r = evaluate_labeling(
            trial,
            templates,
            ghosts=args.ghosts,
            drop=args.drop,
            mode=args.mode,
            seed=args.seed,
            **opts,
        )
        r["seconds"] = time.perf_counter() - t0
        r["trial"] = rel
        results.append(r)
        pooled["marker_frames"] += r["marker_frames"]
        pooled["correct"] += round(r["accuracy"] * r["marker_frames"])
        pooled["wrong"] += round(r["wrong_rate"] * r["marker_frames"])
        pooled["frames"] += r["frames"]
        pooled["seconds"] += r["seconds"]
        print(
            json.dumps(
                {k: r[k] for k in ("trial", "accuracy", "wrong_rate", "rf", "swaps", "fps")}
            ),
            file=sys.stderr,
        )
    n = max(pooled["marker_frames"], 1)
    summary = {
        "accuracy": pooled["correct"] / n,
        "wrong_rate": pooled["wrong"] / n,
        "marker_frames": pooled["marker_frames"],
        "fps": pooled["frames"] / max(pooled["seconds"], 1e-9),
    }
    print(
        json.dumps(
            {
                "benchmark": "label_accuracy",
                "mode": args.mode,
                "ghosts": args.ghosts,
                "drop": args.drop,
                "pooled": summary,
                "results": results,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
