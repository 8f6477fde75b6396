"""Templates learned from labeled trials: how many of the trial's own fully visible frames
they accept (target >= 99.9 %) and how wide their ranges are.

Width is the accepted interval of each link (range plus tolerance on both sides), in mm.
It is compared with the observed extent of the link's length over the fully visible frames
(``excess`` = accepted width - observed extent: negative where outliers were left out) and
with two reference templates on the same links: the seed's (observed min..max + 3 mm) and
Cortex's (observed min..max, ExtraStretch 0.15). Prints JSON; run from the project root:

    python benchmarks/bench_template_build.py [DATA_DIR]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from mocapkit.io import read
from mocapkit.template import acceptance, build_template, find_symmetries, template_columns
from mocapkit.template._lengths import pair_lengths
from mocapkit.units import mm_per_unit

TRIALS = [
    "btkdata/Input/C3DSamples/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "kineticstoolkit/data/kinematics_tennis_serve.c3d",
    "libmocap/box.trc",
    "mocaprecovery/data/85_12.c3d",
]


def _stats(values: np.ndarray) -> dict:
    return {
        "median": float(np.median(values)),
        "mean": float(np.mean(values)),
        "max": float(np.max(values)),
    }


def bench(path: Path) -> dict:
    t0 = time.perf_counter()
    trial = read(path)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    (t,) = build_template(trial)
    t_build = time.perf_counter() - t0
    mm = mm_per_unit(t.units)
    acc = acceptance(t, trial)
    x = trial.positions[:, template_columns(t, trial)]
    full = ~np.isnan(x).any(axis=(1, 2))
    d = pair_lengths(x[full], t.link_index) * mm
    lo, hi = t.link_bounds()
    width = (hi - lo) * mm
    observed = d.max(axis=0) - d.min(axis=0)
    seed_width = observed + 2 * 3.0
    cortex_width = d.max(axis=0) * 1.15 - d.min(axis=0) * 0.85
    return {
        "trial": path.name,
        "frames": trial.n_frames,
        "fully_visible": acc["frames"],
        "markers": t.n_markers,
        "links": len(t.links),
        "tolerance_mm": t.tolerance * mm,
        "acceptance": acc["rate"],
        "accepted": acc["accepted"],
        "meets_target": bool(acc["rate"] >= 0.999),
        "width_mm": _stats(width),
        "observed_extent_mm": _stats(observed),
        "excess_mm": _stats(width - observed),
        "width_vs_seed_minmax_3mm": float(np.median(width / seed_width)),
        "width_vs_cortex_stretch_015": float(np.median(width / cortex_width)),
        "rigid_groups": len(t.rigid_groups),
        "chains": len(t.chains),
        "near_symmetries": len(find_symmetries(t)),
        "build_s": t_build,
        "build_vs_read": t_build / t_read,
    }


def main() -> None:
    root = (
        Path(sys.argv[1])
        if len(sys.argv) > 1
        else Path(__file__).resolve().parents[2] / "shared" / "data"
    )
    results = [bench(root / rel) for rel in TRIALS if (root / rel).exists()]
    missing = [rel for rel in TRIALS if not (root / rel).exists()]
    print(
        json.dumps(
            {
                "benchmark": "template_build",
                "target_acceptance": 0.999,
                "results": results,
                "missing": missing,
                "all_meet_target": all(r["meets_target"] for r in results),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
