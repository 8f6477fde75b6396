"""8Board1.txt (Cortex point clouds of 8 rigid boards, 2486 frames, 35-39 points per
frame) labeled with the seed's link tables (``read_seed_links``, 3 mm tolerance).

The seed tables list a single link for some markers (Board5_4's marker 2): ``label``
learns each rigid board's reference pose from the first identified frames
(``stats.reference_learned``), so identification and tracking use all pairwise distances.

Prints JSON per board: fraction of frames with the whole board labeled, with all but one
marker, with at least 3 markers (a rigid pose), and with any marker (the board found);
flips (label exchanges repaired, and exchanges still detected in the final labels); frames
per second.

    python benchmarks/bench_label_8board.py [--rate HZ]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mocapkit.io import read_frames
from mocapkit.template import read_seed_links
from mocapkit.track import detect_swaps, label

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
FOLDER = DATA / "graph-matching-cortex" / "input" / "Cotex"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=100.0, help="the file stores none")
    ap.add_argument("--tolerance", type=float, default=3.0, help="seed: 3 mm")
    args = ap.parse_args(argv)
    path = FOLDER / "8Board1.txt"
    if not path.exists():
        print(json.dumps({"benchmark": "label_8board", "skipped": f"{path} not found"}))
        return 0
    seq = read_frames(path, rate=args.rate)
    templates = read_seed_links(FOLDER / "8Board_marker_templates.txt", tolerance=args.tolerance)
    res = label(seq, templates)
    a = res.assigned >= 0
    left = detect_swaps(
        res.assigned, seq.points, res.instances, jump=max(400.0 / args.rate**2, 0.01) * 1000.0
    )
    boards = []
    for t, slots in zip(templates, res.instances, strict=True):
        n = a[:, slots].sum(axis=1)
        boards.append(
            {
                "board": t.name,
                "markers": t.n_markers,
                "whole": float((n == t.n_markers).mean()),
                "all_but_one": float((n >= t.n_markers - 1).mean()),
                "at_least_3": float((n >= 3).mean()),
                "labeled": float((n >= 1).mean()),
            }
        )
    out = {
        "benchmark": "label_8board",
        "frames": seq.n_frames,
        "points": len(seq.points),
        "boards": boards,
        "min_whole": min(b["whole"] for b in boards),
        "min_at_least_3": min(b["at_least_3"] for b in boards),
        "min_labeled": min(b["labeled"] for b in boards),
        "labeled_points": float(np.mean(res.labels >= 0)),
        "flips_repaired": len(res.swaps),
        "flips_left": len(left),
        "rf_all_boards": res.rf,
        "fps": res.fps,
        "stats": res.stats,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
