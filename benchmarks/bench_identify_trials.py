"""Identification of real labeled trials with the labels stripped.

For each trial a template is learned from its labels (``build_template`` with ``degree``
low-variability links per marker, default 8; with ``--split`` from the first half only,
identifying the second half); frames are
identified one by one after shuffling the points, dropping 0-5 markers and adding ghost
points. Prints JSON: identified-frame share, marker accuracy (correct labels / markers
present), wrong-label rate (wrong / labels given), and the time per frame against the
number of points (two subjects plus ghosts). ``baseline`` repeats the 3-ghost scene with
the first version's setting (3 links per marker, no ambiguity check) in the same process.

    python benchmarks/bench_identify_trials.py [--data ../shared/data] [--frames 150]
        [--seed 1] [--no-timing]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mocapkit.identify import Matcher
from mocapkit.io import read
from mocapkit.template import build_template, template_columns

TRIALS = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "ezc3d-testFiles/Qualisys.c3d",
    "mocaprecovery/data/135_02.c3d",
    "kineticstoolkit/data/kinematics_tennis_serve.c3d",
    "auto-marker-label/data/transfer_learning_data/KneeltoProne01.c3d",
    "btkdata/Input/TRCSamples/SprintMotion.trc",
]


def learn(path: Path, split: bool, n_markers: int | None = None, degree: int = 8):
    """Template learned from the trial's labels (its first half with ``split``; only its
    first ``n_markers`` markers if given); the (F, M, 3) positions of the frames to
    identify (the second half with ``split``)."""
    trial = read(path)
    if n_markers is not None:
        tpl = build_template(trial, degree=degree)[0]
        trial = trial.select([trial.labels[k] for k in template_columns(tpl, trial)[:n_markers]])
    half = trial.n_frames // 2 if split else trial.n_frames
    first = trial.copy()
    first.positions = trial.positions[:half].copy()
    first.filled = trial.filled[:half].copy()
    if first.residuals is not None:
        first.residuals = first.residuals[:half].copy()
    tpl = build_template(first, degree=degree)[0]
    cols = template_columns(tpl, trial)
    test = trial.positions[half:, cols] if split else trial.positions[:, cols]
    return tpl, test, 1000.0 if trial.units == "m" else 1.0


def scene(x: np.ndarray, rng, n_drop: int, n_ghosts: int, scale: float):
    """Shuffled points of one frame and the true marker of each point (-1 ghost)."""
    present = np.flatnonzero(np.isfinite(x).all(axis=1))
    keep = np.sort(rng.choice(present, max(present.size - n_drop, 0), replace=False))
    lo, hi = x[keep].min(axis=0) - 200 / scale, x[keep].max(axis=0) + 200 / scale
    pts = np.concatenate([x[keep], rng.uniform(lo, hi, (n_ghosts, 3))])
    truth = np.concatenate([keep, np.full(n_ghosts, -1)])
    perm = rng.permutation(len(pts))
    return pts[perm], truth[perm]


def score(matcher: Matcher, frames: np.ndarray, rng, drops, ghosts, scale: float) -> dict:
    n_frames = identified = correct = wrong = present = 0
    nodes, budget = [], 0
    for x in frames:
        pts, truth = scene(
            x,
            rng,
            int(rng.integers(drops[0], drops[1] + 1)),
            int(rng.integers(ghosts[0], ghosts[1] + 1)),
            scale,
        )
        res = matcher.identify(pts)
        n_frames += 1
        present += int((truth >= 0).sum())
        nodes.append(res.nodes)
        budget += "budget_exhausted" in res.flags
        if not res.instances:
            continue
        identified += 1
        idx = res.instances[0].indices
        got = idx >= 0
        hit = truth[idx[got]] == np.flatnonzero(got)
        correct += int(hit.sum())
        wrong += int((~hit).sum())
    return {
        "frames": n_frames,
        "identified": identified / max(n_frames, 1),
        "marker_accuracy": correct / max(present, 1),
        "wrong_label_rate": wrong / max(correct + wrong, 1),
        "budget_exhausted_frames": budget,
        "nodes_median": float(np.median(nodes)),
    }


def timing(
    path: Path, n_markers: int, rng, n_points: int, repeats: int = 40, degree: int = 8
) -> dict:
    """Median ms per frame (wall, and CPU time of the thread: one core, whatever else the
    machine runs) with two subjects (1.5 m apart, each wearing the trial's first markers,
    as many as fit) plus ghosts up to ``n_points``."""
    ghosts = max(4, n_points // 10)
    k = min(n_markers, (n_points - ghosts) // 2)
    tpl, frames, scale = learn(path, False, k if k < n_markers else None, degree)
    matcher = Matcher([tpl], instances=2)
    ms, cpu, both = [], [], 0
    for r in range(repeats):
        x = frames[(r * 7) % len(frames)]
        y = frames[(r * 13 + 5) % len(frames)] + np.array([1500.0, 0.0, 0.0]) / scale
        sub = np.concatenate([x, y])
        sub = sub[np.isfinite(sub).all(axis=1)]
        lo, hi = sub.min(axis=0) - 300 / scale, sub.max(axis=0) + 300 / scale
        pts = np.concatenate([sub, rng.uniform(lo, hi, (n_points - len(sub), 3))])
        pts = pts[rng.permutation(len(pts))]
        t0, c0 = time.perf_counter(), time.thread_time()
        res = matcher.identify(pts)
        cpu.append((time.thread_time() - c0) * 1e3)
        ms.append((time.perf_counter() - t0) * 1e3)
        both += len(res.instances) == 2
    return {
        "markers_per_subject": tpl.n_markers,
        "ms_median": float(np.median(ms)),
        "cpu_ms_median": float(np.median(cpu)),
        "both_identified": both / repeats,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data")
    )
    p.add_argument("--frames", type=int, default=150, help="test frames per trial")
    p.add_argument("--trials", nargs="*", default=TRIALS)
    p.add_argument("--degree", type=int, default=8, help="template links per marker")
    p.add_argument(
        "--split",
        action="store_true",
        help="learn the template on the first half, test on the second",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=1,
        help="corruption seed of the 3-ghost scene (and its baseline)",
    )
    p.add_argument("--no-timing", action="store_true", help="skip the points-vs-time rows")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    out = {"trials": {}}
    for rel in args.trials:
        path = Path(args.data) / rel
        if not path.exists():
            out["trials"][rel] = {"skipped": "not found"}
            continue
        tpl, test, scale = learn(path, args.split, degree=args.degree)
        step = max(1, len(test) // args.frames)
        frames = test[::step][: args.frames]
        matcher = Matcher([tpl])
        row = {
            "markers": tpl.n_markers,
            "links": len(tpl.links),
            "drop0-5_ghosts3": score(
                matcher, frames, np.random.default_rng(args.seed), (0, 5), (3, 3), scale
            ),
            "drop0-5_ghosts0-10": score(matcher, frames, rng, (0, 5), (0, 10), scale),
            "ms_vs_points": {}
            if args.no_timing
            else {
                str(n): timing(path, tpl.n_markers, rng, n, degree=args.degree)
                for n in (40, 60, 100, 200)
            },
        }
        old, old_test, _ = learn(path, args.split, degree=3)
        row["baseline"] = {
            "links": len(old.links),
            "drop0-5_ghosts3": score(
                Matcher([old], ambiguity=None),
                old_test[::step][: args.frames],
                np.random.default_rng(args.seed),
                (0, 5),
                (3, 3),
                scale,
            ),
        }
        out["trials"][rel] = row
        print(rel, json.dumps(row), file=sys.stderr)
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
