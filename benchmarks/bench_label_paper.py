"""The seed paper's labeling experiments on a real labeled trial (default: the 35-marker
Plug-in-Gait walk PiG_Motion-FlatFoot-Full.c3d; the paper's own 36-marker data is not
public):

* Fig. 11: RF (frames whose whole template is identified correctly) against the link
  tolerance, 2-40 mm, single-frame identification of 100 random frames;
* Table 12: RF of the tracker against the number of points per frame, 40-200, made of as
  many copies of the subject as fit (several instances of one template) plus ghosts.

    python benchmarks/bench_label_paper.py [TRIAL] [--frames N]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mocapkit.evaluate.labeling import rf_vs_points, rf_vs_tolerance
from mocapkit.io import read
from mocapkit.template import build_template

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
DEFAULT = "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("trial", nargs="?", default=DEFAULT)
    ap.add_argument("--frames", type=int, default=200, help="frames per scene (Table 12)")
    args = ap.parse_args(argv)
    path = DATA / args.trial
    if not path.exists():
        print(json.dumps({"benchmark": "label_paper", "skipped": f"{path} not found"}))
        return 0
    trial = read(path)
    tpl = build_template(trial)[0]
    out = {
        "benchmark": "label_paper",
        "trial": args.trial,
        "markers": tpl.n_markers,
        "rf_vs_tolerance": rf_vs_tolerance(trial, tpl, (2, 5, 10, 15, 20, 30, 40)),
        "rf_vs_points": rf_vs_points(trial, tpl, (40, 80, 120, 160, 200), n_frames=args.frames),
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
