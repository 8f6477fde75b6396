"""The ``mocapkit`` command line: argument parsing and dispatch only.

Bad input ends with one line on stderr naming the file and the problem, and exit code 2.
Set ``MOCAPKIT_DEBUG=1`` to see a traceback instead.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable

from mocapkit import __version__
from mocapkit.errors import MocapkitError

EXIT_BAD_INPUT = 2


def _json_ready(obj):
    """NaN and infinity have no JSON form: they become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_ready(v) for v in obj]
    if hasattr(obj, "tolist"):  # NumPy scalars and arrays
        return _json_ready(obj.tolist())
    return obj


def to_json(obj) -> str:
    """Strict JSON text of a result (no NaN, no Infinity)."""
    return json.dumps(_json_ready(obj), indent=2, allow_nan=False, default=str)


def _print_json(obj) -> None:
    print(to_json(obj))


def write_report(report: dict, path: str | None) -> None:
    """Write a JSON report atomically (``None`` writes nothing)."""
    if path is None:
        return
    from mocapkit.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(to_json(report))


# -- info ---------------------------------------------------------------------------------
def _info(args) -> int:
    from mocapkit.io import read
    from mocapkit.summary import format_summary, summarize

    summary = summarize(read(args.file, rate=args.rate, units=args.units))
    if args.json:
        _print_json(summary)
    else:
        print(format_summary(summary))
    return 0


def _add_info(sub) -> None:
    p = sub.add_parser("info", help="frames, rate, units, markers, missing data and gaps")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print JSON")
    _pointcloud_options(p)
    p.set_defaults(func=_info)


# -- convert ------------------------------------------------------------------------------
def _convert(args) -> int:
    from mocapkit.io import read, write

    trial = read(args.input, rate=args.rate, units=args.units)
    trial.add_log("convert", input=str(args.input), output=str(args.output))
    write(trial, args.output, nan=args.nan)
    return 0


def _add_convert(sub) -> None:
    p = sub.add_parser("convert", help="convert between C3D, TRC and point-cloud text")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--nan", action="store_true", help="write missing TRC cells as NaN")
    _pointcloud_options(p)
    p.set_defaults(func=_convert)


def _pointcloud_options(p) -> None:
    p.add_argument("--rate", type=float, default=100.0,
                   help="frame rate of a point-cloud text input (default 100)")
    p.add_argument("--units", default="mm", help="units of a point-cloud text input")


# -- template: `mocapkit template build|show|convert` ----------------------------------------
def _template_build(args) -> int:
    from mocapkit.io import read
    from mocapkit.template import acceptance, build_template, write_template

    trial = read(args.trial)
    templates = build_template(trial, links=args.links, stretch=args.stretch,
                               percentile=args.percentile, target=args.target)
    write_template(templates, args.output)
    report = {"trial": str(args.trial), "output": str(args.output), "templates": []}
    for t in templates:
        acc = acceptance(t, trial)
        report["templates"].append({"name": t.name, "markers": t.n_markers,
                                    "links": len(t.links), "tolerance": t.tolerance,
                                    "units": t.units, "acceptance": acc})
        print(f"{t.name}: {t.n_markers} markers, {len(t.links)} links, tolerance "
              f"{t.tolerance:.4g} {t.units}; accepts {acc['accepted']}/{acc['frames']} fully "
              "visible frames", file=sys.stderr)
    write_report(report, args.report)
    return 0


def _template_show(args) -> int:
    from pathlib import Path

    from mocapkit.template import read_template
    from mocapkit.template._plot import image_format
    from mocapkit.template._show import format_template, template_summary

    if args.plot:  # a bad image path fails before any output
        image_format(args.plot)
        if Path(args.plot).resolve() == Path(args.template).resolve():
            raise MocapkitError("refusing to overwrite the input file; choose another "
                                "output", args.plot)
    templates = read_template(args.template)
    if args.json:
        _print_json({"file": str(args.template),
                     "templates": [template_summary(t) for t in templates]})
    else:
        print("\n\n".join(format_template(t) for t in templates))
    if args.plot:
        _template_plot(templates, args.plot)
    return 0


def _template_plot(templates, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mocapkit.template import plot_template
    from mocapkit.template._plot import save_figure

    drawn = [t for t in templates if t.reference is not None]
    if not drawn:
        raise MocapkitError("no template of the file has a reference pose to draw", path)
    fig = plt.figure(figsize=(6 * len(drawn), 6))
    for k, t in enumerate(drawn, start=1):
        plot_template(t, fig.add_subplot(1, len(drawn), k, projection="3d"))
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)


def _template_convert(args) -> int:
    from mocapkit.template import read_template, write_template

    write_template(read_template(args.input), args.output)
    return 0


def _add_template(sub) -> None:
    p = sub.add_parser("template", help="marker-set templates: build, show, convert")
    tsub = p.add_subparsers(dest="template_command", required=True, metavar="ACTION")
    b = tsub.add_parser("build", help="learn a template from a labeled trial")
    b.add_argument("trial", metavar="LABELED_TRIAL")
    b.add_argument("-o", "--output", required=True,
                   help="template file (.toml, .mars, .vsk, .xml, .txt)")
    b.add_argument("--stretch", type=float, default=None, metavar="MM",
                   help="tolerance in mm added to both ends of every link's range "
                        "(default 1 mm, about the measurement noise)")
    b.add_argument("--links", default=None, metavar="FILE",
                   help="template file giving the marker set and links to learn")
    b.add_argument("--percentile", type=float, default=0.05,
                   help="percent of each link's samples outside the fully visible frames "
                        "left out on each side (0.05)")
    b.add_argument("--target", type=float, default=0.999,
                   help="fraction of fully visible frames to accept; the ranges span all "
                        "but the most outlying others (0.999)")
    b.add_argument("--report", default=None, help="write a JSON report here")
    b.set_defaults(func=_template_build)
    s = tsub.add_parser("show", help="markers, links, chains, warnings and near-symmetries")
    s.add_argument("template")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument("--plot", default=None, metavar="PNG",
                   help="draw the reference pose and links into this image")
    s.set_defaults(func=_template_show)
    c = tsub.add_parser("convert", help="convert between template formats")
    c.add_argument("input")
    c.add_argument("output")
    c.set_defaults(func=_template_convert)


# -- train: `mocapkit train DATA... --model lstm|bilstm|raw-lstm -o MODEL_DIR` ---------------
def _train(args) -> int:
    from mocapkit.fill.lstm._train import TrainOptions, marker_set, train

    markers, chains, centre = marker_set(args.template, args.template_name)
    opts = TrainOptions(model=args.model, width=args.width, depth=args.depth, rate=args.rate,
                        chunk=args.chunk, window=args.window, batch=args.batch, lr=args.lr,
                        noise=args.noise, bone_loss=args.bone_loss, inputs=args.inputs,
                        max_steps=args.steps,
                        max_minutes=args.minutes, eval_every=args.eval_every,
                        patience=args.patience, val_fraction=args.val_fraction,
                        test_fraction=args.test_fraction, seed=args.seed,
                        device=args.device, threads=args.threads)
    model = train(args.data, args.output, chains, markers, centre, opts, resume=args.resume,
                  log=(lambda line: print(line, file=sys.stderr)) if args.verbose else None)
    t = model.config["training"]
    summary = {"model": args.output, "steps": t["steps"], "seconds": t["seconds"],
               "cpu_seconds": t["cpu_seconds"], "threads": t["threads"],
               "stopped": t["stopped"], "best_val": t["best_val"],
               "val_rmse_mm": t["val_rmse_mm"]}
    _print_json(summary)
    write_report(model.config["training"], args.report)
    return 0


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train a gap-filling LSTM on complete captures")
    p.add_argument("data", nargs="+", help="training captures (C3D/TRC)")
    p.add_argument("-o", "--output", required=True, help="model directory to write")
    p.add_argument("--model", choices=["lstm", "bilstm", "raw-lstm"], default="bilstm",
                   help="seed LSTM on bone features, bidirectional one, or raw baseline")
    p.add_argument("--template", help="template file whose chains define the bones "
                   "(default: the CMU 41-marker set)")
    p.add_argument("--template-name", help="which template of the file")
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--depth", type=int, default=2)
    p.add_argument("--rate", type=float, default=60.0, help="model frame rate (Hz)")
    p.add_argument("--chunk", type=int, default=192, help="training sequence length (frames)")
    p.add_argument("--window", type=int, default=384, help="inference window (frames)")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--noise", type=float, default=0.3, help="input noise, in s.d. (Eq. 7)")
    p.add_argument("--bone-loss", type=float, default=None, help="bone-length loss weight")
    p.add_argument("--inputs", choices=["zero", "interp"], default=None,
                   help="hidden inputs: zero (default) or interpolated with residual output")
    p.add_argument("--steps", type=int, default=3000, help="maximum training steps")
    p.add_argument("--minutes", type=float, default=25.0, help="wall-clock limit")
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--patience", type=int, default=6)
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--test-fraction", type=float, default=0.2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto (GPU if present), cpu or cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--resume", action="store_true", help="continue from checkpoint.pt")
    p.add_argument("--report", help="write the training record as JSON")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per evaluation")
    p.set_defaults(func=_train)


# -- fill -------------------------------------------------------------------------------
def _fill(args) -> int:
    from tqdm import tqdm

    from mocapkit.fill import fill
    from mocapkit.gaps import find_gaps
    from mocapkit.io import read, write

    _check_fill_arguments(args)
    trial = read(args.input, rate=args.rate, units=args.units)
    template = None
    if args.template:
        from mocapkit.template import read_template

        template = read_template(args.template)
        names = {n for t in template for n in t.marker_names}
        if not names & (set(trial.labels) | set(trial.stripped_labels)):
            raise MocapkitError(f"none of the template's markers are in {args.input}",
                                args.template)
    n_gaps = len(find_gaps(trial.missing, interior=True))
    with tqdm(total=n_gaps, desc="fill", unit="gap", file=sys.stderr, disable=None) as bar:
        filled, report = fill(trial, method=args.method, max_gap=args.max_gap,
                              template=template, smoothing=args.smoothing,
                              progress=bar.update)
    report["input"], report["output"] = str(args.input), str(args.output)
    write(filled, args.output)
    write_report(report, args.report)
    print(f"filled {report['gaps_filled']} gaps ({report['samples_filled']} samples), "
          f"left {report['gaps_left']}", file=sys.stderr)
    return 0


def _check_fill_arguments(args) -> None:
    """Before any work: a finite positive smoothing and an output type that can be written."""
    import math
    from pathlib import Path

    from mocapkit.io import POINTCLOUD_SUFFIXES

    if args.smoothing is not None and not (math.isfinite(args.smoothing)
                                           and args.smoothing > 0):
        raise MocapkitError(f"--smoothing must be a finite number > 0, got {args.smoothing}")
    out = Path(args.output)
    if out.suffix.lower() not in (".c3d", ".trc", *POINTCLOUD_SUFFIXES):
        raise MocapkitError(f"unknown output type {out.suffix!r} (use .c3d, .trc, .txt or "
                            ".csv)", out)


def _add_fill(sub) -> None:
    from mocapkit.fill import METHOD_NAMES

    p = sub.add_parser("fill", help="fill gaps: spline, Woltring, pattern, rigid body, PCA, "
                       "model averaging, LSTM or auto")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="filled file (.c3d, .trc...)")
    p.add_argument("--method", choices=METHOD_NAMES, default="auto",
                   help="auto (default): cubic/Woltring spline up to 0.2 s, model averaging "
                   "(with the LSTM when its model matches) beyond")
    p.add_argument("--max-gap", type=int, default=None, metavar="N",
                   help="leave gaps longer than N frames empty (they are reported)")
    p.add_argument("-t", "--template", help="template file: rigid groups give segments, "
                   "links give bone lengths")
    p.add_argument("--smoothing", type=float, default=None,
                   help="Woltring spline penalty (default: generalised cross-validation)")
    p.add_argument("--report", help="write the per-gap report as JSON")
    _pointcloud_options(p)
    p.set_defaults(func=_fill)


def _eval_fill(args) -> int:
    from tqdm import tqdm

    from mocapkit.evaluate.protocols import (
        DEFAULT_METHODS,
        build_scenarios,
        learned_methods,
        prepare_truth,
        run_protocol,
    )
    from mocapkit.io import read

    _check_eval_fill_arguments(args)
    truth = read(args.truth)
    if args.gap_seconds is not None:
        args.gap_frames = max(int(round(args.gap_seconds * truth.rate)), 1)
    methods = args.methods or list(DEFAULT_METHODS) + learned_methods(truth)
    probe = prepare_truth(truth, args.protocol, args.markers)
    total = len(methods) * len(build_scenarios(probe, args.protocol, args.seed,
                                               args.gap_frames, args.repeats))
    with tqdm(total=total, desc="eval fill", file=sys.stderr, disable=None) as bar:
        result = run_protocol(truth, args.protocol, methods, args.markers, args.gap_frames,
                              args.seed, args.repeats, progress=bar.update)
    result["truth"] = str(args.truth)
    write_report(result, args.json)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        from mocapkit.io import atomic_path
        from mocapkit.plot import plot_fill_errors

        fig, _ = plot_fill_errors(result)
        with atomic_path(args.plot) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight",
                        format=os.path.splitext(args.plot)[1][1:].lower())
    for sc in result["scenarios"]:
        scores = ", ".join(f"{m} {'-' if r['rmse_cm'] is None else format(r['rmse_cm'], '.2f')}"
                           for m, r in sc["results"].items())
        print(f"{sc['name']}: RMSE cm {scores}")
    return 0


def _check_eval_fill_arguments(args) -> None:
    """Before any work: gap lengths and repeats that make sense, a plot type that exists."""
    import math

    if args.gap_seconds is not None and not (math.isfinite(args.gap_seconds)
                                             and args.gap_seconds > 0):
        raise MocapkitError(f"--gap-seconds must be a finite number > 0, got "
                            f"{args.gap_seconds}")
    if args.gap_frames is not None and args.gap_frames < 1:
        raise MocapkitError(f"--gap-frames must be at least 1, got {args.gap_frames}")
    if args.repeats < 1:
        raise MocapkitError(f"--repeats must be at least 1, got {args.repeats}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.figure import Figure

        kinds = Figure().canvas.get_supported_filetypes()
        if os.path.splitext(args.plot)[1][1:].lower() not in kinds:
            raise MocapkitError(f"unknown image type; use one of {', '.join(sorted(kinds))}",
                                args.plot)


def _add_eval_fill(evsub) -> None:
    from mocapkit.evaluate.protocols import PROTOCOLS

    p = evsub.add_parser("fill", help="hide samples of complete data and score fill methods")
    p.add_argument("truth", help="complete trial (ground truth)")
    p.add_argument("--protocol", choices=PROTOCOLS, default="seed")
    p.add_argument("--markers", nargs="+", help="evaluate on these markers only")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--gap-frames", type=int, help="gap length replacing the protocol's")
    g.add_argument("--gap-seconds", type=float, help="gap length in seconds")
    p.add_argument("--seed", type=int, default=0, help="fixes the masks")
    p.add_argument("--repeats", type=int, default=6, help="gap placements per scenario")
    p.add_argument("--methods", nargs="+", help="methods to compare (default: all)")
    p.add_argument("--json", help="write the results as JSON")
    p.add_argument("--plot", help="write a PNG of error against gap length per method")
    p.set_defaults(func=_eval_fill)


# -- label: `mocapkit label` and `mocapkit eval label` -------------------------------------
def _label_templates(paths: list[str], units: str | None = None) -> list:
    """Templates of ``-t`` files; a labeled C3D/TRC trial gives templates learned from it."""
    from mocapkit.errors import MocapkitError
    from mocapkit.template import build_template, read_template

    out = []
    for path in paths:
        if str(path).lower().endswith((".c3d", ".trc")):
            from mocapkit.io import read

            out += build_template(read(path))
        else:
            out += read_template(path)
    for t in out:
        if not t.links:
            raise MocapkitError(f"template {t.name!r} has no links: labeling needs link "
                                "lengths (build one with `mocapkit template build`)")
    return out


def _label_options(args) -> dict:
    opts = {"model": args.model}
    if args.acceleration is not None:
        opts["acceleration"] = args.acceleration
    if args.budget is not None:
        opts["identify_options"] = {"budget": args.budget}
    return opts


def _label(args) -> int:
    from mocapkit.io import read, write
    from mocapkit.track import label

    trial = read(args.input, rate=args.rate, units=args.units)
    templates = _label_templates(args.template)
    adapt = {"auto": None, "yes": True, "no": False}[args.adapt]
    res = label(trial, templates, args.subjects, backward=not args.forward_only,
                progress=True, adapt=adapt, **_label_options(args))
    out = res.to_trial(like=trial)
    out.add_log("label", input=str(args.input), templates=[t.name for t in templates],
                instances=args.subjects, rf=res.rf, swaps_repaired=len(res.swaps),
                # rigid templates given a reference pose learned from this trial
                reference_learned=res.stats.get("reference_learned", {}),
                # templates of another subject calibrated to this one
                adapted=res.stats.get("adapted", {}))
    write(out, args.output)
    report = res.report()
    report.update(input=str(args.input), output=str(args.output))
    write_report(report, args.report)
    print(f"labeled {report['labeled_points']}/{report['points']} points in "
          f"{report['frames']} frames; RF {res.rf:.4f}; {len(res.swaps)} swaps repaired; "
          f"{res.fps:.0f} frames/s", file=sys.stderr)
    return 0


def _label_arguments(p) -> None:
    p.add_argument("--model", choices=("cv", "ca"), default="cv",
                   help="Kalman motion model: constant velocity or acceleration (cv)")
    p.add_argument("--acceleration", type=float, default=None, metavar="M_S2",
                   help="1-sigma reachable acceleration in m/s^2 (120)")
    p.add_argument("--budget", type=int, default=None,
                   help="search nodes per identification (default of mocapkit.identify)")


def _add_label(sub) -> None:
    p = sub.add_parser("label", help="label markers over time (tracking + identification)")
    p.add_argument("input", help="C3D/TRC trajectories (labeled or not) or point-cloud text")
    p.add_argument("-t", "--template", action="append", required=True,
                   help="template file (repeat for several); a labeled C3D/TRC is learned")
    p.add_argument("--subjects", type=int, default=1,
                   help="instances of each template (subjects wearing it), default 1")
    p.add_argument("-o", "--output", required=True, help="labeled C3D/TRC")
    p.add_argument("--report", default=None, help="write a JSON report here")
    p.add_argument("--forward-only", action="store_true",
                   help="no backward pass (what the streaming Labeler gives)")
    p.add_argument("--adapt", choices=("auto", "yes", "no"), default="auto",
                   help="calibrate a template learned on another subject to this one: "
                        "its marker plates (rigid groups) are found alone, the links "
                        "between them taken loosely, and the link ranges re-learned from "
                        "those frames; markers rarely found are left out. auto: when the "
                        "template finds nothing in a few probe frames (default auto)")
    _label_arguments(p)
    _pointcloud_options(p)
    p.set_defaults(func=_label)


def _eval_label(args) -> int:
    from mocapkit.evaluate.labeling import evaluate_labeling, rf_vs_points, rf_vs_tolerance
    from mocapkit.io import read
    from mocapkit.template import build_template

    truth = read(args.truth)
    templates = _label_templates(args.template) if args.template else build_template(truth)
    mode = "fragment" if args.fragment else "shuffle"
    result = evaluate_labeling(truth, templates, ghosts=args.ghosts, drop=args.drop,
                               mode=mode, noise=args.noise, seed=args.seed,
                               **_label_options(args))
    result.update(truth=str(args.truth), templates=[t.name for t in templates])
    if args.tolerance_sweep:
        result["rf_vs_tolerance"] = rf_vs_tolerance(truth, templates[0], seed=args.seed)
    if args.points_sweep:
        result["rf_vs_points"] = rf_vs_points(truth, templates[0], seed=args.seed)
    _print_json(result)
    write_report(result, args.json)
    return 0


def _add_eval_label(evsub) -> None:
    p = evsub.add_parser("label", help="strip labels, corrupt, relabel and score")
    p.add_argument("truth", metavar="TRUTH", help="labeled C3D/TRC")
    p.add_argument("-t", "--template", action="append", default=None,
                   help="template file (default: learned from TRUTH)")
    p.add_argument("--ghosts", type=int, default=3, help="ghost points per frame (3)")
    p.add_argument("--drop", type=int, default=5, help="markers occluded per frame (5)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--shuffle", action="store_true",
                     help="shuffle the points of every frame (default)")
    how.add_argument("--fragment", action="store_true",
                     help="cut trajectories into unlabeled fragments instead")
    p.add_argument("--noise", type=float, default=0.0, metavar="MM",
                   help="Gaussian noise added to every coordinate, mm")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tolerance-sweep", action="store_true",
                   help="also RF against link tolerance 2-40 mm (seed Fig. 11)")
    p.add_argument("--points-sweep", action="store_true",
                   help="also RF against 40-200 points with several instances (Table 12)")
    p.add_argument("--json", default=None, help="write the results here too")
    _label_arguments(p)
    p.set_defaults(func=_eval_label)


# -- identify: `mocapkit identify FRAMES -t TEMPLATE -o OUT` (every frame alone) -----------
def _identify(args) -> int:
    from mocapkit.identify import identify_frames
    from mocapkit.io import read_frames, write
    from mocapkit.template import read_template

    frames = read_frames(args.frames, rate=args.rate, units=args.units)
    templates = [t for path in args.template for t in read_template(path)]
    trial, report = identify_frames(frames, templates, instances=args.instances,
                                    tolerance=args.tolerance,
                                    learn_reference=args.learn_reference, progress=True)
    write(trial, args.output)
    report.update(input=str(args.frames), output=str(args.output))
    write_report(report, args.report)
    return 0


def _add_identify(sub) -> None:
    p = sub.add_parser("identify", help="label every frame alone by template graph matching")
    p.add_argument("frames", metavar="FRAMES", help="points of each frame (labels ignored)")
    p.add_argument("-t", "--template", action="append", required=True,
                   help="template file (repeat for several)")
    p.add_argument("-o", "--output", required=True, help="labeled output (.c3d, .trc)")
    p.add_argument("--report", help="JSON: per-frame flags, identified share, timing")
    p.add_argument("--tolerance", type=float, help="absolute link tolerance in mm")
    p.add_argument("--instances", type=int, default=1, help="most instances per template")
    p.add_argument("--learn-reference", type=int, default=0, metavar="N",
                   help="learn reference poses from the first N frames first")
    _pointcloud_options(p)
    p.set_defaults(func=_identify)


# -- eval: `mocapkit eval label` and `mocapkit eval fill` ------------------------------------
# each takes the eval subparsers and adds one command
_EVAL_ADDERS: list[Callable] = [_add_eval_fill, _add_eval_label]


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="benchmark labeling or gap filling on ground truth")
    evsub = p.add_subparsers(dest="eval_command", required=True, metavar="WHAT")
    for add in _EVAL_ADDERS:
        add(evsub)


# -- subcommands register here, in the order `mocapkit --help` lists them -----------------
_ADDERS: list[Callable] = [_add_info, _add_convert, _add_eval, _add_template, _add_train,
                           _add_fill, _add_label, _add_identify]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mocapkit", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mocapkit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for add in _ADDERS:
        add(sub)
    return parser


_OUTPUT_ARGS = ("output", "report", "json", "plot")


def check_paths(args: argparse.Namespace) -> None:
    """Before any work: outputs go to existing folders, never onto an input file, and no
    two outputs share a name (a report written over the result would lose it)."""
    from pathlib import Path

    from mocapkit.io import check_output_path

    inputs = set()
    for key, value in vars(args).items():
        if key in _OUTPUT_ARGS:
            continue
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, str) and os.path.isfile(v):
                inputs.add(Path(v).resolve())
    seen: dict = {}
    for key in _OUTPUT_ARGS:
        value = getattr(args, key, None)
        if not isinstance(value, str):
            continue
        out = Path(value)
        if out.resolve() in inputs:
            raise MocapkitError("refusing to overwrite an input file; choose another output",
                                out)
        if out.resolve() in seen:
            raise MocapkitError(f"--{key} and --{seen[out.resolve()]} name the same file", out)
        seen[out.resolve()] = key
        if key != "output" or out.suffix:  # `train -o DIR` writes a folder
            check_output_path(out)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_paths(args)
        return int(args.func(args) or 0)
    except MocapkitError as exc:
        if os.environ.get("MOCAPKIT_DEBUG"):
            raise
        print(f"mocapkit {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a file system refusal: permissions, full disk, a folder...
        if os.environ.get("MOCAPKIT_DEBUG"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"mocapkit {args.command}: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("mocapkit: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"mocapkit {args.command}: out of memory", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
