"""Reference poses learned from data: identify complete instances in the first frames,
align them rigidly and take the median (so the mirror check and the full rigid distances
become available for templates that only list some link lengths)."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from mocapkit._geometry import rigid_align
from mocapkit.errors import MocapkitError
from mocapkit.identify._search import Matcher
from mocapkit.template.model import Template
from mocapkit.trial import PointCloudSequence


def _median_pose(samples: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Median of (S, M, 3) poses after aligning each to the current estimate."""
    ref = samples[0]
    for _ in range(iterations):
        aligned = np.empty_like(samples)
        for k, s in enumerate(samples):
            R, t = rigid_align(s, ref)
            aligned[k] = s @ R.T + t  # x' = R x + t
        ref = np.median(aligned, axis=0)
    return ref - ref.mean(axis=0)


def estimate_reference(
    frames,
    template: Template | Sequence[Template],
    *,
    n_frames: int = 300,
    rigid: bool = True,
    min_frames: int = 10,
) -> Template | list[Template]:
    """Learn the reference pose of one or several templates from unlabeled frames.

    Complete instances (no marker missing, all templates jointly, a single supporting
    link allowed since the template may list only one for some markers) are identified
    in the first ``n_frames`` frames, rigidly aligned and reduced to their median.

    Parameters
    ----------
    frames : PointCloudSequence or sequence of (N, 3) ndarray
    template : Template or list of Template
    n_frames : int
        Frames used from the start.
    rigid : bool
        Make the whole template one rigid group (when it has none), so that all pairwise
        reference distances constrain the search.
    min_frames : int
        Complete instances needed; fewer raise :class:`MocapkitError`.

    Returns
    -------
    Template or list of Template
        Copies with ``reference`` (centred) and, if ``rigid``, ``rigid_groups`` set.
    """
    single = isinstance(template, Template)
    templates = [template] if single else list(template)
    if isinstance(frames, PointCloudSequence):
        frame_list = [frames.frame(f) for f in range(min(n_frames, frames.n_frames))]
    else:
        frame_list = [np.asarray(f, dtype=np.float64) for f in list(frames)[:n_frames]]
    # no ambiguity check: symmetric markers of a sparse seed table are what the reference
    # pose resolves (alignment and the median absorb the odd swapped sample)
    matcher = Matcher(templates, max_missing=0, min_support=1, relax=None, ambiguity=None)
    samples: list[list[np.ndarray]] = [[] for _ in templates]
    for pts in frame_list:
        res = matcher.identify(pts, mirror_check=False)
        for m in res.instances:
            if m.n_found == templates[m.template].n_markers:
                samples[m.template].append(pts[m.indices])
    out = []
    for t, tpl in enumerate(templates):
        if len(samples[t]) < min_frames:
            raise MocapkitError(
                f"template {tpl.name!r}: only {len(samples[t])} complete "
                f"instances in {len(frame_list)} frames, need {min_frames}"
            )
        new = copy.deepcopy(tpl)
        new.reference = _median_pose(np.stack(samples[t]))
        if rigid and not new.rigid_groups:
            new.rigid_groups = [new.marker_names]
        new.extra = {**new.extra, "reference_frames": len(samples[t])}
        out.append(new)
    return out[0] if single else out
