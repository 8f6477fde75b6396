"""Speed of the candidate-pair kernel (C++ core) against its NumPy reference, in the same
process, on the frames of 8Board1.txt and on random 200-point frames.

Prints JSON. Usage: python benchmarks/bench_pairs.py [--frames N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mocapkit import _backend
from mocapkit.pairs import candidate_pairs, candidate_pairs_reference

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
BOARDS = DATA / "graph-matching-cortex/input/Cotex"


def _time_per_frame(fn, frames, lo, hi, repeat=3) -> np.ndarray:
    """Median over ``repeat`` passes of the per-frame time, in microseconds."""
    times = np.empty((repeat, len(frames)))
    for r in range(repeat):
        for k, pts in enumerate(frames):
            t0 = time.perf_counter()
            fn(pts, lo, hi)
            times[r, k] = time.perf_counter() - t0
    return np.median(times, axis=0) * 1e6


def _case(name, frames, lo, hi) -> dict:
    core = _time_per_frame(candidate_pairs, frames, lo, hi)
    ref = _time_per_frame(candidate_pairs_reference, frames, lo, hi)
    return {
        "case": name,
        "frames": len(frames),
        "points_per_frame": float(np.mean([len(f) for f in frames])),
        "intervals": int(lo.size),
        "core_median_us": round(float(np.median(core)), 2),
        "numpy_median_us": round(float(np.median(ref)), 2),
        "speedup": round(float(np.median(ref) / np.median(core)), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    args = parser.parse_args()
    if not _backend.has_core():
        raise SystemExit("the C++ extension is not built; nothing to compare")
    results = []
    if (BOARDS / "8Board1.txt").exists():
        from mocapkit.io import read_pointcloud
        from mocapkit.template import read_seed_links

        seq = read_pointcloud(BOARDS / "8Board1.txt")
        templates = read_seed_links(BOARDS / "8Board_marker_templates.txt", tolerance=3.0)
        lo = np.concatenate([t.link_bounds()[0] for t in templates])
        hi = np.concatenate([t.link_bounds()[1] for t in templates])
        frames = [seq.frame(f) for f in range(min(args.frames, seq.n_frames))]
        results.append(_case("8Board1.txt, 8 board templates", frames, lo, hi))
    rng = np.random.default_rng(0)
    frames = [rng.normal(scale=400, size=(200, 3)) for _ in range(min(args.frames, 200))]
    lo = rng.uniform(20, 600, 120)
    hi = lo + 6.0
    results.append(_case("random 200-point frames, 120 links", frames, lo, hi))
    print(json.dumps({"benchmark": "candidate_pairs", "results": results}, indent=2))


if __name__ == "__main__":
    main()
