"""`mocapkit info` and `mocapkit convert`: reading and writing trials."""

from __future__ import annotations

from mocapkit.cli._common import _pointcloud_options, _print_json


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
