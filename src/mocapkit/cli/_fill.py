"""`mocapkit fill` and `mocapkit eval fill`: filling gaps and scoring fill methods."""

from __future__ import annotations

import os
import sys

from mocapkit.cli._common import _pointcloud_options, step_options, write_report
from mocapkit.errors import MocapkitError


# -- fill -------------------------------------------------------------------------------
def _fill(args) -> int:
    from mocapkit.fill import fill_file

    report = fill_file(args.input, args.output, **step_options(fill_file, args))
    write_report(report, args.report)
    print(
        f"filled {report['gaps_filled']} gaps ({report['samples_filled']} samples), "
        f"left {report['gaps_left']}",
        file=sys.stderr,
    )
    return 0


def _add_fill(sub) -> None:
    p = sub.add_parser(
        "fill",
        help="fill gaps: spline, Woltring, pattern, rigid body, PCA, "
        "model averaging, LSTM or auto",
    )
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="filled file (.c3d, .trc...)")
    p.add_argument(
        "-t",
        "--template",
        help="template file: rigid groups give segments, links give bone lengths",
    )
    p.add_argument("--report", help="write the per-gap report as JSON")
    _fill_step_arguments(p)
    _pointcloud_options(p)
    p.set_defaults(func=_fill)


def _fill_step_arguments(p) -> None:
    """The options of the filling step (all but input, -t, -o, --report and the point-cloud
    options): `mocapkit batch` takes them too and passes them, by name, to
    :func:`mocapkit.fill.fill_file`."""
    from mocapkit.fill import METHOD_NAMES

    p.add_argument(
        "--method",
        choices=METHOD_NAMES,
        default="auto",
        help="auto (default): cubic/Woltring spline up to 0.2 s, model averaging "
        "(with the LSTM when its model matches) beyond",
    )
    p.add_argument(
        "--max-gap",
        type=int,
        default=None,
        metavar="N",
        help="leave gaps longer than N frames empty (they are reported)",
    )
    p.add_argument(
        "--smoothing",
        type=float,
        default=None,
        help="Woltring spline penalty (default: generalised cross-validation)",
    )
    p.add_argument(
        "--max-sigma",
        type=float,
        default=None,
        metavar="MM",
        help="leave filled samples whose stated 1-sigma uncertainty is above MM "
        "empty (they are reported)",
    )


def _eval_fill(args) -> int:
    from tqdm import tqdm

    from mocapkit.evaluate.protocols import build_scenarios, prepare_truth, run_protocol
    from mocapkit.fill import DEFAULT_METHODS, learned_methods
    from mocapkit.io import read

    _check_eval_fill_arguments(args)
    truth = read(args.truth)
    if args.gap_seconds is not None:
        args.gap_frames = max(int(round(args.gap_seconds * truth.rate)), 1)
    methods = args.methods or list(DEFAULT_METHODS) + learned_methods(truth)
    probe = prepare_truth(truth, args.protocol, args.markers)
    total = len(methods) * len(
        build_scenarios(probe, args.protocol, args.seed, args.gap_frames, args.repeats)
    )
    with tqdm(total=total, desc="eval fill", file=sys.stderr, disable=None) as bar:
        result = run_protocol(
            truth,
            args.protocol,
            methods,
            args.markers,
            args.gap_frames,
            args.seed,
            args.repeats,
            progress=bar.update,
        )
    result["truth"] = str(args.truth)
    write_report(result, args.json)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        from mocapkit.io import atomic_path
        from mocapkit.plot import plot_fill_errors

        fig, _ = plot_fill_errors(result)
        with atomic_path(args.plot) as tmp:
            fig.savefig(
                tmp,
                dpi=120,
                bbox_inches="tight",
                format=os.path.splitext(args.plot)[1][1:].lower(),
            )
    for sc in result["scenarios"]:
        scores = ", ".join(
            f"{m} {'-' if r['rmse_cm'] is None else format(r['rmse_cm'], '.2f')}"
            for m, r in sc["results"].items()
        )
        print(f"{sc['name']}: RMSE cm {scores}")
    return 0


def _check_eval_fill_arguments(args) -> None:
    """Before any work: gap lengths and repeats that make sense, a plot type that exists."""
    import math

    if args.gap_seconds is not None and not (
        math.isfinite(args.gap_seconds) and args.gap_seconds > 0
    ):
        raise MocapkitError(f"--gap-seconds must be a finite number > 0, got {args.gap_seconds}")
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
            raise MocapkitError(
                f"unknown image type; use one of {', '.join(sorted(kinds))}", args.plot
            )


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
