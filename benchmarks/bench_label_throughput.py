"""Tracking throughput of the labeler on a 41-53 marker subject (real capture, points
shuffled per frame, identification only at the start).

Prints JSON: frames per second (wall clock, and per CPU-second of the process, which is
the one-core rate when other jobs share the machine) of the streaming ``Labeler.push``
(and the median push time of its fast-path frames), of
the tracking path alone (the best of three runs) and of the batch
``label`` (forward only, and with the backward pass and repairs), and the speed ratio
against the seed's released tracker (first point within 50 mm of the last position, no
prediction) run in the same process.

    python benchmarks/bench_label_throughput.py [TRIAL ...]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from mocapkit.io import read
from mocapkit.template import build_template
from mocapkit.track import Labeler, label
from mocapkit.trial import PointCloudSequence

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TRIALS = ["nimblephysics/data/c3d/squat.c3d", "mocaprecovery/data/135_02.c3d"]
REPEATS = 3


def seed_tracker(frames: list[np.ndarray], first: np.ndarray, radius: float) -> np.ndarray:
    """The seed's tracking: each marker takes the first point within ``radius`` of its last
    position (a per-marker loop, as in its MATLAB code)."""
    last = first.copy()
    out = np.full((len(frames), len(first)), -1)
    for f, pts in enumerate(frames):
        taken = np.zeros(len(pts), dtype=bool)
        for m in range(len(last)):
            d = np.linalg.norm(pts - last[m], axis=1)
            near = np.flatnonzero((d < radius) & ~taken)
            if near.size:
                out[f, m] = near[0]
                taken[near[0]] = True
                last[m] = pts[near[0]]
    return out


def run(path: Path) -> dict:
    trial = read(path)
    tpl = build_template(trial)[0]
    cols = [
        trial.labels.index(n)
        if n in trial.labels
        else [s.rpartition(":")[2] for s in trial.labels].index(n)
        for n in tpl.marker_names
    ]
    pos = trial.positions[:, cols]
    rng = np.random.default_rng(0)
    frames, truth = [], []  # the visible markers of each frame, shuffled
    for p in pos:
        seen = np.flatnonzero(~np.isnan(p).any(axis=1))
        perm = rng.permutation(seen)
        frames.append(p[perm])
        truth.append(perm)  # marker of each point
    seq = PointCloudSequence.from_frames(frames, rate=trial.rate, units=trial.units)
    out = {
        "trial": str(path.relative_to(DATA)),
        "markers": tpl.n_markers,
        "frames": len(frames),
        "rate": trial.rate,
    }

    live = Labeler([tpl], rate=trial.rate, units=trial.units)
    live.push(frames[0])  # identification
    t0, c0 = time.perf_counter(), time.process_time()
    labels = [live.push(frames[f]) for f in range(1, len(frames))]
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    out["stream_fps"] = (len(frames) - 1) / dt
    # per CPU-second of this process: the one-core rate on a machine others share
    out["stream_fps_cpu"] = (len(frames) - 1) / cpu
    out["stream_accuracy"] = float(np.mean(np.concatenate(labels) == np.concatenate(truth[1:])))
    out["identify_calls"] = live.stats["identify"] + live.stats["reid"]
    out["fast_path_frames"] = live.stats["fast_frames"] / (len(frames) - 1)

    # the push time of a frame that the fast path took (every marker tracked and nearest
    # to its own point), timed frame by frame in another pass: the median, others sharing
    # the machine
    live = Labeler([tpl], rate=trial.rate, units=trial.units)
    live.push(frames[0])
    fast = []
    for p in frames[1:]:
        t0 = time.perf_counter()
        live.push(p)
        if live._settled:
            fast.append(time.perf_counter() - t0)
    out["fast_path_push_us"] = 1e6 * float(np.median(fast)) if fast else None

    # the tracking path alone: the longest run of frames with every marker visible
    full = np.concatenate([[False], ~np.isnan(pos).any(axis=(1, 2)), [False]])
    edges = np.flatnonzero(np.diff(full.astype(np.int8)))
    starts, stops = edges[::2], edges[1::2]
    k = int(np.argmax(stops - starts))
    run = [frames[f] for f in range(starts[k], stops[k])]
    dt = cpu = float("inf")
    for _ in range(REPEATS):  # the best of a few runs: other jobs share the machine
        live = Labeler([tpl], rate=trial.rate, units=trial.units)
        live.push(run[0])
        t0, c0 = time.perf_counter(), time.process_time()
        for p in run[1:]:
            live.push(p)
        dt = min(dt, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    out["tracking_frames"] = len(run)
    out["tracking_fps"] = (len(run) - 1) / dt
    out["tracking_fps_cpu"] = (len(run) - 1) / cpu
    out["tracking_fast_path"] = live.stats["fast_frames"] / (len(run) - 1)

    res = label(seq, [tpl], backward=False, repair=False)
    out["batch_forward_fps"] = res.fps
    res = label(seq, [tpl])
    out["batch_full_fps"] = res.fps

    first = np.nan_to_num(pos[0], nan=1e9)
    t0 = time.perf_counter()
    seed_tracker(frames[1:], first, 50.0 / (1000.0 if trial.units == "m" else 1.0))
    seed_dt = time.perf_counter() - t0
    out["seed_tracker_fps"] = (len(frames) - 1) / seed_dt
    out["speedup_vs_seed_tracker"] = out["stream_fps"] / out["seed_tracker_fps"]
    return out


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv] or [DATA / t for t in TRIALS]
    results = []
    for p in paths:
        if not p.exists():
            results.append({"trial": str(p), "skipped": "file not found"})
            continue
        results.append(run(p))
    print(json.dumps({"benchmark": "label_throughput", "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
