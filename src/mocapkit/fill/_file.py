"""Fill one file as ``mocapkit fill`` does: check, read, fill, write, report.

The command line and :mod:`mocapkit.batch` both call :func:`fill_file`, so a batch output
is the single-file command's output. Its keyword arguments are named as the command's
options (``--max-gap`` is ``max_gap``).
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from mocapkit.errors import MocapkitError

__all__ = ["check_fill_options", "fill_file"]


def check_fill_options(
    output: str | os.PathLike, smoothing: float | None = None, max_sigma: float | None = None
) -> None:
    """Before any work: a finite positive smoothing and max sigma, and an output type that
    can be written.

    Raises
    ------
    MocapkitError
        Naming the option or the output file.
    """
    from mocapkit.io import POINTCLOUD_SUFFIXES

    if smoothing is not None and not (math.isfinite(smoothing) and smoothing > 0):
        raise MocapkitError(f"--smoothing must be a finite number > 0, got {smoothing}")
    if max_sigma is not None and not (math.isfinite(max_sigma) and max_sigma > 0):
        raise MocapkitError(f"--max-sigma must be a finite number of mm > 0, got {max_sigma}")
    out = Path(output)
    if out.suffix.lower() not in (".c3d", ".trc", *POINTCLOUD_SUFFIXES):
        raise MocapkitError(
            f"unknown output type {out.suffix!r} (use .c3d, .trc, .txt or .csv)", out
        )


def fill_file(
    input: str | os.PathLike,
    output: str | os.PathLike,
    *,
    template: str | os.PathLike | None = None,
    method: str = "auto",
    max_gap: int | None = None,
    smoothing: float | None = None,
    max_sigma: float | None = None,
    rate: float | None = None,
    units: str = "mm",
    progress: bool = True,
) -> dict:
    """Fill the gaps of a file and write the result, as ``mocapkit fill`` does.

    Parameters
    ----------
    input, output : path
        Trial to fill; filled file (``.c3d``, ``.trc``...), written atomically.
    template : path, optional
        Template file: rigid groups give segments, links give bone lengths. Refused when
        none of its markers is in the trial.
    method, max_gap, smoothing, max_sigma
        As :func:`~mocapkit.fill.fill` (``max_sigma`` in mm).
    rate, units
        Of a point-cloud text input.
    progress : bool
        Progress bar (gaps) on stderr.

    Returns
    -------
    dict
        The report of :func:`~mocapkit.fill.fill` with ``input`` and ``output``.
    """
    from tqdm import tqdm

    from mocapkit.fill._fill import fill
    from mocapkit.gaps import find_gaps
    from mocapkit.io import read, write

    check_fill_options(output, smoothing, max_sigma)
    trial = read(input, rate=rate, units=units)
    templates = None
    if template:
        from mocapkit.template import read_template

        templates = read_template(template)
        names = {n for t in templates for n in t.marker_names}
        if not names & (set(trial.labels) | set(trial.stripped_labels)):
            raise MocapkitError(f"none of the template's markers are in {input}", template)
    n_gaps = len(find_gaps(trial.missing, interior=True))
    with tqdm(
        total=n_gaps, desc="fill", unit="gap", file=sys.stderr, disable=None if progress else True
    ) as bar:
        filled, report = fill(
            trial,
            method=method,
            max_gap=max_gap,
            template=templates,
            smoothing=smoothing,
            max_sigma=max_sigma,
            progress=bar.update,
        )
    report["input"], report["output"] = str(input), str(output)
    write(filled, output)
    return report
