"""The ``mocapkit`` command line: argument parsing and dispatch only.

Bad input ends with one line on stderr naming the file and the problem, and exit code 2.
Set ``MOCAPKIT_DEBUG=1`` to see a traceback instead.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable

from mocapkit import __version__
from mocapkit.errors import MocapkitError

EXIT_BAD_INPUT = 2


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=2, default=float))


def write_report(report: dict, path: str | None) -> None:
    """Write a JSON report atomically (``None`` writes nothing)."""
    if path is None:
        return
    from mocapkit.io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=float))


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


# -- eval: `mocapkit eval label` and `mocapkit eval fill` ------------------------------------
_EVAL_ADDERS: list[Callable] = []  # each takes the eval subparsers and adds one command


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="benchmark labeling or gap filling on ground truth")
    evsub = p.add_subparsers(dest="eval_command", required=True, metavar="WHAT")
    for add in _EVAL_ADDERS:
        add(evsub)


# -- subcommands register here, in the order `mocapkit --help` lists them -----------------
_ADDERS: list[Callable] = [_add_info, _add_convert, _add_eval]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mocapkit", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mocapkit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for add in _ADDERS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MocapkitError as exc:
        if os.environ.get("MOCAPKIT_DEBUG"):
            raise
        print(f"mocapkit {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("mocapkit: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print(f"mocapkit {args.command}: out of memory", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
