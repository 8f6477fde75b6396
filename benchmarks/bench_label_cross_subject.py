"""Labeling with a template learned on another subject (issue 5): the template is built
from KneeltoProne01 and labels

* PronetoRun01 (labels stripped, points shuffled per frame; truth known),
* KneeltoProne01 with its body scaled by ``--scale`` and every plate kept rigid (each
  plate moved with its centroid scaled; truth known),
* S09_KneeltoRun02, raw unlabeled capture of another subject (no truth): frames and
  points labeled, link-length stability over time (a mislabel shows as a jump) and plate
  rigidity,

each with ``adapt`` off, automatic and forced. Prints JSON.

    python benchmarks/bench_label_cross_subject.py [--scale 1.08] [--frames N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from mocapkit.evaluate.labeling import corrupt, name_metrics, rescaled_subject, truth_names
from mocapkit.io import read
from mocapkit.template import Template, build_template
from mocapkit.track import label
from mocapkit.trial import Trial

DATA = (
    Path(__file__).resolve().parents[1].parent / "shared" / "data" / "auto-marker-label" / "data"
)
SOURCE = DATA / "transfer_learning_data" / "KneeltoProne01.c3d"
OTHER = DATA / "transfer_learning_data" / "PronetoRun01.c3d"
RAW = DATA / "S09_KneeltoRun02.c3d"
MODES = {"off": False, "auto": None, "forced": True}


def with_truth(trial: Trial, template: Template, frames: int, seed: int):
    """Labels stripped, points shuffled per frame; the true name of each point."""
    trial = trial.select([n for n in template.marker_names if n in trial.labels])
    trial.positions = trial.positions[:frames].copy()
    trial.filled = trial.filled[:frames].copy()
    trial.residuals = None
    case = corrupt(trial, [template], ghosts=0, drop=0, seed=seed)
    return case.data, truth_names(case, template)


def stability(result) -> dict:
    """Frames and points labeled; per link, the share of consecutive labeled frames whose
    length jumps by more than 10 mm (a mislabel), and the plates' length spread (mm)."""
    pos = result.positions
    tpl = result.templates[0]
    names = result.names
    idx = [
        (names.index(l.a), names.index(l.b)) for l in tpl.links if l.a in names and l.b in names
    ]
    d = np.stack([np.linalg.norm(pos[:, a] - pos[:, b], axis=1) for a, b in idx], axis=1)
    step = np.abs(np.diff(d, axis=0))
    seen = np.isfinite(step)
    groups = [set(g) for g in tpl.rigid_groups]
    rigid = np.array([any({names[a], names[b]} <= g for g in groups) for a, b in idx])
    often = rigid & (np.isfinite(d).sum(axis=0) >= 10)
    spread = np.nanstd(d[:, often], axis=0) if often.any() else np.zeros(0)
    a = result.assigned >= 0
    return {
        "frames": int(len(a)),
        "markers": len(names),
        "frames_labeled_half": float((a.mean(axis=1) >= 0.5).mean()),
        "frames_labeled_any": float(a.any(axis=1).mean()),
        "labeled_points": int((result.labels >= 0).sum()),
        "points": int(len(result.labels)),
        "link_jump_rate": float((step[seen] > 10.0).mean()) if seen.any() else 0.0,
        "plate_spread_mm_median": float(np.median(spread)) if spread.size else 0.0,
        "plate_spread_mm_max": float(spread.max()) if spread.size else 0.0,
        "left_out": tpl.extra.get("adapted", {}).get("left_out", []),
    }


def run(data, template: Template, adapt) -> tuple:
    t0 = time.perf_counter()
    res = label(data, [template], adapt=adapt)
    return res, time.perf_counter() - t0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.08)
    ap.add_argument("--frames", type=int, default=1200, help="frames of the truth cases")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not SOURCE.exists():
        print(json.dumps({"benchmark": "label_cross_subject", "skipped": f"{SOURCE} missing"}))
        return 0
    source = read(SOURCE)
    template = build_template(source)[0]
    out: dict = {"benchmark": "label_cross_subject", "template": SOURCE.name}
    cases = {
        "PronetoRun01": read(OTHER),
        f"scaled_{args.scale:g}": rescaled_subject(source, template, args.scale),
    }
    for name, trial in cases.items():
        data, truth = with_truth(trial, template, args.frames, args.seed)
        for mode, adapt in MODES.items():
            res, seconds = run(data, template, adapt)
            out[f"{name}/{mode}"] = {
                **name_metrics(res, truth),
                "seconds": seconds,
                "adapted": "adapted" in res.stats,
            }
            print(json.dumps({name: mode, **out[f"{name}/{mode}"]}), file=sys.stderr)
    raw = read(RAW)
    for mode, adapt in MODES.items():
        res, seconds = run(raw, template, adapt)
        out[f"S09/{mode}"] = {
            **stability(res),
            "seconds": seconds,
            "adapted": "adapted" in res.stats,
        }
        print(json.dumps({"S09": mode, **out[f"S09/{mode}"]}), file=sys.stderr)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
