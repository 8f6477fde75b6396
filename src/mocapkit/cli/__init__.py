"""The ``mocapkit`` command line: argument parsing and dispatch only.

Bad input ends with one line on stderr naming the file and the problem, and exit code 2.
Set ``MOCAPKIT_DEBUG=1`` to see a traceback instead.

Each subcommand lives in a private module: ``_data`` (info, convert), ``_template``
(template build|show|convert), ``_train`` (train), ``_fill`` (fill, eval fill) and
``_label`` (label, eval label, identify); ``_common`` holds the JSON output and the
shared arguments. This module builds the parser, checks the paths and turns bad input
into one line and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from mocapkit import __version__
from mocapkit.cli._batch import _add_batch
from mocapkit.cli._common import EXIT_BAD_INPUT, to_json, write_report
from mocapkit.cli._data import _add_convert, _add_info
from mocapkit.cli._demo import _add_demo
from mocapkit.cli._fill import _add_eval_fill, _add_fill
from mocapkit.cli._label import _add_eval_label, _add_identify, _add_label
from mocapkit.cli._live import _add_live
from mocapkit.cli._template import _add_template
from mocapkit.cli._train import _add_train
from mocapkit.cli._view import _add_report, _add_view
from mocapkit.errors import MocapkitError

__all__ = ["EXIT_BAD_INPUT", "build_parser", "check_paths", "main", "to_json", "write_report"]


# -- eval: `mocapkit eval label` and `mocapkit eval fill` ------------------------------------
# each takes the eval subparsers and adds one command
_EVAL_ADDERS: list[Callable] = [_add_eval_fill, _add_eval_label]


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="benchmark labeling or gap filling on ground truth")
    evsub = p.add_subparsers(dest="eval_command", required=True, metavar="WHAT")
    for add in _EVAL_ADDERS:
        add(evsub)


# -- subcommands register here, in the order `mocapkit --help` lists them -----------------
_ADDERS: list[Callable] = [
    _add_info,
    _add_convert,
    _add_eval,
    _add_template,
    _add_train,
    _add_fill,
    _add_label,
    _add_identify,
    _add_view,
    _add_report,
    _add_batch,
    _add_live,
    _add_demo,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mocapkit", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mocapkit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for add in _ADDERS:
        add(sub)
    return parser


_OUTPUT_ARGS = ("output", "report", "json", "plot", "save_template")


def check_paths(args: argparse.Namespace) -> None:
    """Before any work: outputs go to existing folders, never onto an input file, and no
    two outputs share a name (a report written over the result would lose it)."""
    from pathlib import Path

    from mocapkit.io import check_output_path
    from mocapkit.io._atomic import is_stream
    from mocapkit.io._sidecar import sidecar_path

    inputs = set()
    for key, value in vars(args).items():
        if key in _OUTPUT_ARGS:
            continue
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, str) and os.path.isfile(v):
                inputs.add(Path(v).resolve())
                inputs.add(sidecar_path(Path(v).resolve()))  # its provenance is input too
    seen: dict = {}
    for key in _OUTPUT_ARGS:
        value = getattr(args, key, None)
        if not isinstance(value, str) or is_stream(value):
            continue
        out = Path(value)
        if out.resolve() in inputs:
            raise MocapkitError("refusing to overwrite an input file; choose another output", out)
        if out.resolve() in seen:
            raise MocapkitError(f"--{key} and --{seen[out.resolve()]} name the same file", out)
        seen[out.resolve()] = key
        if key != "output" or out.suffix:  # `train -o DIR` writes a folder
            check_output_path(out)


_INPUT_ARGS = ("input", "file", "frames", "trial", "truth", "template", "data")


def _main_input(args: argparse.Namespace) -> str | None:
    """The file a command works on, to name when an error names none."""
    for key in _INPUT_ARGS:
        value = getattr(args, key, None)
        value = value[0] if isinstance(value, list) and value else value
        if isinstance(value, str):
            return value
    return None


class Terminated(BaseException):
    """SIGTERM, raised so that temporary outputs are removed as on Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"mocapkit: warning: {message}", file=sys.stderr if file is None else file)


def _report(args: argparse.Namespace, exc: BaseException) -> int:
    """One line on stderr naming the file at fault; the exit code for bad input."""
    if isinstance(exc, MocapkitError):
        text = str(exc)
        where = _main_input(args)
        if exc.path is None and where and not exc.reason.startswith("-"):
            text = f"{where}: {exc.reason}"  # the data of this file cannot be processed
    elif isinstance(exc, MemoryError):
        where = _main_input(args)
        text = f"{where}: out of memory" if where else "out of memory"
    else:  # OSError: a file system refusal (permissions, full disk, a folder...)
        where = exc.filename or _main_input(args)
        text = f"{where}: {exc.strerror or exc}" if where else str(exc.strerror or exc)
    print(f"mocapkit {args.command}: {' '.join(text.split())}", file=sys.stderr)
    return EXIT_BAD_INPUT


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    warnings.showwarning = _one_line_warning
    try:
        check_paths(args)
        return int(args.func(args) or 0)
    except BrokenPipeError:  # `mocapkit ... | head`: the reader left, nothing is wrong
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no flush error at exit
        return 141
    except (MocapkitError, OSError, MemoryError) as exc:
        if os.environ.get("MOCAPKIT_DEBUG"):
            raise
        return _report(args, exc)
    except RecursionError:
        if os.environ.get("MOCAPKIT_DEBUG"):
            raise
        where = _main_input(args)
        print(
            f"mocapkit {args.command}: {where + ': ' if where else ''}input nested too "
            "deeply to read",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("mocapkit: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("mocapkit: terminated", file=sys.stderr)
        return 143
