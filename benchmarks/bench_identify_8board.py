"""Seed benchmark: the 8 rigid boards of ``8Board1.txt``, every frame identified alone.

Reference poses are learned from the first 300 frames (``estimate_reference``) using only
the seed link table. Prints JSON: the share of frames with all 8 boards, per-board rates,
label flips (frames where a labeled marker jumps > 20 mm from the previous frame; the
boards really move up to ~20 mm per frame, so label swaps, which remove the rigid motion
of each board first, are counted too) and the time per frame on one core (measured inside
the C++ core; the Python reference is timed on a subset in the same process for the
speed ratio). ``learned_reference_no_ambiguity_check`` is the first version's setting.

    python benchmarks/bench_identify_8board.py [--data ../shared/data] [--tolerance 3]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mocapkit._backend import has_core
from mocapkit.identify import Matcher, estimate_reference, rigid_align
from mocapkit.identify._compile import AMBIGUITY_MARGIN
from mocapkit.io import read_pointcloud
from mocapkit.template import read_seed_links

FOLDER = "graph-matching-cortex/input/Cotex"
JUMP_MM = 20.0


def label_tracks(seq, result, templates) -> list[np.ndarray]:
    """(F, M, 3) positions of each board's markers, NaN where not found."""
    tracks = [np.full((seq.n_frames, t.n_markers, 3), np.nan) for t in templates]
    for f, res in enumerate(result.frames):
        pts = seq.frame(f)
        for m in res.instances:
            ok = m.indices >= 0
            tracks[m.template][f, ok] = pts[m.indices[ok]]
    return tracks


def flips(tracks: list[np.ndarray]) -> tuple[int, int]:
    """Frames with a jump > 20 mm, and the number of such marker jumps."""
    bad = np.zeros(tracks[0].shape[0] - 1, dtype=bool)
    n = 0
    for x in tracks:
        step = np.linalg.norm(np.diff(x, axis=0), axis=2)  # NaN where either is missing
        jump = np.nan_to_num(step, nan=0.0) > JUMP_MM
        bad |= jump.any(axis=1)
        n += int(jump.sum())
    return int(bad.sum()), n


def label_swaps(tracks: list[np.ndarray]) -> int:
    """Frames where a board's markers do not follow one rigid motion: after the best
    rotation and translation from the previous frame (markers seen in both, at least 3),
    one is more than 20 mm off. Unlike :func:`flips`, fast real motion does not count."""
    bad = np.zeros(tracks[0].shape[0] - 1, dtype=bool)
    for x in tracks:
        for f in range(x.shape[0] - 1):
            both = np.isfinite(x[f]).all(axis=1) & np.isfinite(x[f + 1]).all(axis=1)
            if both.sum() >= 3:
                R, t = rigid_align(x[f, both], x[f + 1, both])
                off = np.linalg.norm(x[f, both] @ R.T + t - x[f + 1, both], axis=1)
                bad[f] |= off.max() > JUMP_MM
    return int(bad.sum())


def evaluate(seq, templates, **kwargs) -> dict:
    matcher = Matcher(
        templates,
        max_missing=kwargs.pop("max_missing", None),
        relax=kwargs.pop("relax", 2.0),
        ambiguity=kwargs.pop("ambiguity", AMBIGUITY_MARGIN),
    )
    res = matcher.identify_sequence(seq, **kwargs)
    found = np.zeros((seq.n_frames, len(templates)), dtype=bool)
    complete = np.zeros_like(found)
    for f, r in enumerate(res.frames):
        for m in r.instances:
            found[f, m.template] = True
            complete[f, m.template] = m.n_found == templates[m.template].n_markers
    tracks = label_tracks(seq, res, templates)
    flip_frames, flip_markers = flips(tracks)
    tail = [x[1:] for x in tracks]  # frame 0 -> 1 is a cut in the file: every board jumps
    ms, cpu_ms = res.seconds * 1e3, res.cpu_seconds * 1e3
    return {
        "all_boards_rate": float(found.all(axis=1).mean()),
        "all_boards_complete_rate": float(complete.all(axis=1).mean()),
        "per_board_rate": {t.name: float(found[:, k].mean()) for k, t in enumerate(templates)},
        "flip_frames": flip_frames,
        "flip_marker_jumps": flip_markers,
        "flip_frames_after_frame1": flips(tail)[0],
        "label_swap_frames": label_swaps(tracks),
        "budget_exhausted_frames": int(sum("budget_exhausted" in r.flags for r in res.frames)),
        "ms_per_frame_median": float(np.median(ms)),
        "ms_per_frame_p95": float(np.percentile(ms, 95)),
        "cpu_ms_per_frame_median": float(np.median(cpu_ms)),
        "cpu_ms_per_frame_p95": float(np.percentile(cpu_ms, 95)),
        "nodes_median": float(np.median([r.nodes for r in res.frames])),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data")
    )
    p.add_argument("--tolerance", type=float, default=3.0)
    p.add_argument("--reference-frames", type=int, default=300)
    p.add_argument(
        "--python-frames",
        type=int,
        default=100,
        help="frames timed with the Python reference for the speed ratio",
    )
    args = p.parse_args(argv)
    folder = Path(args.data) / FOLDER
    if not (folder / "8Board1.txt").exists():
        print(json.dumps({"skipped": f"{folder / '8Board1.txt'} not found"}))
        return 0
    seq = read_pointcloud(folder / "8Board1.txt")
    seed = read_seed_links(folder / "8Board_marker_templates.txt", tolerance=args.tolerance)
    learned = estimate_reference(seq, seed, n_frames=args.reference_frames)
    out = {
        "frames": seq.n_frames,
        "points_per_frame": [int(seq.counts.min()), int(seq.counts.max())],
        "tolerance_mm": args.tolerance,
        "core": has_core(),
        "seed_links_only": evaluate(seq, seed),
        "learned_reference_first_pass_only": evaluate(seq, learned, relax=None),
        "learned_reference": evaluate(seq, learned),
        # the first version, without the ambiguity check, in the same process
        "learned_reference_no_ambiguity_check": evaluate(seq, learned, ambiguity=None),
    }
    sub = seq.__class__(
        seq.points[: seq.offsets[args.python_frames]], seq.offsets[: args.python_frames + 1]
    )
    m = Matcher(learned)
    t_core = m.identify_sequence(sub).seconds
    t_py = m.identify_sequence(sub, use_core=False).seconds
    out["python_reference_ms_median"] = float(np.median(t_py) * 1e3)
    out["core_speedup_vs_python"] = float(np.median(t_py) / np.median(t_core))
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
