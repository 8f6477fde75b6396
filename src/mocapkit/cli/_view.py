"""`mocapkit view` (a 3D player in one HTML file) and `mocapkit report` (quality at a
glance, HTML with plots and strict JSON)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from mocapkit.cli._common import _pointcloud_options, write_report


def _frames(text: str | None) -> tuple[int, int | None]:
    """``A:B`` (0-based rows, B excluded; either side may be left out)."""
    from mocapkit.errors import MocapkitError

    if text is None:
        return 0, None
    a, sep, b = text.partition(":")
    try:
        start = int(a) if a.strip() else 0
        stop = int(b) if b.strip() else None
    except ValueError:
        raise MocapkitError(f"--frames must be A:B (0-based rows), got {text!r}") from None
    if not sep or start < 0 or (stop is not None and stop <= start):
        raise MocapkitError(f"--frames must be A:B with 0 <= A < B, got {text!r}")
    return start, stop


def _json_file(path: str | None) -> dict | None:
    from mocapkit.errors import InputFileError

    if path is None:
        return None
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise InputFileError(f"cannot read ({exc.strerror or exc})", path) from None
    except ValueError:
        raise InputFileError("is not JSON", path) from None
    if not isinstance(data, dict):
        raise InputFileError("is not a JSON report (an object)", path)
    return data


# -- view -------------------------------------------------------------------------------
def _view(args) -> int:
    from mocapkit.io import read
    from mocapkit.view import load_templates, write_view

    trial = read(args.input, rate=args.rate, units=args.units)
    start, stop = _frames(args.frames)
    scene = write_view(
        trial,
        args.output,
        templates=load_templates(args.template),
        up=args.up,
        start=start,
        stop=stop,
        every=args.every,
    )
    size = Path(args.output).stat().st_size
    print(
        f"wrote {args.output}: {scene.meta['frames']} frames (every "
        f"{scene.meta['every']}), {trial.n_markers} trajectories, "
        f"{len(scene.meta['links'])} links, {size / 1e6:.2f} MB",
        file=sys.stderr,
    )
    return 0


def _add_view(sub) -> None:
    p = sub.add_parser("view", help="a 3D player of a trial in one self-contained HTML file")
    p.add_argument("input", help="C3D, TRC or point-cloud text")
    p.add_argument("-o", "--output", required=True, help="the .html page to write")
    p.add_argument(
        "-t",
        "--template",
        action="append",
        help="links to draw (template file, or a labeled C3D/TRC to learn from); "
        "default: the file's MOCAPKIT template, else learned from the trial",
    )
    p.add_argument("--frames", metavar="A:B", help="0-based rows A to B (B excluded)")
    p.add_argument(
        "--every",
        type=int,
        metavar="K",
        help="show every K-th frame (default: 1, or the step that keeps the page under 15 MB)",
    )
    p.add_argument(
        "--up",
        metavar="AXIS",
        help="up axis, e.g. +z or -y (default: the C3D's Y_SCREEN, else a guess)",
    )
    _pointcloud_options(p)
    p.set_defaults(func=_view)


# -- report ------------------------------------------------------------------------------
def _trial_report(path, templates, args, fill_report=None, label_report=None):
    from mocapkit.io import read
    from mocapkit.view import read_file_meta, trial_links
    from mocapkit.view._meta import frame_confidence
    from mocapkit.view._quality import quality_report

    trial = read(path, rate=args.rate, units=args.units)
    meta = read_file_meta(trial.source.get("path"))
    conf = (label_report or {}).get("frame_confidence")
    if conf is None:
        conf = frame_confidence(trial, meta)
    links = trial_links(trial, templates, meta)
    return quality_report(trial, links, fill_report=fill_report, confidence=conf)


def _report_one(args, templates) -> int:
    from mocapkit.io import atomic_path
    from mocapkit.view._report import page, report_body

    report = _trial_report(
        args.input, templates, args, _json_file(args.fill_report), _json_file(args.label_report)
    )
    title = Path(args.input).name
    with atomic_path(args.output) as tmp:
        tmp.write_text(page(report_body(report, title), title), encoding="utf-8")
    write_report(report.to_dict(), args.json)
    s = report.summary
    print(
        f"{title}: coverage {s['coverage_mean']:.3f} (worst {s['worst_marker']} "
        f"{s['coverage_min']:.3f}), {s['gaps']} gaps ({s['gaps_unfilled']} unfilled), "
        f"{s['links_out_of_range']} of {s['links']} links out of range, "
        f"{s['swaps']} suspected swaps",
        file=sys.stderr,
    )
    return 0


def _report_batch(args, templates) -> int:
    import html

    from mocapkit.errors import MocapkitError
    from mocapkit.io import atomic_path
    from mocapkit.view._report import batch_output, page, read_batch, report_body

    folder = Path(args.input)
    trials, bodies = [], []
    for entry in read_batch(folder):
        out = batch_output(folder, entry)
        row = {
            "input": entry.get("input"),
            "output": None if out is None else str(out),
            "status": entry.get("status"),
        }
        if entry.get("status") == "done" and out is not None and out.is_file():
            try:
                r = _trial_report(out, templates, args)
                row.update(r.to_dict())
                bodies.append(report_body(r, out.name))
            except MocapkitError as exc:
                row["error"] = str(exc)
        trials.append(row)
    done = [t for t in trials if "summary" in t]
    summary = {
        "trials": len(trials),
        "reported": len(done),
        "coverage_mean": (sum(t["summary"]["coverage_mean"] or 0 for t in done) / len(done))
        if done
        else None,
        "swaps": sum(t["summary"]["swaps"] for t in done),
    }
    head = (
        f"<h1>Batch {html.escape(str(folder))}</h1><p>{len(done)} of {len(trials)} "
        "trials reported</p>"
    )
    with atomic_path(args.output) as tmp:
        tmp.write_text(page(head + "\n<hr>\n".join([""] + bodies), folder.name), encoding="utf-8")
    write_report({"trials": trials, "summary": summary}, args.json)
    print(f"{folder}: {len(done)} of {len(trials)} trials reported", file=sys.stderr)
    return 0


def _report(args) -> int:
    from mocapkit.view import load_templates

    templates = load_templates(args.template)
    if Path(args.input).is_dir():
        return _report_batch(args, templates)
    return _report_one(args, templates)


def _add_report(sub) -> None:
    p = sub.add_parser(
        "report",
        help="quality report of a trial (or a batch OUTDIR): "
        "coverage, gaps, link lengths, suspected swaps",
    )
    p.add_argument("input", help="C3D, TRC or point-cloud text, or a folder with batch.json")
    p.add_argument("-o", "--output", required=True, help="the .html report to write")
    p.add_argument("--json", metavar="R.json", help="also write the report as strict JSON")
    p.add_argument(
        "-t",
        "--template",
        action="append",
        help="links to judge (default: the file's MOCAPKIT template, else learned)",
    )
    p.add_argument(
        "--fill-report",
        metavar="F.json",
        help="`mocapkit fill --report` output: method and sigma of each gap",
    )
    p.add_argument(
        "--label-report",
        metavar="L.json",
        help="`mocapkit label --report` output (its frame_confidence, if any)",
    )
    _pointcloud_options(p)
    p.set_defaults(func=_report)
