"""Bounded memory: a 70-marker subject labeled from a static trial's template under an
address-space cap (issue 12: such a capture grew to 23.6 GB and was killed, a static
trial's whole body being one rigid group whose orders were enumerated). Measured: 70
markers, a 26-marker rigid group, 300 frames: 0.14 GB resident peak, 12 s."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

resource = pytest.importorskip("resource")

CAP_GB = 3.0  # address space: imports and thread arenas reserve ~1 GB of it unused
RSS_GB = 2.0  # the bound on the resident peak

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    cap = int(float(sys.argv[1]) * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    sys.path.insert(0, sys.argv[2])
    import numpy as np
    from conftest import make_body_trial
    from mocapkit.evaluate.labeling import corrupt, name_metrics, truth_names
    from mocapkit.template import build_template
    from mocapkit.track import label
    from mocapkit.trial import Trial

    trial = make_body_trial(n_frames=300, seed=5, n_segments=10, markers_per_segment=7)
    rng = np.random.default_rng(1)
    pose = trial.positions[0]
    static = Trial(pose[None] + rng.normal(scale=0.5, size=(40, *pose.shape)),
                   list(trial.labels), rate=trial.rate, units=trial.units)
    tpl = build_template(static)[0]
    # the static trial of finding 1: head, trunk, pelvis and both legs one rigid group
    tpl.rigid_groups = [list(tpl.marker_names[:26])]
    case = corrupt(trial, [tpl], seed=0)
    t0 = time.perf_counter()
    res = label(case.data, [tpl])
    seconds = time.perf_counter() - t0
    scores = name_metrics(res, truth_names(case, tpl))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB
    group = max(map(len, tpl.rigid_groups), default=0)
    print(json.dumps({"markers": tpl.n_markers, "largest_group": group,
                      "seconds": seconds, "peak_gb": peak, **scores}))
    """
)


def test_seventy_markers_from_a_static_trial_stay_bounded():
    tests = Path(__file__).parents[1]
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(CAP_GB), str(tests)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["markers"] == 70 and got["largest_group"] == 26
    assert got["peak_gb"] < RSS_GB, got
    assert got["accuracy"] > 0.5, got  # it labels, too
