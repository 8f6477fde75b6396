"""`mocapkit batch`: label and fill many trials on a Dask cluster (local by default)."""

from __future__ import annotations

import argparse
import sys

from mocapkit.cli._common import step_options, write_report
from mocapkit.cli._fill import _fill_step_arguments
from mocapkit.cli._label import _label_step_arguments


def _explicit(parser: argparse.ArgumentParser, args, options: dict, **renamed) -> dict:
    """The options given on the command line (not left at their defaults)."""
    return {k: v for k, v in options.items() if v != parser.get_default(renamed.get(k, k))}


def _step_options(args) -> tuple[dict, dict]:
    """Options of `label` and `fill` by name; with a manifest, only those given here (the
    manifest's defaults stand for the others)."""
    from mocapkit.fill import fill_file
    from mocapkit.track import label_file

    label = step_options(label_file, args)
    fill = step_options(fill_file, args, template="fill_template")
    if args.manifest:
        label = _explicit(args.parser, args, label)
        fill = _explicit(args.parser, args, fill, template="fill_template")
    return (
        {k: v for k, v in label.items() if v is not None or k != "template"},
        {k: v for k, v in fill.items() if v is not None or k != "template"},
    )


def _memory_limit(text: str) -> str | float:
    """Dask's forms: a size ("4GB"), a share of the memory (0.5), "auto", 0 for none."""
    try:
        return float(text)
    except ValueError:
        return text


def _check_batch_arguments(args) -> None:
    from pathlib import Path

    from mocapkit.errors import MocapkitError

    if args.workers is not None and args.workers < 1:
        raise MocapkitError(f"--workers must be at least 1, got {args.workers}")
    if args.batch_report:
        folder = Path(args.batch_report).parent
        if not folder.is_dir() and folder.resolve() != Path(args.out_dir).resolve():
            raise MocapkitError(f"output folder {str(folder)!r} does not exist", args.batch_report)


def _batch(args) -> int:
    from mocapkit.batch import run

    _check_batch_arguments(args)
    label, fill = _step_options(args)
    result = run(
        args.inputs,
        args.out_dir,
        args.steps,
        label=label,
        fill=fill,
        manifest=args.manifest,
        scheduler=args.scheduler,
        workers=args.workers,
        memory_limit=_memory_limit(args.memory_limit),
        dashboard=args.dashboard,
        force=args.force,
    )
    if args.batch_report:
        write_report(result.to_dict(), args.batch_report)
    for rec in result.failed:
        print(f"mocapkit batch: {rec.error}", file=sys.stderr)
    s = result.summary
    print(
        f"batch: {s.done} done, {s.skipped} skipped, {s.failed} failed of {s.total} "
        f"trials in {s.wall_seconds:.1f} s ({s.cpu_seconds:.1f} CPU-s on {s.workers} "
        f"workers); records in {args.out_dir}/batch.json",
        file=sys.stderr,
    )
    return result.exit_code


def _add_batch(sub) -> None:
    p = sub.add_parser(
        "batch",
        help="label and fill many trials on a Dask cluster",
        description="Label then fill every trial, as `mocapkit label` and "
        "`mocapkit fill` would one by one, on a Dask cluster: a local one of "
        "--workers processes by default, or --scheduler's. Exit 0 when every "
        "trial is done or skipped, 1 when some failed, 2 for bad arguments.",
    )
    p.add_argument(
        "inputs",
        nargs="*",
        metavar="INPUT",
        help="files, folders (searched recursively for .c3d/.trc) or quoted globs",
    )
    p.add_argument(
        "-o",
        "--output",
        dest="out_dir",
        metavar="OUTDIR",
        required=True,
        help="output folder (created), mirroring the inputs' layout",
    )
    p.add_argument(
        "-t",
        "--template",
        action="append",
        default=None,
        help="labeling template (repeat for several); a labeled C3D/TRC is learned",
    )
    p.add_argument(
        "--fill-template",
        default=None,
        metavar="T",
        help="template for filling (`mocapkit fill -t`)",
    )
    p.add_argument(
        "--steps",
        default=None,
        help="comma-separated: label,fill (default, or the manifest's), label, fill",
    )
    p.add_argument(
        "--manifest",
        default=None,
        metavar="FILE.toml",
        help="per-folder and per-trial options (and inputs); see the README",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes, one thread each (default: the cores)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on this Dask scheduler instead: tcp://host:port, or the "
        "JSON file of `dask scheduler --scheduler-file`",
    )
    p.add_argument(
        "--memory-limit",
        default="auto",
        help="per local worker, as Dask takes it: 4GB, 0.5 (of the memory), auto (default)",
    )
    p.add_argument(
        "--dashboard",
        action="store_true",
        help="serve the local cluster's Dask dashboard on port 8787",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="redo trials an earlier run finished with the same input and options",
    )
    p.add_argument(
        "--report",
        dest="batch_report",
        default=None,
        metavar="R.json",
        help="write the records (as batch.json) here too",
    )
    _label_step_arguments(p)
    _fill_step_arguments(p)
    p.set_defaults(func=_batch, parser=p)
