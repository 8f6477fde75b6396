"""`mocapkit label`, `mocapkit eval label` and `mocapkit identify`: labeling markers."""

from __future__ import annotations

import sys

from mocapkit.cli._common import _pointcloud_options, _print_json, step_options, write_report


# -- label: `mocapkit label` and `mocapkit eval label` -------------------------------------
def _label_templates(paths: list[str], units: str | None = None) -> list:
    """Templates of ``-t`` files; a labeled C3D/TRC trial gives templates learned from it."""
    from mocapkit.track import read_label_templates

    return read_label_templates(paths)


def _label_options(args) -> dict:
    from mocapkit.track._file import labeler_options

    return labeler_options(args.model, args.acceleration, args.budget)


def _label(args) -> int:
    from mocapkit._limits import check_instances
    from mocapkit.track import label_file

    check_instances(args.subjects, args.input)
    report = label_file(args.input, args.output, **step_options(label_file, args))
    write_report(report, args.report)
    print(
        f"labeled {report['labeled_points']}/{report['points']} points in "
        f"{report['frames']} frames; RF {report['rf']:.4f}; "
        f"{report['swaps_repaired']} swaps repaired; {report['fps']:.0f} frames/s",
        file=sys.stderr,
    )
    return 0


def _label_arguments(p) -> None:
    p.add_argument(
        "--model",
        choices=("cv", "ca"),
        default="cv",
        help="Kalman motion model: constant velocity or acceleration (cv)",
    )
    p.add_argument(
        "--acceleration",
        type=float,
        default=None,
        metavar="M_S2",
        help="1-sigma reachable acceleration in m/s^2 (120)",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=None,
        help="search nodes per identification (default of mocapkit.identify)",
    )


def _add_label(sub) -> None:
    p = sub.add_parser("label", help="label markers over time (tracking + identification)")
    p.add_argument("input", help="C3D/TRC trajectories (labeled or not) or point-cloud text")
    p.add_argument(
        "-t",
        "--template",
        action="append",
        required=True,
        help="template file (repeat for several); a labeled C3D/TRC is learned",
    )
    p.add_argument("-o", "--output", required=True, help="labeled C3D/TRC")
    p.add_argument("--report", default=None, help="write a JSON report here")
    _label_step_arguments(p)
    p.set_defaults(func=_label)


def _label_step_arguments(p) -> None:
    """The options of the labeling step (all but input, -t, -o, --report): `mocapkit
    batch` takes them too and passes them, by name, to :func:`mocapkit.track.label_file`."""
    p.add_argument(
        "--subjects",
        type=int,
        default=1,
        help="instances of each template (subjects wearing it), default 1",
    )
    p.add_argument(
        "--forward-only",
        action="store_true",
        help="no backward pass (what the streaming Labeler gives)",
    )
    p.add_argument(
        "--calibrate",
        choices=("auto", "yes", "no"),
        default="auto",
        help="label by the template's reference pose and learn this subject's "
        "geometry from the frames labeled, pass after pass (label, "
        "calibrate, relabel): for a template from a static trial, a system "
        "file, another part of the capture or another subject. auto: when "
        "labeling with the template's own link ranges labels less than "
        "half of its marker-frames (default auto)",
    )
    p.add_argument(
        "--save-template",
        default=None,
        metavar="T.toml",
        help="write the template learned from the labeled output (this "
        "subject's, for the subject's other trials)",
    )
    p.add_argument(
        "--adapt",
        choices=("auto", "yes", "no"),
        default="auto",
        help="without calibration: calibrate a template learned on another "
        "subject by its marker plates (rigid groups) found alone, the links "
        "between them taken loosely, and the link ranges re-learned from "
        "those frames; markers rarely found are left out. auto: when the "
        "template finds nothing in a few probe frames (default auto)",
    )
    _label_arguments(p)
    _pointcloud_options(p)


def _eval_label(args) -> int:
    from mocapkit.evaluate.labeling import evaluate_labeling, rf_vs_points, rf_vs_tolerance
    from mocapkit.io import read
    from mocapkit.template import build_template

    truth = read(args.truth)
    templates = _label_templates(args.template) if args.template else build_template(truth)
    mode = "fragment" if args.fragment else "shuffle"
    result = evaluate_labeling(
        truth,
        templates,
        ghosts=args.ghosts,
        drop=args.drop,
        mode=mode,
        noise=args.noise,
        seed=args.seed,
        **_label_options(args),
    )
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
    p.add_argument(
        "-t",
        "--template",
        action="append",
        default=None,
        help="template file (default: learned from TRUTH)",
    )
    p.add_argument("--ghosts", type=int, default=3, help="ghost points per frame (3)")
    p.add_argument("--drop", type=int, default=5, help="markers occluded per frame (5)")
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--shuffle", action="store_true", help="shuffle the points of every frame (default)"
    )
    how.add_argument(
        "--fragment", action="store_true", help="cut trajectories into unlabeled fragments instead"
    )
    p.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="MM",
        help="Gaussian noise added to every coordinate, mm",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--tolerance-sweep",
        action="store_true",
        help="also RF against link tolerance 2-40 mm (seed Fig. 11)",
    )
    p.add_argument(
        "--points-sweep",
        action="store_true",
        help="also RF against 40-200 points with several instances (Table 12)",
    )
    p.add_argument("--json", default=None, help="write the results here too")
    _label_arguments(p)
    p.set_defaults(func=_eval_label)


# -- identify: `mocapkit identify FRAMES -t TEMPLATE -o OUT` (every frame alone) -----------
def _identify(args) -> int:
    import numpy as np

    from mocapkit._limits import check_label_sizes
    from mocapkit.identify import identify_frames
    from mocapkit.io import write
    from mocapkit.template import read_template

    templates = [t for path in args.template for t in read_template(path)]
    frames, source = _identify_points(args, templates)
    check_label_sizes(frames, templates, args.instances, args.frames)
    trial, report = identify_frames(
        frames,
        templates,
        instances=args.instances,
        tolerance=args.tolerance,
        learn_reference=args.learn_reference,
        progress=True,
        ambiguous=args.ambiguous,
    )
    held = frames.source.get("held", [])
    if held:  # a model's outputs, written back under their names, as they were
        trial.positions = np.concatenate([trial.positions, source.positions[:, held]], axis=1)
        trial.labels = list(trial.labels) + [source.labels[c] for c in held]
        trial.filled = np.concatenate([trial.filled, source.filled[:, held]], axis=1)
        trial.residuals = None
    write(trial, args.output)
    report.update(input=str(args.frames), output=str(args.output), model_outputs_held=len(held))
    write_report(report, args.report)
    return 0


def _identify_points(args, templates):
    """The points ``identify`` labels, and the trial they came from (None for a
    point-cloud text): a processed trial's model outputs (angles, forces, segment and
    joint-centre points) are held out, as ``label`` holds them, unless a template
    names them."""
    from pathlib import Path

    from mocapkit.io import POINTCLOUD_SUFFIXES, read, read_frames
    from mocapkit.template import computed_columns
    from mocapkit.trial import PointCloudSequence

    path = Path(args.frames)
    if path.suffix.lower() in POINTCLOUD_SUFFIXES:
        return read_frames(path, rate=args.rate, units=args.units), None
    trial = read(path, rate=args.rate, units=args.units)
    held = computed_columns(trial, keep=(m for t in templates for m in t.marker_names))
    return PointCloudSequence.from_trial(trial, held), trial


def _add_identify(sub) -> None:
    p = sub.add_parser("identify", help="label every frame alone by template graph matching")
    p.add_argument("frames", metavar="FRAMES", help="points of each frame (labels ignored)")
    p.add_argument(
        "-t",
        "--template",
        action="append",
        required=True,
        help="template file (repeat for several)",
    )
    p.add_argument("-o", "--output", required=True, help="labeled output (.c3d, .trc)")
    p.add_argument("--report", help="JSON: per-frame flags, identified share, timing")
    p.add_argument("--tolerance", type=float, help="absolute link tolerance in mm")
    p.add_argument("--instances", type=int, default=1, help="most instances per template")
    p.add_argument(
        "--learn-reference",
        type=int,
        default=0,
        metavar="N",
        help="learn reference poses from the first N frames first",
    )
    p.add_argument(
        "--ambiguous",
        choices=("label", "leave"),
        default="label",
        help="an instance that another labeling fits as well (a near-symmetric "
        "board): label it by one deterministic choice, kept consistent "
        "from frame to frame, or leave those markers unlabeled; either way "
        "the frame is listed in the report's ambiguous_frames (label)",
    )
    _pointcloud_options(p)
    p.set_defaults(func=_identify)
