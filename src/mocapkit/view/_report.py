"""The quality report page: summary, plots embedded as PNG, tables; and the report of a
whole batch folder (``OUTDIR/batch.json``). Works offline: nothing is fetched."""

from __future__ import annotations

import base64
import html
import io
import json
import os
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError
from mocapkit.view._plots import plot_confidence, plot_coverage, plot_link_lengths
from mocapkit.view._quality import QualityReport

WORST_LINKS = 6
MAX_GAPS_SHOWN = 8

_CSS = """
body{font:13px system-ui,sans-serif;margin:16px;color:#222;max-width:1200px}
h1{font-size:18px}h2{font-size:15px;margin-top:22px}
table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #ddd;padding:2px 7px}
th{background:#f3f4f6;text-align:left}td.n{text-align:right;font-variant-numeric:tabular-nums}
tr.bad td{background:#fdecea}img{max-width:100%;display:block}
""".strip()


def figure_png(draw, size: tuple[float, float] | None = None) -> str:
    """``draw(ax)`` on a fresh figure (no pyplot state), as a ``data:`` PNG URI."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=size or (9.0, 4.0), dpi=100)
    draw(fig.subplots())
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def worst_links(report: QualityReport, n: int = WORST_LINKS) -> list[int]:
    """Links with most frames out of range, then the largest p99 deviation."""
    order = sorted(
        range(len(report.links)),
        key=lambda k: (-report.links[k].frames_out_of_range, -(report.links[k].p99_dev_mm or 0.0)),
    )
    return order[:n]


def _table(head: list[str], rows: list[list], bad: list[bool] | None = None) -> str:
    def cell(v):
        if isinstance(v, float):
            return f'<td class="n">{v:.4g}</td>'
        if isinstance(v, int):
            return f'<td class="n">{v}</td>'
        return f"<td>{html.escape('' if v is None else str(v))}</td>"

    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for i, r in enumerate(rows):
        cls = ' class="bad"' if bad and bad[i] else ""
        out.append(f"<tr{cls}>" + "".join(cell(v) for v in r) + "</tr>")
    return "\n".join(out + ["</table>"])


def _gap_text(gaps) -> str:
    shown = [
        f"{g.start}+{g.length}"
        + (f" {g.method}" if g.method else "")
        + (f" σ{g.sigma_mm:.1f}mm" if g.sigma_mm is not None else "")
        for g in gaps[:MAX_GAPS_SHOWN]
    ]
    more = len(gaps) - MAX_GAPS_SHOWN
    return ", ".join(shown) + (f" and {more} more" if more > 0 else "")


def _marker_rows(report: QualityReport) -> tuple[list[list], list[bool]]:
    rows, bad = [], []
    for m in sorted(report.markers, key=lambda m: m.coverage):
        longest = max((g.length for g in m.gaps), default=0)
        rows.append(
            [
                m.name,
                round(100 * m.coverage, 2),
                len(m.gaps),
                longest,
                sum(1 for g in m.gaps if not g.filled),
                _gap_text(m.gaps),
            ]
        )
        bad.append(m.coverage < 0.9)
    return rows, bad


def _link_rows(report: QualityReport) -> tuple[list[list], list[bool]]:
    rows, bad = [], []
    for k in worst_links(report, len(report.links)):
        x = report.links[k]
        rows.append(
            [
                x.a,
                x.b,
                x.median_mm,
                x.p99_dev_mm,
                x.frames_out_of_range,
                x.filled_frames_out_of_range,
                x.frames_measured,
                f"{x.min_mm:.1f}-{x.max_mm:.1f}",
            ]
        )
        bad.append(x.frames_out_of_range > 0)
    return rows, bad


def _plots(report: QualityReport) -> list[str]:
    n_rows = len(report.markers)
    cols = [m.column for m in report.markers]
    labels = report.labels
    uris = [
        figure_png(
            lambda ax: plot_coverage(report.status, labels, cols, ax=ax),
            (9.0, max(2.0, 0.14 * n_rows + 1.2)),
        )
    ]
    which = worst_links(report)
    if which:
        names = [f"{x.a}-{x.b}" for x in report.links]
        bounds = np.array([[x.min_mm, x.max_mm] for x in report.links])
        uris.append(
            figure_png(lambda ax: plot_link_lengths(report.lengths, names, bounds, which, ax=ax))
        )
    if report.confidence is not None:
        uris.append(figure_png(lambda ax: plot_confidence(report.confidence, ax=ax), (9.0, 2.4)))
    return uris


def report_body(report: QualityReport, title: str) -> str:
    """The HTML of one trial's report (no ``<html>`` wrapper)."""
    s = report.summary
    facts = [
        ["frames", s["frames"]],
        ["rate (Hz)", s["rate"]],
        ["units", s["units"]],
        ["labeled markers", s["labeled_markers"]],
        ["unlabeled trajectories", s["unlabeled_trajectories"]],
        ["mean coverage", s["coverage_mean"]],
        ["worst marker", f"{s['worst_marker']} ({100 * (s['coverage_min'] or 0):.1f} %)"],
        ["gaps (unfilled / filled)", f"{s['gaps']} ({s['gaps_unfilled']} / {s['gaps_filled']})"],
        ["filled samples", s["samples_filled"]],
        ["fill methods", ", ".join(f"{k} {v}" for k, v in s["fill_methods"].items())],
        [
            "links",
            f"{s['links']} ({s['links_from']}), {s['links_out_of_range']} ever out of range",
        ],
        ["suspected swaps", s["swaps"]],
        [
            "label confidence",
            "not reported by the labeler"
            if s["confidence_mean"] is None
            else f"mean {s['confidence_mean']:.3f}",
        ],
    ]
    parts = [f"<h1>{html.escape(title)}</h1>", _table(["", ""], facts)]
    parts += [f'<img alt="plot" src="{u}">' for u in _plots(report)]
    parts.append("<h2>Suspected swaps</h2>")
    parts.append(
        _table(
            ["first frame (row)", "frames", "markers"],
            [[w.frame, w.frames, " / ".join(w.markers)] for w in report.swaps],
        )
        if report.swaps
        else "<p>None found.</p>"
    )
    rows, bad = _marker_rows(report)
    parts += [
        "<h2>Markers (worst coverage first)</h2>",
        _table(
            [
                "marker",
                "coverage %",
                "gaps",
                "longest",
                "unfilled",
                "gaps: first row+length method",
            ],
            rows,
            bad,
        ),
    ]
    rows, bad = _link_rows(report)
    parts += [
        "<h2>Links (worst first; lengths in mm)</h2>",
        _table(
            [
                "a",
                "b",
                "median",
                "p99 deviation",
                "out of range",
                "of them filled",
                "frames measured",
                "accepted",
            ],
            rows,
            bad,
        ),
    ]
    return "\n".join(parts)


def page(body: str, title: str) -> str:
    """A complete offline HTML page around ``body``."""
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{html.escape(title)} - mocapkit report</title>",
            '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
            "style-src 'unsafe-inline'; img-src data:\">",
            f"<style>{_CSS}</style></head><body>",
            body,
            "</body></html>",
            "",
        ]
    )


def read_batch(folder: str | os.PathLike) -> list[dict]:
    """The ``trials`` of ``folder/batch.json``."""
    path = Path(folder) / "batch.json"
    if not path.is_file():
        raise InputFileError(
            "is a folder without batch.json (give a trial or a batch OUTDIR)", folder
        )
    try:
        data = json.loads(path.read_text())
        trials = data["trials"]
        if not isinstance(trials, list):
            raise TypeError
    except (ValueError, KeyError, TypeError):
        raise InputFileError(
            "is not a batch record (strict JSON with a trials list)", path
        ) from None
    return [t for t in trials if isinstance(t, dict)]


def batch_output(folder: Path, entry: dict) -> Path | None:
    """The output file of one batch trial, resolved against the folder."""
    out = entry.get("output")
    if not out:
        return None
    p = Path(out)
    if p.is_absolute() or not (folder / p).exists():
        return p
    return folder / p
