"""`mocapkit demo`: the whole lab pipeline on the sample that ships with mocapkit.

A template is built from the sample subject's static trial; the walk loses its labels,
its points are shuffled, 5 markers are hidden and 3 ghosts added in every frame (seeded),
which gives a raw capture; that is labeled with the template, filled, and reported. The
labeling is scored against the walk's own labels, from what ``labeled.c3d`` holds. The
template never sees the scored frames.
"""

from __future__ import annotations

import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

SEED = 0
HIDDEN = 5  # markers occluded in every frame
GHOSTS = 3  # ghost points in every frame

OUTPUTS = (
    "template.toml",
    "raw.c3d",
    "labeled.c3d",
    "subject.toml",
    "filled.c3d",
    "label.json",
    "fill.json",
    "view.html",
    "report.html",
)


@contextmanager
def _step(name: str, times: dict):
    """A one-tick progress bar on stderr for a step that reports no progress of its own,
    and its wall time in ``times``."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    with tqdm(total=1, desc=name, unit="step", file=sys.stderr, disable=None) as bar:
        yield
        bar.update(1)
    times[name] = time.perf_counter() - t0


def _pages(out: Path, times: dict) -> list[str]:
    """view.html and report.html of the filled trial, as `mocapkit view` and `mocapkit
    report` write them."""
    from mocapkit.cli import build_parser

    tpl, filled = str(out / "template.toml"), str(out / "filled.c3d")
    commands = [
        ["view", filled, "-o", str(out / "view.html"), "-t", tpl],
        [
            "report",
            filled,
            "-o",
            str(out / "report.html"),
            "--fill-report",
            str(out / "fill.json"),
            "--label-report",
            str(out / "label.json"),
            # the subject's template learned in motion: the static trial's link ranges
            # are one pose's, and every link of a walk leaves them
            "-t",
            str(out / "subject.toml"),
        ],
    ]
    with _step("pages", times):
        for argv in commands:
            args = build_parser().parse_args(argv)
            args.func(args)
    return ["view.html", "report.html"]


def _fill(labeled_path: Path, output: Path, template, progress: bool) -> dict:
    """Fill the gaps of the template's markers (``mocapkit fill --method auto``, with the
    template's segments and bones); the points left unlabeled (ghosts) are not kept."""
    from tqdm import tqdm

    from mocapkit.fill import fill
    from mocapkit.gaps import find_gaps
    from mocapkit.io import read, write

    trial = read(labeled_path).select(template.marker_names)
    n_gaps = len(find_gaps(trial.missing, interior=True))
    with tqdm(
        total=n_gaps, desc="fill", unit="gap", file=sys.stderr, disable=None if progress else True
    ) as bar:
        filled, report = fill(trial, method="auto", template=[template], progress=bar.update)
    write(filled, output)
    report.update(input=str(labeled_path), output=str(output))
    return report


def run_demo(out_dir: str | Path, *, progress: bool = True) -> dict:
    """Run the demo into ``out_dir`` (created if absent) and return its figures: the
    steps' ``times`` (s), the ``accuracy``
    (:func:`mocapkit.evaluate.labeling.score_labels`), the reports."""
    import mocapkit.data
    from mocapkit.cli._common import write_report
    from mocapkit.evaluate.labeling import corrupt, score_labels
    from mocapkit.io import read, write
    from mocapkit.template import build_template, write_template
    from mocapkit.track import label_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sample = mocapkit.data.sample()
    times: dict[str, float] = {}
    t_start = time.perf_counter()

    with _step("template", times):  # 1. from the static trial only
        static = read(sample["static"])
        template = build_template(static)[0]
        write_template(template, out / "template.toml")
    with _step("raw", times):  # 2. the walk made raw: no labels, shuffled, occluded, ghosts
        motion = read(sample["motion"])
        case = corrupt(motion, [template], ghosts=GHOSTS, drop=HIDDEN, seed=SEED)
        write(case.data, out / "raw.c3d")
    t0 = time.perf_counter()  # 3. label with the template, default options
    with warnings.catch_warnings():
        # identify_by_parts scores plates with no pair in range as the mean of nothing
        # (identify/_hierarchy.py _shape_error): harmless, said twice on this sample
        warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)
        warnings.filterwarnings(
            "ignore", "invalid value encountered in scalar divide", RuntimeWarning
        )
        label_report = label_file(
            out / "raw.c3d",
            out / "labeled.c3d",
            [out / "template.toml"],
            progress=progress,
            save_template=out / "subject.toml",  # learned in motion: the report's links
        )
    write_report(label_report, str(out / "label.json"))
    times["label"] = time.perf_counter() - t0
    t0 = time.perf_counter()  # 4. fill the template's markers, method auto
    fill_report = _fill(out / "labeled.c3d", out / "filled.c3d", template, progress)
    write_report(fill_report, str(out / "fill.json"))
    times["fill"] = time.perf_counter() - t0
    _pages(out, times)  # 5. the 3D player and the quality report
    with _step("score", times):  # against the walk's own labels, from labeled.c3d
        accuracy = score_labels(
            read(out / "labeled.c3d"), motion, read(out / "raw.c3d"), list(template.marker_names)
        )
    times["total"] = time.perf_counter() - t_start
    return {
        "out_dir": str(out),
        "sample": {k: str(v) for k, v in sample.items()},
        "static_frames": static.n_frames,
        "motion_frames": motion.n_frames,
        "markers": template.n_markers,
        "links": len(template.links),
        "raw_points": int(len(case.truth)),
        "times": times,
        "accuracy": accuracy,
        "label": label_report,
        "fill": fill_report,
    }


def _pct(k: int, n: int) -> str:
    return f"{k:,} ({100.0 * k / max(n, 1):.2f} %)"


def summary(res: dict) -> str:
    """The lines `mocapkit demo` prints."""
    t, a, lab, fil = res["times"], res["accuracy"], res["label"], res["fill"]
    edge = sum(1 for g in fil.get("left", []) if not g.get("interior"))
    left = fil["gaps_left"]
    ends = (" (at a trial end)" if edge == left else f" ({edge} at a trial end)") if edge else ""
    lines = [
        f"mocapkit demo: Plug-in Gait sample (BTKData, subject BELT_C, {res['markers']} "
        f"markers, 100 Hz) -> {res['out_dir']}",
        f"  1 template {t['template']:6.2f} s  from the static trial only "
        f"({res['static_frames']} frames): {res['markers']} markers, {res['links']} links",
        f"  2 raw      {t['raw']:6.2f} s  the walk ({res['motion_frames']} frames) unlabeled, "
        f"shuffled, {HIDDEN} hidden + {GHOSTS} ghosts/frame: {res['raw_points']:,} points",
        f"  3 label    {t['label']:6.2f} s  {lab['labeled_points']:,} of {lab['points']:,} "
        "points labeled",
        f"  4 fill     {t['fill']:6.2f} s  {fil['gaps_filled']} of {fil['n_gaps']} gaps "
        f"filled (method auto), {left} left{ends}",
        f"  5 pages    {t['pages']:6.2f} s  view.html, report.html",
        f"labels in labeled.c3d vs the walk's own, of {a['points']:,} marker points in raw.c3d:",
        f"  right {_pct(a['right'], a['points'])}   wrong {_pct(a['wrong'], a['points'])}"
        f"   missing {_pct(a['missing'], a['points'])}",
        f"wrote {', '.join(OUTPUTS)} in {t['total']:.1f} s",
    ]
    return "\n".join(lines)


def _demo(args) -> int:
    res = run_demo(args.out_dir)
    print(summary(res))
    return 0


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="clean the sample capture shipped with mocapkit: "
        "template, label, fill, view, report, and the accuracy",
    )
    p.add_argument(
        "-o",
        "--output-dir",
        dest="out_dir",
        default="mocapkit-demo",
        metavar="DIR",
        help="folder for the outputs, created if absent (./mocapkit-demo)",
    )
    p.set_defaults(func=_demo)
