"""Labeling with the templates users bring (issue 12): the template never comes from the
frames scored. Prints strict JSON on stdout (progress on stderr).

Protocols, on ``../shared/data``:

* **a** static -> motion, same subject: ``build_template(static trial)`` labels the
  subject's motion trial (PiG BELT_C / ANTO_M / flatFoot, SprintCalib, FunctionalStatic,
  OpenSim subject01/02 and Rajagopal static_walk_1 / static_run).
* **b** a capture system's template file -> its trial: ``read_template(file)``. libmocap
  ``box.mars`` -> ``box.trc``; pycgm ``*_SM.vsk`` -> the static trial beside it;
  auto-marker-label ``MarkerSet.xml`` -> KneeltoProne01 and PronetoRun01 (labeled) and
  S09_KneeltoRun02 (raw, unlabeled: no truth, labeled points only); the seed's
  ``8Board_marker_templates.txt`` -> ``8Board1.txt`` (raw point clouds at 60 Hz, the
  paper's rate: no truth, counted as the seed counts, see below).
* **c** first 30 % -> the rest: for every trial of ``bench_label_accuracy.TRIALS`` (cut to
  ``--max-frames``), ``build_template(frames [0, 0.3 F))`` labels frames ``[0.3 F, F)``.
* **d** another subject, same marker set: ``build_template(one subject's whole motion
  trial)`` labels another subject's trial: CMU 135_02, 85_12, cmu_02_05 (every ordered
  pair), PiG BELT_C (PiG_Motion-FlatFoot-Full) <-> ANTO_M (PiG_Motion-FlatFoot-Hole,
  -One).

Each labeled case runs two inputs from :func:`mocapkit.evaluate.labeling.corrupt` (seed
``--seed``): ``shuffle`` (labels stripped, points shuffled per frame, ``drop`` markers
occluded per frame in runs, 3 ghosts per frame) and ``fragment`` (unlabeled ``*N``
trajectories: each marker a chain of fragments of 20-200 frames with occlusion gaps
between them keeping ``drop`` markers hidden per frame on average, ``fragment_range``;
ghosts are short fragments of their own, mean 3 frames; the JSON counts them).
``drop = min(5, markers // 4)`` (the box has 4 markers). Only template markers that the
target trial holds (seen at least once in the scored frames) take part: the template is
restricted to them (``mocapkit.track._adapt.restricted``), markers only the target has
are left out of the input; each case lists both.

Labeling is ``mocapkit.track.label(input, templates, **options)`` with the library's
DEFAULT options (``--options JSON`` adds keyword arguments). Each case runs in its own
child process (``python bench_label_transfer.py --child``); its peak resident memory is
the child's ``ru_maxrss`` from ``os.wait4`` (``rss_before_label_mb``: the peak before
``label`` was called: reading, template, corruption).

Scores, by marker NAME (the labeler may leave markers out), per observed marker-frame (a
point of a template marker in the input): ``right`` = points labeled with their true
name; ``wrong`` = points labeled with another name, ghosts labeled included; both divided
by the observed marker-frames. ``seconds`` is the ``label`` call alone, ``fps`` = frames /
seconds. Protocol summaries: mean and worst case against the targets (a, c: >= 99.5 %
right, <= 0.1 % wrong; b: 99 / 0.1; d: 98 / 0.2); a failing case is recorded with its
one-line error (``error_at``: file:line where it was raised; ``stage``: template,
corrupt, label, score or identify) and the protocol then misses its target. A case that
runs past ``--timeout`` (180 s) is killed and recorded as a timeout (``fps_below`` =
frames / timeout when it was labeling); each case's address space is capped at
``--mem-cap-gb`` (8) so that a runaway labeler ends in a ``MemoryError``, not the
machine's OOM killer.

Also:

* ``identify_ms`` (protocol b): median (and p95) ms of
  ``mocapkit.identify.identify(frame points, templates)`` on ~100 evenly spaced frames of
  the shuffled input (or of the raw input), with the median points per frame.
* ``synthetic``: a 200-marker template (10 rigid segments x 20 markers, built from another
  clip of the same synthetic body) labels 300 frames of 2 subjects wearing it plus 100
  ghosts per frame (500 points per frame), scored by slot (``label_metrics``): peak
  memory (target <= 2 GB) and fps.
* ``8board``: the real CLI, ``mocapkit label`` and ``mocapkit identify`` on 8Board1.txt
  with the seed's table, ``--rate 60`` and ``--rate 100``, C3D written and read back. From
  the OUTPUT FILE: share of frames with all 8 boards whole (every marker of every board
  labeled), each board's whole share (and the lowest), frames with every board at least
  partly labeled, flips left in the output (``mocapkit.track.detect_swaps`` on the output
  trajectories, jump threshold 400 m/s^2 / rate^2 as in bench_label_8board.py);
  beside what each command's ``--report`` says (``rf``/``rf_instances``/``swaps_repaired``
  for label, ``all_identified``/``instances.*.complete`` for identify) and whether they
  agree.

    python benchmarks/bench_label_transfer.py [--protocol a,b,c,d] [--cases SUBSTRING]
        [--modes shuffle,fragment] [--seed 0] [--max-frames N] [--options '{"adapt": false}']
        [--extras synthetic,8board] [--out FILE]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
BTK = "btkdata/Input/C3DSamples"
OSIM = "opensim-models/Pipelines"
AML = "auto-marker-label/data"
COTEX = "graph-matching-cortex/input/Cotex"
BOARD_FRAMES = f"{COTEX}/8Board1.txt"
BOARD_TABLE = f"{COTEX}/8Board_marker_templates.txt"
BOARD_RATE = 60.0  # the seed paper's Motion Analysis rate

# BELT_C's static trial as mocapkit.data ships it: in BTKData's copy the left wrist bar's
# two labels are exchanged (src/mocapkit/data/README.md gives the evidence), which a
# template built from it carries into the walk
BELT_C_STATIC = str(
    Path(importlib.util.find_spec("mocapkit").origin).parent
    / "data"
    / "PiG_Calibration-FlatFoot-Full.c3d"
)
PAIRS_A = [
    (BELT_C_STATIC, f"{BTK}/PiG/PiG_Motion-FlatFoot-Full.c3d"),
    (f"{BTK}/PiG/PiG_Calibration-FlatFoot-Hole.c3d", f"{BTK}/PiG/PiG_Motion-FlatFoot-Hole.c3d"),
    (f"{BTK}/PiG/PiG_Calibration-FlatFoot-Hole.c3d", f"{BTK}/PiG/PiG_Motion-FlatFoot-One.c3d"),
    (f"{BTK}/PiG/PiG_Calibration3_FF.c3d", f"{BTK}/PiG/PiG_Motion3_FF.c3d"),
    ("btkdata/Input/TRCSamples/SprintCalib.trc", "btkdata/Input/TRCSamples/SprintMotion.trc"),
    (f"{BTK}/others/FunctionalStatic.c3d", f"{BTK}/others/FunctionalLHip.c3d"),
    (
        f"{OSIM}/Gait2354_Simbody/subject01_static.trc",
        f"{OSIM}/Gait2354_Simbody/subject01_walk1.trc",
    ),
    (f"{OSIM}/Hamner/subject02_static.trc", f"{OSIM}/Hamner/subject02_running.trc"),
    (
        f"{OSIM}/Rajagopal/ExpData/static_walk_1.trc",
        f"{OSIM}/Rajagopal/ExpData/motion_capture_walk.trc",
    ),
    (
        f"{OSIM}/Rajagopal/ExpData/static_run.trc",
        f"{OSIM}/Rajagopal/ExpData/motion_capture_run.trc",
    ),
]
PAIRS_B = [
    ("libmocap/box.mars", "libmocap/box.trc", True),
    ("pycgm/SampleData/ROM/Sample_SM.vsk", "pycgm/SampleData/ROM/Sample_Static.c3d", True),
    ("pycgm/SampleData/Sample_2/RoboSM.vsk", "pycgm/SampleData/Sample_2/RoboStatic.c3d", True),
    (
        "pycgm/SampleData/59993_Frame/59993_Frame_SM.vsk",
        "pycgm/SampleData/59993_Frame/59993_Frame_Static.c3d",
        True,
    ),
    (f"{AML}/MarkerSet.xml", f"{AML}/transfer_learning_data/KneeltoProne01.c3d", True),
    (f"{AML}/MarkerSet.xml", f"{AML}/transfer_learning_data/PronetoRun01.c3d", True),
    (f"{AML}/MarkerSet.xml", f"{AML}/S09_KneeltoRun02.c3d", False),
    (BOARD_TABLE, BOARD_FRAMES, False),
]
CMU = [
    "mocaprecovery/data/135_02.c3d",
    "mocaprecovery/data/85_12.c3d",
    "nimblephysics/data/c3d/cmu_02_05.c3d",
]
BELT_C = f"{BTK}/PiG/PiG_Motion-FlatFoot-Full.c3d"
ANTO_M = [f"{BTK}/PiG/PiG_Motion-FlatFoot-Hole.c3d", f"{BTK}/PiG/PiG_Motion-FlatFoot-One.c3d"]
PAIRS_D = [(s, t) for s in CMU for t in CMU if s != t] + [
    (BELT_C, ANTO_M[0]),
    (BELT_C, ANTO_M[1]),
    (ANTO_M[0], BELT_C),
]
TARGETS = {"a": (0.995, 0.001), "b": (0.99, 0.001), "c": (0.995, 0.001), "d": (0.98, 0.002)}
DESCRIPTION = {
    "a": "static -> motion, same subject: build_template(static trial)",
    "b": "a system's template file -> its trial: read_template(file)",
    "c": "first 30 % of a capture -> the rest: build_template(frames [0, 0.3F)), "
    "scored on [0.3F, F)",
    "d": "another subject, same marker set: build_template(the other subject's whole "
    "motion trial)",
}
GHOSTS = 3
FRAGMENT_RANGE = (20, 200)
ID_FRAMES = 100


def _accuracy_trials() -> list[str]:
    """``TRIALS`` of bench_label_accuracy.py (imported from its file)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "_bench_label_accuracy", Path(__file__).with_name("bench_label_accuracy.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return list(mod.TRIALS)


def case_list(protocols: list[str]) -> list[dict]:
    cases = []
    if "a" in protocols:
        cases += [
            {"protocol": "a", "template": {"kind": "build", "path": s}, "target": t, "truth": True}
            for s, t in PAIRS_A
        ]
    if "b" in protocols:
        cases += [
            {"protocol": "b", "template": {"kind": "read", "path": s}, "target": t, "truth": truth}
            for s, t, truth in PAIRS_B
        ]
    if "c" in protocols:
        cases += [
            {
                "protocol": "c",
                "template": {"kind": "first30", "path": t},
                "target": t,
                "truth": True,
            }
            for t in _accuracy_trials()
        ]
    if "d" in protocols:
        cases += [
            {"protocol": "d", "template": {"kind": "build", "path": s}, "target": t, "truth": True}
            for s, t in PAIRS_D
        ]
    for c in cases:
        c["name"] = f"{c['protocol']}:{Path(c['template']['path']).name}->{Path(c['target']).name}"
    return cases


# ----------------------------------------------------------------------------- child side


def _cut(trial, a: int, b: int):
    """A copy of frames [a, b) of ``trial``."""
    t = trial.select(trial.labels)
    t.positions = t.positions[a:b].copy()
    t.filled = t.filled[a:b].copy()
    t.residuals = None
    t.first_frame = trial.first_frame + a
    return t


def _restrict(template, names: list[str]):
    try:
        from mocapkit.track._adapt import restricted
    except ImportError:  # the module is being rewritten: drop the markers by hand
        import copy

        def restricted(t, keep_names):
            keep = set(keep_names)
            idx = [t.index(n) for n in keep_names]
            out = copy.deepcopy(t)
            out.markers = [out.markers[i] for i in idx]
            out.links = [lk for lk in out.links if lk.a in keep and lk.b in keep]
            out.rigid_groups = [
                g for g in ([n for n in g if n in keep] for g in out.rigid_groups) if len(g) > 1
            ]
            out.chains = [
                c for c in ([n for n in c if n in keep] for c in out.chains) if len(c) > 1
            ]
            if out.reference is not None:
                out.reference = out.reference[idx]
            return out

    return restricted(template, names)


def _present(trial) -> set[str]:
    """Marker names (subject prefix stripped) with at least one sample in ``trial``."""
    import numpy as np

    from mocapkit.trial import split_subject

    seen = np.isfinite(trial.positions).all(axis=2).any(axis=0)
    return {
        split_subject(n)[1]
        for n, s in zip(trial.labels, seen, strict=True)
        if s and not n.startswith("*")
    }


def _templates(spec: dict, max_frames: int | None):
    """(templates, target trial or None, info) for a case."""
    from mocapkit.io import read
    from mocapkit.template import build_template, read_template

    kind, src = spec["template"]["kind"], DATA / spec["template"]["path"]
    info: dict = {}
    target = None
    if kind == "first30":
        full = read(src)
        n = min(full.n_frames, max_frames or full.n_frames)
        k = int(0.3 * n)
        templates = build_template(_cut(full, 0, k))
        target = _cut(full, k, n)
        info["template_frames"] = [0, k]
        info["scored_frames"] = [k, n]
    elif kind == "build":
        source = read(src)
        n = min(source.n_frames, max_frames or source.n_frames)
        templates = build_template(_cut(source, 0, n))
        info["template_frames"] = [0, n]
    else:
        templates = read_template(src)
    return templates, target, info


def _truth_names(case, templates):
    import numpy as np

    if len(templates) == 1:
        names = list(templates[0].marker_names)
    else:
        names = [f"{t.name}:{m}" for t in templates for m in t.marker_names]
    names = np.array(names + [None], dtype=object)
    return names[np.where(case.truth >= 0, case.truth, len(names) - 1)]


def _fragment_stats(data, truth) -> dict:
    """Lengths of the marker fragments and count of ghost fragments in a ``*N`` trial."""
    import numpy as np

    observed = ~data.missing
    owner = np.full(observed.shape, -2, dtype=np.int64)
    owner[observed] = truth
    lengths, ghosts = [], []
    for ch in range(owner.shape[1]):
        col = observed[:, ch]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], col.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            (ghosts if owner[a, ch] < 0 else lengths).append(int(b - a))
    lengths = np.array(lengths or [0])
    lo, hi = FRAGMENT_RANGE
    return {
        "marker_fragments": int(len(lengths)),
        "marker_fragment_frames_min_median_max": [
            int(lengths.min()),
            float(np.median(lengths)),
            int(lengths.max()),
        ],
        "marker_fragments_in_range": float(((lengths >= lo) & (lengths <= hi)).mean()),
        "ghost_fragments": int(len(ghosts)),
        "ghost_fragment_frames_median": float(np.median(ghosts)) if ghosts else 0.0,
    }


def _identify_timing(seq, templates) -> dict:
    import numpy as np

    from mocapkit.identify import identify
    from mocapkit.track import scaled_template

    tpls = [scaled_template(t, seq.units) for t in templates]
    frames = np.unique(np.linspace(0, seq.n_frames - 1, min(ID_FRAMES, seq.n_frames)).astype(int))
    identify(seq.frame(int(frames[0])), tpls)  # warm-up (core import, caches)
    ms, pts, nodes, exhausted, found = [], [], [], 0, 0
    for f in frames:
        p = seq.frame(int(f))
        t0 = time.perf_counter()
        r = identify(p, tpls)
        ms.append(1000.0 * (time.perf_counter() - t0))
        pts.append(int(np.isfinite(p).all(axis=1).sum()))
        nodes.append(r.nodes)
        exhausted += "budget_exhausted" in r.flags
        found += bool(r.instances)
    return {
        "frames": int(len(frames)),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "points_median": float(np.median(pts)),
        "nodes_median": float(np.median(nodes)),
        "budget_exhausted": exhausted / len(frames),
        "frames_with_an_instance": found / len(frames),
    }


_CHECKPOINT: list[str] = []  # the child's result file


def _checkpoint(out: dict) -> None:
    """Write what is known so far, so that a case killed on timeout keeps it."""
    if _CHECKPOINT:
        Path(_CHECKPOINT[0]).write_text(json.dumps(_clean(out)))


def _maxrss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _board_counts(assigned, instances, n_markers) -> dict:
    """Seed-way counts on (F, T) labels: boards whole / partly found per frame."""
    import numpy as np

    a = assigned >= 0
    n = np.stack([a[:, s].sum(axis=1) for s in instances], axis=1)  # (F, boards)
    whole = n == np.asarray(n_markers)[None, :]
    return {
        "all_whole": float(whole.all(axis=1).mean()),
        "all_partial": float((n > 0).all(axis=1).mean()),
        "whole_per_board": [float(x) for x in whole.mean(axis=0)],
        "min_whole": float(whole.mean(axis=0).min()),
    }


def run_case(spec: dict, mode: str, opts: dict, out: dict) -> dict:
    """One case in this (child) process; ``out`` is filled as it goes (``stage``: the
    step running, kept when one fails)."""
    from mocapkit.evaluate.labeling import corrupt, name_metrics
    from mocapkit.io import read, read_frames
    from mocapkit.track import label

    out["stage"] = "template"
    templates, target, info = _templates(spec, opts["max_frames"])
    out.update(info)
    out["template_markers"] = sum(t.n_markers for t in templates)
    out["template_links"] = sum(len(t.links) for t in templates)
    out["template_rigid_groups"] = sum(len(t.rigid_groups) for t in templates)
    tpath = DATA / spec["target"]
    if not spec["truth"]:  # raw capture: no ground truth
        if tpath.suffix == ".txt":
            data = read_frames(tpath, rate=BOARD_RATE)
            if opts["max_frames"]:
                from mocapkit.trial import PointCloudSequence

                n = min(data.n_frames, opts["max_frames"])
                data = PointCloudSequence.from_frames(
                    [data.frame(f) for f in range(n)], rate=data.rate, units=data.units
                )
            seq = data
            out["rate"] = BOARD_RATE
        else:
            from mocapkit.trial import PointCloudSequence

            data = read(tpath)
            data = _cut(data, 0, min(data.n_frames, opts["max_frames"] or data.n_frames))
            seq = PointCloudSequence.from_trial(data)
        out["frames"] = int(seq.n_frames)
        out["points"] = int(len(seq.points))
        out["rss_before_label_mb"] = _maxrss_mb()
        out["stage"] = "label"
        _checkpoint(out)
        t0 = time.perf_counter()
        res = label(data, templates, **opts["label_options"])
        sec = time.perf_counter() - t0
        out["stage"] = "score"
        out.update(
            seconds=sec,
            fps=seq.n_frames / sec,
            labeled_points=int((res.labels >= 0).sum()),
            labeled_share=float((res.labels >= 0).mean()),
            right=None,
            wrong=None,
            truth="none (raw capture)",
        )
        a = res.assigned >= 0
        out["frames_half_labeled"] = float((a.mean(axis=1) >= 0.5).mean())
        if len(templates) > 1:  # the seed's boards
            out["seed_count"] = _board_counts(
                res.assigned, res.instances, [len(s) for s in res.instances]
            )
            out["flips_repaired"] = len(res.swaps)
        out["left_out_by_labeler"] = list(res.left_out)
        out["stage"] = "identify"
        out["identify_ms"] = _identify_timing(seq, templates)
        out["stage"] = "done"
        return out
    if target is None:
        target = read(tpath)
        target = _cut(target, 0, min(target.n_frames, opts["max_frames"] or target.n_frames))
    present = _present(target)
    restricted, absent = [], []
    for t in templates:
        common = [m for m in t.marker_names if m in present]
        absent += [m for m in t.marker_names if m not in present]
        if len(common) < 3:
            raise RuntimeError(
                f"template {t.name!r}: {len(common)} of its markers are in the target"
            )
        restricted.append(t if len(common) == t.n_markers else _restrict(t, common))
    templates = restricted
    names = {m for t in templates for m in t.marker_names}
    out["markers"] = sum(t.n_markers for t in templates)
    out["template_only_markers"] = sorted(absent)
    out["target_only_markers"] = sorted(present - names)
    T = out["markers"]
    drop = min(5, T // 4)
    out.update(drop=drop, ghosts=GHOSTS)
    kw = {"fragment_range": FRAGMENT_RANGE} if mode == "fragment" else {}
    out["stage"] = "corrupt"
    case = corrupt(target, templates, ghosts=GHOSTS, drop=drop, mode=mode, seed=opts["seed"], **kw)
    if mode == "fragment":
        out["fragments"] = _fragment_stats(case.data, case.truth)
    out["frames"] = int(target.n_frames)
    out["rss_before_label_mb"] = _maxrss_mb()
    out["stage"] = "label"
    _checkpoint(out)
    t0 = time.perf_counter()
    res = label(case.data, templates, **opts["label_options"])
    sec = time.perf_counter() - t0
    out["stage"] = "score"
    m = name_metrics(res, _truth_names(case, templates))
    truth = case.truth
    lab = res.labels >= 0
    out.update(
        right=m["accuracy"],
        wrong=m["wrong_rate"],
        marker_frames=m["marker_frames"],
        labeled_points=m["labeled_points"],
        points=int(len(truth)),
        ghosts_labeled=int(((truth < 0) & lab).sum()),
        missed=float(((truth >= 0) & ~lab).sum() / max(m["marker_frames"], 1)),
        seconds=sec,
        fps=target.n_frames / sec,
        left_out_by_labeler=list(res.left_out),
        adapted=sorted(res.stats.get("adapted", {})),
        calibrated="calibrated" in res.stats,
        relearned=res.stats.get("relearned"),
        relabeled=res.stats.get("relabeled"),
    )
    out["stage"] = "score file"
    out["file"] = _file_score(res, case.data, target, templates)
    if spec["protocol"] == "b" and mode == "shuffle":
        out["stage"] = "identify"
        out["identify_ms"] = _identify_timing(case.data, templates)
    out["stage"] = "done"
    return out


def _file_score(res, raw, target, templates) -> dict | None:
    """right / wrong / missing as the written output holds them: the labeled trial and
    the raw capture written as C3D, read back, and scored against the target's markers by
    position (:func:`mocapkit.evaluate.labeling.score_labels`, as ``mocapkit demo``)."""
    from mocapkit.evaluate.labeling import score_labels
    from mocapkit.io import read, write
    from mocapkit.trial import Trial

    if len(templates) != 1:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        write(raw, Path(tmp) / "raw.c3d")
        write(res.to_trial(raw if isinstance(raw, Trial) else None), Path(tmp) / "labeled.c3d")
        got = score_labels(
            read(Path(tmp) / "labeled.c3d"),
            target,
            read(Path(tmp) / "raw.c3d"),
            list(templates[0].marker_names),
        )
    return {k: got[k] for k in ("points", "right_rate", "wrong_rate", "missing_rate")}


def _body(rng, n_segments: int, per_segment: int):
    """Marker layout of a synthetic articulated body."""
    import numpy as np

    axes = rng.normal(size=(n_segments, 3))
    freq = rng.uniform(0.3, 1.2, size=n_segments)
    phase = rng.uniform(0, 6, size=n_segments)
    local = rng.uniform(-120, 120, size=(n_segments, per_segment, 3))
    local[:, :, 2] -= 150.0
    return axes, freq, phase, local, np.array([0.0, 0.0, -300.0])


def _rotation(axis, angle):
    import numpy as np

    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.asarray(angle)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def _move(body, n_frames: int, rate: float, seed: int, shift):
    """(F, M, 3) positions of ``body`` in a motion of its own (``seed``)."""
    import numpy as np

    axes, freq, phase, local, bone = body
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / rate
    root = (
        np.stack([400 * np.sin(0.5 * t + seed), 300 * t, 900 + 20 * np.sin(3 * t)], axis=1) + shift
    )
    rot = _rotation(np.array([0.0, 0.0, 1.0]), 0.4 * np.sin(0.7 * t + seed))
    joint = np.zeros((n_frames, 3))
    cols = []
    for s in range(len(axes)):
        f = freq[s] * rng.uniform(0.8, 1.2)
        rot = rot @ _rotation(axes[s], 0.6 * np.sin(2 * np.pi * f * t + phase[s] + seed))
        cols.append(root[:, None] + joint[:, None] + np.einsum("fij,mj->fmi", rot, local[s]))
        joint = joint + np.einsum("fij,j->fi", rot, bone)
    return np.concatenate(cols, axis=1)


def run_synthetic(opts: dict, out: dict) -> dict:
    """200 template markers, 2 subjects wearing them + 100 ghosts = 500 points/frame."""
    import numpy as np

    from mocapkit.evaluate.labeling import corrupt, label_metrics
    from mocapkit.template import Template, build_template
    from mocapkit.track import label
    from mocapkit.trial import Trial

    n_seg, per, rate = 10, 20, 100.0
    F = min(opts["max_frames"] or 300, 300)
    body = _body(np.random.default_rng(0), n_seg, per)
    names = [f"S{s}M{k}" for s in range(n_seg) for k in range(per)]
    clip = Trial(_move(body, 600, rate, 3, np.zeros(3)), names, rate=rate, units="mm")
    tpl = build_template(clip)[0]
    scene = Trial(
        np.concatenate(
            [
                _move(body, F, rate, 1, np.zeros(3)),
                _move(body, F, rate, 2, np.array([2500.0, 0, 0])),
            ],
            axis=1,
        ),
        [f"A:{n}" for n in names] + [f"B:{n}" for n in names],
        rate=rate,
        units="mm",
    )
    copies = [
        Template(p, tpl.markers, tpl.links, tpl.tolerance, tpl.tolerance_mode, units=tpl.units)
        for p in ("A", "B")
    ]
    case = corrupt(scene, copies, ghosts=100, drop=0, seed=opts["seed"])
    out.update(
        {
            "template_markers": tpl.n_markers,
            "rigid_groups": len(tpl.rigid_groups),
            "instances": 2,
            "ghosts": 100,
            "frames": F,
            "points_per_frame": float(np.mean(case.data.counts)),
            "rss_before_label_mb": _maxrss_mb(),
            "stage": "label",
        }
    )
    _checkpoint(out)
    t0 = time.perf_counter()
    res = label(case.data, [tpl], instances=2, **opts["label_options"])
    sec = time.perf_counter() - t0
    m = label_metrics(res, case.truth)
    out.update(right=m["accuracy"], wrong=m["wrong_rate"], seconds=sec, fps=F / sec, stage="done")
    return out


def child_main(spec_json: str, out_path: str) -> int:
    import resource
    import warnings

    warnings.simplefilter("ignore")
    job = json.loads(spec_json)
    _CHECKPOINT.append(out_path)
    cap = job["opts"]["mem_cap_gb"]
    if cap:
        b = int(cap * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (b, b))
    res: dict = {}
    try:
        if job["kind"] == "synthetic":
            run_synthetic(job["opts"], res)
        else:
            run_case(job["spec"], job["mode"], job["opts"], res)
        res["error"] = None
    except BaseException as e:  # noqa: BLE001 - every failure is a finding
        import traceback

        msg = f"{type(e).__name__}: {e}".replace("\n", " ")
        res["error"] = msg[:400]
        tb = traceback.extract_tb(e.__traceback__)
        if tb:
            res["error_at"] = f"{Path(tb[-1].filename).name}:{tb[-1].lineno} {tb[-1].name}"
    Path(out_path).write_text(json.dumps(_clean(res)))
    return 0


# ---------------------------------------------------------------------------- parent side


def _clean(x):
    """Strict JSON: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _spawn(cmd: list[str], timeout: float, **kw) -> tuple[int | None, float, str, float]:
    """Run ``cmd``; (exit status or None on timeout, peak RSS MB of that child, stderr
    tail, wall seconds)."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=kw.pop("stdout", subprocess.DEVNULL), stderr=err, **kw)
        status, ru = None, None
        while True:
            pid, st, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                status = os.waitstatus_to_exitcode(st)
                break
            if time.perf_counter() - t0 > timeout:
                p.kill()
                _, st, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.05)
        p.returncode = status if status is not None else -9  # reaped: keep Popen quiet
        wall = time.perf_counter() - t0
        err.seek(0)
        tail = err.read().decode(errors="replace").strip().splitlines()
    return status, ru.ru_maxrss / 1024.0, (tail[-1] if tail else ""), wall


def run_child(job: dict, timeout: float) -> dict:
    """One job in a child process; retried once when it fails on an import or syntax
    error (the shared tree was caught mid-edit)."""
    res = _run_child_once(job, timeout)
    if (res.get("error") or "").startswith(("ImportError", "SyntaxError", "ModuleNotFoundError")):
        time.sleep(5.0)
        first = res["error"]
        res = _run_child_once(job, timeout)
        res["retried_after"] = first
    return res


def _run_child_once(job: dict, timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        status, rss, tail, wall = _spawn(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                "--child",
                json.dumps(job),
                "--child-out",
                str(out),
            ],
            timeout,
        )
        res = json.loads(out.read_text()) if out.exists() else {}
        if status is None:
            res["error"] = f"timeout after {timeout:.0f} s in stage {res.get('stage')}"
            if res.get("stage") == "label" and res.get("frames"):
                res["fps_below"] = res["frames"] / timeout
        elif "error" not in res:
            res["error"] = f"child exited with {status}: {tail}"[:400]
    res["peak_rss_mb"] = rss
    res["wall_s"] = wall
    return res


def summarize(rows: list[dict], protocol: str) -> dict:
    rows = [r for r in rows if r["protocol"] == protocol]
    scored = [r for r in rows if r.get("right") is not None]
    failed = [r for r in rows if r.get("error")]
    lo_right, hi_wrong = TARGETS[protocol]
    out = {
        "target": {"right_min": lo_right, "wrong_max": hi_wrong},
        "runs": len(rows),
        "scored": len(scored),
        "failed": len(failed),
        "failed_cases": [f"{r['case']} [{r['mode']}]: {r['error']}" for r in failed],
    }
    if scored:
        n = sum(r["marker_frames"] for r in scored)
        out["mean_right"] = sum(r["right"] for r in scored) / len(scored)
        out["mean_wrong"] = sum(r["wrong"] for r in scored) / len(scored)
        out["pooled_right"] = sum(r["right"] * r["marker_frames"] for r in scored) / max(n, 1)
        out["pooled_wrong"] = sum(r["wrong"] * r["marker_frames"] for r in scored) / max(n, 1)
        # the same means from the written files (C3D written, read back, scored by
        # position), where a run has them
        files = [r["file"] for r in scored if r.get("file")]
        if files:
            out["file_runs"] = len(files)
            out["file_mean_right"] = sum(f["right_rate"] for f in files) / len(files)
            out["file_mean_wrong"] = sum(f["wrong_rate"] for f in files) / len(files)
        w = min(scored, key=lambda r: r["right"])
        out["worst_right"] = {
            "case": w["case"],
            "mode": w["mode"],
            "right": w["right"],
            "wrong": w["wrong"],
        }
        w = max(scored, key=lambda r: r["wrong"])
        out["worst_wrong"] = {
            "case": w["case"],
            "mode": w["mode"],
            "right": w["right"],
            "wrong": w["wrong"],
        }
        out["cases_meeting_target"] = sum(
            r["right"] >= lo_right and r["wrong"] <= hi_wrong for r in scored
        )
    ok = [r for r in rows if not r.get("error") and r.get("fps")]
    if ok:
        out["fps_min"] = min(r["fps"] for r in ok)
        out["fps_median"] = sorted(r["fps"] for r in ok)[len(ok) // 2]
        out["peak_rss_mb_max"] = max(r["peak_rss_mb"] for r in ok)
    out["meets_target"] = (
        bool(scored) and not failed and out.get("cases_meeting_target") == len(scored) == len(rows)
    )
    return out


def _output_counts(path: Path, templates, rate: float) -> dict:
    """Seed-way counts from a labeled output file."""
    import numpy as np

    from mocapkit.io import read
    from mocapkit.track import detect_swaps
    from mocapkit.trial import split_subject

    trial = read(path)
    F = trial.n_frames
    col = {}
    for k, lab in enumerate(trial.labels):
        subj, m = split_subject(lab)
        col.setdefault(m, k)
        if subj:
            col[f"{subj}:{m}"] = k
    groups, sizes, missing = [], [], []
    for t in templates:
        cs = []
        for m in t.marker_names:
            k = col.get(f"{t.name}:{m}", col.get(m))
            if k is None:
                missing.append(m)
            else:
                cs.append(k)
        groups.append(np.array(cs, dtype=np.int64))
        sizes.append(t.n_markers)
    seen = np.isfinite(trial.positions).all(axis=2)
    assigned = np.where(
        seen, np.arange(F)[:, None] * trial.n_markers + np.arange(trial.n_markers)[None, :], -1
    )
    out = _board_counts(assigned, groups, sizes)
    points = trial.positions.reshape(-1, 3)
    swaps = detect_swaps(assigned, points, groups, jump=max(400.0 / rate**2, 0.01) * 1000.0)
    out["flips_in_output"] = len(swaps)
    out["labels_not_in_output"] = missing
    out["frames"] = F
    return out


def run_8board(max_frames: int | None, timeout: float) -> dict:
    from mocapkit.template import read_template

    frames, table = DATA / BOARD_FRAMES, DATA / BOARD_TABLE
    if not frames.exists():
        return {"skipped": f"{frames} not found"}
    templates = read_template(table)
    out: dict = {
        "input": BOARD_FRAMES,
        "template": BOARD_TABLE,
        "seed_reference": {
            "all_whole": 0.844,
            "source": "seed MATLAB code under Octave 7.3, 3 mm (shared/data README)",
        },
    }
    with tempfile.TemporaryDirectory() as tmp:
        src = frames
        if max_frames:
            src = Path(tmp) / "frames.txt"
            with open(frames) as f, open(src, "w") as g:
                for k, line in enumerate(f):
                    if k >= max_frames:
                        break
                    g.write(line)
        for rate in (60, 100):
            for cmd in ("label", "identify"):
                o, r = Path(tmp) / f"{cmd}{rate}.c3d", Path(tmp) / f"{cmd}{rate}.json"
                argv = [
                    sys.executable,
                    "-m",
                    "mocapkit.cli",
                    cmd,
                    str(src),
                    "-t",
                    str(table),
                    "--rate",
                    str(rate),
                    "-o",
                    str(o),
                    "--report",
                    str(r),
                ]
                status, rss, tail, wall = _spawn(argv, timeout)
                key = f"{cmd}@{rate}Hz"
                row = {
                    "command": " ".join(
                        [
                            "mocapkit",
                            cmd,
                            BOARD_FRAMES,
                            "-t",
                            BOARD_TABLE,
                            "--rate",
                            str(rate),
                            "-o",
                            o.name,
                            "--report",
                            r.name,
                        ]
                    ),
                    "exit": status,
                    "seconds": wall,
                    "peak_rss_mb": rss,
                }
                if status != 0 or not o.exists():
                    row["error"] = tail or f"exit {status}"
                    out[key] = row
                    continue
                row["output"] = _output_counts(o, templates, rate)
                rep = json.loads(r.read_text())
                if cmd == "label":
                    inst = rep.get("rf_instances") or []
                    row["report"] = {
                        "all_whole (rf)": rep.get("rf"),
                        "whole_per_board (rf_instances)": inst,
                        "min_whole": min(inst) if inst else None,
                        "all_partial": rep.get("all_partial"),
                        "flips_repaired (swaps_repaired)": rep.get("swaps_repaired"),
                    }
                    said = [rep.get("rf"), inst]
                else:
                    inst = [v.get("complete") for v in (rep.get("instances") or {}).values()]
                    row["report"] = {
                        "all_whole (all_identified)": rep.get("all_identified"),
                        "whole_per_board (instances.complete)": inst,
                        "min_whole": min(inst) if inst else None,
                        "all_partial": rep.get("all_partial"),
                        "timing": rep.get("timing"),
                    }
                    said = [rep.get("all_identified"), inst]
                got = [row["output"]["all_whole"], row["output"]["whole_per_board"]]
                row["report_equals_output"] = bool(
                    said[0] is not None
                    and abs(said[0] - got[0]) < 1e-9
                    and len(said[1]) == len(got[1])
                    and all(
                        x is not None and abs(x - y) < 1e-9
                        for x, y in zip(said[1], got[1], strict=True)
                    )
                )
                out[key] = row
    return out


def _git() -> dict:
    def g(*a):
        try:
            return subprocess.run(
                ["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=30
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    changed = [
        ln[3:]
        for ln in g("status", "--porcelain").splitlines()
        if ln[3:].startswith(("src/", "cpp/"))
    ]
    return {
        "commit": g("rev-parse", "HEAD"),
        "subject": g("log", "-1", "--format=%s"),
        "uncommitted_in_src_or_cpp": changed,
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--protocol", default="a,b,c,d")
    ap.add_argument("--cases", default="", help="run only cases whose name holds this")
    ap.add_argument("--modes", default="shuffle,fragment")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help="cut every trial (template source and target) to its first N frames",
    )
    ap.add_argument(
        "--options", default="{}", help="JSON object of keyword arguments for mocapkit.track.label"
    )
    ap.add_argument(
        "--extras", default="synthetic,8board", help="comma list of synthetic, 8board; '' for none"
    )
    ap.add_argument(
        "--timeout",
        type=float,
        default=180.0,
        help="seconds per case (a full run stays near 20 min on 2 cores)",
    )
    ap.add_argument(
        "--mem-cap-gb",
        type=float,
        default=8.0,
        help="address-space cap of each case's process (0: none)",
    )
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        return child_main(args.child, args.child_out)
    options = json.loads(args.options)
    if not isinstance(options, dict):
        ap.error("--options must be a JSON object")
    protocols = [p for p in args.protocol.split(",") if p]
    modes = [m for m in args.modes.split(",") if m]
    extras = [e for e in args.extras.split(",") if e]
    bad = (
        set(protocols) - set(TARGETS)
        or set(modes) - {"shuffle", "fragment"}
        or set(extras) - {"synthetic", "8board"}
    )
    if bad:
        ap.error(f"unknown choice: {sorted(bad)}")
    opts = {
        "seed": args.seed,
        "max_frames": args.max_frames,
        "label_options": options,
        "mem_cap_gb": args.mem_cap_gb,
    }
    t_start = time.perf_counter()
    report: dict = {
        "benchmark": "label_transfer",
        "git": _git(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "nice": os.nice(0),
        },
        "settings": {
            "protocols": protocols,
            "modes": modes,
            "seed": args.seed,
            "max_frames": args.max_frames,
            "label_options": options,
            "label_options_note": "mocapkit.track.label(input, templates, **label_options):"
            " {} = the library's defaults",
            "ghosts_per_frame": GHOSTS,
            "drop": "min(5, markers // 4) per frame",
            "fragment_range": list(FRAGMENT_RANGE),
            "template_restriction": "template restricted to the markers the target holds "
            "(mocapkit.track._adapt.restricted); markers only "
            "the target has are not in the input",
            "scores": "by marker name per observed marker-frame: right = true name, "
            "wrong = another name or a ghost labeled",
            "timeout_s": args.timeout,
            "mem_cap_gb": args.mem_cap_gb,
        },
        "protocols": {p: DESCRIPTION[p] for p in protocols},
    }
    rows = []
    if not DATA.exists():
        report["skipped"] = f"{DATA} not found"
        print(json.dumps(report, indent=1, allow_nan=False))
        return 0
    for spec in case_list(protocols):
        if args.cases not in spec["name"]:
            continue
        if not (DATA / spec["target"]).exists() or not (DATA / spec["template"]["path"]).exists():
            rows.append(
                {
                    "case": spec["name"],
                    "protocol": spec["protocol"],
                    "mode": None,
                    "error": "file not found",
                }
            )
            continue
        for mode in modes if spec["truth"] else ["raw"]:
            res = run_child(
                {"kind": "case", "spec": spec, "mode": mode, "opts": opts}, args.timeout
            )
            row = {
                "case": spec["name"],
                "protocol": spec["protocol"],
                "template_source": spec["template"]["path"],
                "template_kind": spec["template"]["kind"],
                "target": spec["target"],
                "mode": mode,
                **res,
            }
            rows.append(row)
            print(
                json.dumps(
                    {
                        k: row.get(k)
                        for k in (
                            "case",
                            "mode",
                            "frames",
                            "markers",
                            "right",
                            "wrong",
                            "fps",
                            "peak_rss_mb",
                            "error",
                        )
                    }
                ),
                file=sys.stderr,
                flush=True,
            )
    report["cases"] = rows
    report["summary"] = {
        p: summarize(rows, p) for p in protocols if any(r["protocol"] == p for r in rows)
    }
    report["identify_ms_b"] = [
        {"case": r["case"], **r["identify_ms"]} for r in rows if r.get("identify_ms")
    ]
    if "synthetic" in extras:
        report["synthetic"] = run_child({"kind": "synthetic", "opts": opts}, args.timeout)
        print(json.dumps({"synthetic": report["synthetic"]}), file=sys.stderr, flush=True)
    if "8board" in extras:
        report["8board"] = run_8board(args.max_frames, args.timeout)
    report["total_seconds"] = time.perf_counter() - t_start
    text = json.dumps(_clean(report), indent=1, allow_nan=False)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
