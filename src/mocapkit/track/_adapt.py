"""A template of one subject calibrated to another: frames labeled by parts
(:func:`mocapkit.identify.identify_by_parts`), then the link ranges re-learned from them.

Part of labeling (it needs identification), so it sits in :mod:`mocapkit.track`, above
:mod:`mocapkit.identify`; it was ``mocapkit.template._adapt``."""

from __future__ import annotations

import copy

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template
from mocapkit.trial import PointCloudSequence

ADAPT_FRAMES = 150  # frames labeled by parts: enough poses to span the link ranges
MIN_SAMPLES = 5  # a link seen in fewer labeled frames keeps its stretched range
# Range kept from the labeled frames: percentiles drop the odd mislabel, the margin covers
# poses between the sampled frames.
PERCENTILE = 2.0
MARGIN = 0.05
MIN_SEEN = 0.4  # fraction of the sampled frames in which a kept marker was found
PROBE_FRAMES = 3  # frames a template is tried on before it is taken for another subject's


def sample_frames(n_frames: int, count: int = ADAPT_FRAMES) -> np.ndarray:
    """(K,) frame indices spread evenly over the trial."""
    return np.unique(np.linspace(0, n_frames - 1, min(count, n_frames)).round().astype(int))


def label_by_parts(
    seq: PointCloudSequence, template: Template, frames: np.ndarray, stretch: float
) -> np.ndarray:
    """(K, M, 3) positions of the template markers found by parts in each of ``frames``,
    NaN where not found."""
    from mocapkit.identify import identify_by_parts, plate_templates

    plates = plate_templates(template)
    out = np.full((len(frames), template.n_markers, 3), np.nan)
    for k, f in enumerate(frames):
        pts = seq.frame(int(f))
        found = identify_by_parts(pts, template, stretch=stretch, plates=plates)
        out[k, found >= 0] = pts[found[found >= 0]]
    return out


def relearn_ranges(template: Template, positions: np.ndarray, stretch: float) -> Template:
    """The template with each link's range taken from labeled frames (plates without the
    margin for unsampled poses: they are as rigid there).

    Parameters
    ----------
    template : Template
    positions : (K, M, 3) ndarray
        Template markers in K labeled frames, NaN where not labeled.
    stretch : float
        Relative widening of the links seen in fewer than :data:`MIN_SAMPLES` frames.

    Returns
    -------
    Template
        A copy (a rigid link seen too rarely keeps its range); its ``extra["adapted"]``
        counts the links re-learned.
    """
    from mocapkit.identify import rigid_pairs

    out = copy.deepcopy(template)
    idx = template.link_index
    d = np.linalg.norm(positions[:, idx[:, 0]] - positions[:, idx[:, 1]], axis=2)
    learned = 0
    for k, (link, rigid) in enumerate(zip(out.links, rigid_pairs(template), strict=True)):
        seen = d[:, k][np.isfinite(d[:, k])]
        if seen.size >= MIN_SAMPLES:
            lo, hi = np.percentile(seen, [PERCENTILE, 100.0 - PERCENTILE])
            margin = 0.0 if rigid else MARGIN
            link.min, link.max = float(lo) * (1.0 - margin), float(hi) * (1.0 + margin)
            learned += 1
        elif not rigid:
            link.min, link.max = link.min * (1.0 - stretch), link.max * (1.0 + stretch)
    out.extra = {**out.extra, "adapted": {"links": learned, "frames": int(len(positions))}}
    return out


def adapt_template(
    seq: PointCloudSequence,
    template: Template,
    *,
    stretch: float = 0.25,
    frames: int = ADAPT_FRAMES,
) -> Template:
    """Calibrate a template learned on another subject to the subject of ``seq``.

    Parameters
    ----------
    seq : PointCloudSequence
        The trial to label, in the template's units.
    template : Template
        With rigid groups (marker plates); without, it is returned unchanged.
    stretch : float
        How much the subjects' links between plates may differ (relative).
    frames : int
        Frames labeled by parts to learn the ranges from.

    Returns
    -------
    Template
        Link ranges of this subject (``extra["adapted"]`` says from how much).
    """
    if not template.rigid_groups or seq.n_frames == 0:
        return template
    sample = sample_frames(seq.n_frames, frames)
    positions = label_by_parts(seq, template, sample, stretch)
    out = relearn_ranges(template, positions, stretch)
    # markers the parts rarely find keep wide guessed ranges that would blow the
    # whole-template search up: they are left out of the calibrated template
    seen = np.isfinite(positions[:, :, 0]).mean(axis=0)
    return restricted(
        out, [m.name for m, s in zip(out.markers, seen, strict=True) if s >= MIN_SEEN]
    )


def restricted(template: Template, names: list[str]) -> Template:
    """The template of the markers ``names`` only (links, groups and reference pose)."""
    keep = set(names)
    idx = [template.index(n) for n in names]
    out = copy.deepcopy(template)
    out.markers = [out.markers[i] for i in idx]
    out.links = [l for l in out.links if l.a in keep and l.b in keep]
    out.rigid_groups = [[n for n in g if n in keep] for g in out.rigid_groups]
    out.rigid_groups = [g for g in out.rigid_groups if len(g) > 1]
    out.chains = [[n for n in c if n in keep] for c in out.chains]
    out.chains = [c for c in out.chains if len(c) > 1]
    if out.reference is not None:
        out.reference = out.reference[idx]
    if out.posture is not None:
        out.posture = out.posture[idx]
    out.extra = {
        **out.extra,
        "adapted": {
            **out.extra.get("adapted", {}),
            "left_out": [m.name for m in template.markers if m.name not in keep],
        },
    }
    return out


def finds_nothing(seq: PointCloudSequence, template: Template) -> bool:
    """Whether ``template`` identifies no instance in any of a few spread frames."""
    from mocapkit.identify import identify

    return not any(
        identify(seq.frame(int(f)), [template]).instances
        for f in sample_frames(seq.n_frames, PROBE_FRAMES)
    )


def adapt_templates(
    seq: PointCloudSequence, templates: list[Template], *, force: bool = False
) -> tuple[list[Template], dict]:
    """:func:`adapt_template` on each template with rigid groups that finds nothing in
    ``seq`` (every one with ``force``).

    Returns the templates and, per adapted template name, its ``extra["adapted"]``.
    Each template is taken for one subject (the parts label one instance per frame).
    """
    out, info = [], {}
    for t in templates:
        if t.rigid_groups and seq.n_frames and (force or finds_nothing(seq, t)):
            t = adapt_template(seq, t)
            info[t.name] = t.extra["adapted"]
            if t.n_markers == 0:  # say what happened, not "the template has no markers"
                raise MocapkitError(
                    f"template {t.name!r}: calibration to this subject by its marker "
                    f"plates found none of its {len(info[t.name].get('left_out', []))} "
                    f"markers often enough in {info[t.name].get('frames', 0)} frames",
                    seq.source.get("path"),
                )
        out.append(t)
    return out, info
