"""`mocapkit template build|show|convert`: marker-set templates (and their plot)."""

from __future__ import annotations

import sys

from mocapkit.cli._common import _print_json, write_report
from mocapkit.errors import MocapkitError


# -- template: `mocapkit template build|show|convert` ----------------------------------------
def _template_build(args) -> int:
    from mocapkit.io import read
    from mocapkit.template import acceptance, build_template, write_template

    trial = read(args.trial)
    templates = build_template(
        trial,
        links=args.links,
        stretch=args.stretch,
        percentile=args.percentile,
        target=args.target,
    )
    write_template(templates, args.output)
    report = {"trial": str(args.trial), "output": str(args.output), "templates": []}
    for t in templates:
        acc = acceptance(t, trial)
        built = t.extra.get("built", {}).get("params", {})
        segments = {
            "from": built.get("segments"),
            "static": built.get("static"),
            "marker_set": t.extra.get("marker_set"),
            "count": len(t.rigid_groups),
        }
        report["templates"].append(
            {
                "name": t.name,
                "markers": t.n_markers,
                "links": len(t.links),
                "tolerance": t.tolerance,
                "units": t.units,
                "acceptance": acc,
                "segments": segments,
            }
        )
        where = {
            "library": f" from marker set {segments['marker_set']}",
            "none": " (static trial, no library marker set matches)",
        }.get(segments["from"], "")
        print(
            f"{t.name}: {t.n_markers} markers, {len(t.links)} links, tolerance "
            f"{t.tolerance:.4g} {t.units}; accepts {acc['accepted']}/{acc['frames']} fully "
            f"visible frames; {len(t.rigid_groups)} segments{where}",
            file=sys.stderr,
        )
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
            raise MocapkitError(
                "refusing to overwrite the input file; choose another output", args.plot
            )
    templates = read_template(args.template)
    if args.json:
        _print_json(
            {"file": str(args.template), "templates": [template_summary(t) for t in templates]}
        )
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
    b.add_argument(
        "-o", "--output", required=True, help="template file (.toml, .mars, .vsk, .xml, .txt)"
    )
    b.add_argument(
        "--stretch",
        type=float,
        default=None,
        metavar="MM",
        help="tolerance in mm added to both ends of every link's range "
        "(default 1 mm, about the measurement noise)",
    )
    b.add_argument(
        "--links",
        default=None,
        metavar="FILE",
        help="template file giving the marker set and links to learn",
    )
    b.add_argument(
        "--percentile",
        type=float,
        default=0.05,
        help="percent of each link's samples outside the fully visible frames "
        "left out on each side (0.05)",
    )
    b.add_argument(
        "--target",
        type=float,
        default=0.999,
        help="fraction of fully visible frames to accept; the ranges span all "
        "but the most outlying others (0.999)",
    )
    b.add_argument("--report", default=None, help="write a JSON report here")
    b.set_defaults(func=_template_build)
    s = tsub.add_parser("show", help="markers, links, chains, warnings and near-symmetries")
    s.add_argument("template")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.add_argument(
        "--plot",
        default=None,
        metavar="PNG",
        help="draw the reference pose and links into this image",
    )
    s.set_defaults(func=_template_show)
    c = tsub.add_parser("convert", help="convert between template formats")
    c.add_argument("input")
    c.add_argument("output")
    c.set_defaults(func=_template_convert)
