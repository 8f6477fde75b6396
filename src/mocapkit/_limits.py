"""Up-front limits on sizes no real capture reaches, so that absurd inputs are refused
with a clear message instead of running for hours or exhausting memory.

Every limit sits well above real work: marker sets have tens to a few hundred markers,
frames of a few subjects a few hundred points, and sessions a few dozen subjects.
"""

from __future__ import annotations

import os

import numpy as np

from mocapkit.errors import MocapkitError

MAX_SUBJECTS = 200  # instances of one template (``--subjects``, ``--instances``)
MAX_LABEL_POINTS = 5_000  # points in one frame for identification and labeling
MAX_EXPECTED_MARKERS = 20_000  # template markers times instances, over all templates


def _frame_points(data) -> int:
    """Most points in one frame of a Trial or a PointCloudSequence."""
    if hasattr(data, "counts"):
        counts = data.counts
        return int(counts.max()) if counts.size else 0
    observed = ~np.isnan(data.positions).any(axis=2)
    return int(observed.sum(axis=1).max()) if observed.size else 0


def check_instances(instances: int, path: str | os.PathLike) -> None:
    """Refuse a number of subjects (instances of a template) outside 1..MAX_SUBJECTS."""
    if not 1 <= instances <= MAX_SUBJECTS:
        raise MocapkitError(
            f"{instances} subjects (instances) per template: give 1 to {MAX_SUBJECTS}", path
        )


def check_label_sizes(data, templates, instances: int, path: str | os.PathLike) -> None:
    """Refuse labeling work whose size no capture reaches.

    Parameters
    ----------
    data : Trial or PointCloudSequence
        The points to label.
    templates : list of Template
    instances : int
        Instances (subjects) of each template.
    path : path-like
        The input file, named in the message.

    Raises
    ------
    MocapkitError
    """
    check_instances(instances, path)
    expected = instances * sum(t.n_markers for t in templates)
    if expected > MAX_EXPECTED_MARKERS:
        raise MocapkitError(
            f"{instances} instances of {len(templates)} templates expect "
            f"{expected} markers (limit {MAX_EXPECTED_MARKERS})",
            path,
        )
    most = _frame_points(data)
    if most > MAX_LABEL_POINTS:
        raise MocapkitError(
            f"a frame holds {most} points (limit {MAX_LABEL_POINTS} for "
            "labeling): not a frame of markers",
            path,
        )
