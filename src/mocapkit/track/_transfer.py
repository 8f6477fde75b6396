"""Labeling with a template from elsewhere: label, calibrate, relabel.

A template learned on the very frames it labels fits every pose there; the templates a lab
has come from a static trial, the capture system's own file, another part of the capture
or another subject, and their link ranges describe other poses or another body. Such a
template is used by its reference pose (:mod:`mocapkit.track._pose`): registered in frames
spread over the trial, then tracked, each pass learning this subject's geometry from the
last. :func:`~mocapkit.track.label` tells the two cases apart by labeling with the
template's own ranges first: one from elsewhere labels little.
"""

from __future__ import annotations

import time

import numpy as np

from mocapkit.template.model import RELATIVE, Template
from mocapkit.track._exchanged import repair_exchanged_pairs
from mocapkit.track._fixed import fixed_markers, label_fixed_markers
from mocapkit.track._fragments import fragment_ids, vote_fragments
from mocapkit.track._kalman import unit_scale
from mocapkit.track._mirror import repair_mirrored_groups
from mocapkit.track._pose import PoseOptions, label_by_pose
from mocapkit.track._shifted import repair_shifted_labels
from mocapkit.trial import PointCloudSequence

# a template whose own ranges label less than this share of its marker-frames is taken
# for one from elsewhere
KEEP_SHARE = 0.5
PROBE_FRAMES = 12  # frames the template's own ranges are tried on
MOST = 0.5  # share of a template's markers an identification must find to count
MIN_REFERENCE = 4  # markers with a reference position the pose labeler needs
SHORT_RUN = 0.03  # s: shorter runs of one label are dropped (ghosts live a few frames)
# A system file's links carry their measured [min, max] and a stretch for soft tissue
# (Cortex's ExtraStretch, 15 % by default): 30-60 mm on a body's links, which lets
# markers 50 mm apart take each other's places (libmocap box.mars: 21 % right, 35 %
# wrong). Such a template is tried with this stretch first; the relabeling widens the
# links that the labeled frames show to need it (label, measure, relabel).
TIGHT_STRETCH = 0.02
LOOSE_STRETCH = 0.05  # a relative tolerance above this is tried tight first


def has_reference(template: Template) -> bool:
    """Whether ``template`` has a reference pose of at least a few markers."""
    ref = template.reference
    return ref is not None and int(np.isfinite(ref).all(axis=1).sum()) >= MIN_REFERENCE


def fit_share(seq: PointCloudSequence, template: Template, frames: int = PROBE_FRAMES) -> float:
    """Share of frames spread over ``seq`` in which the template's link ranges identify
    most of its markers (:data:`MOST`): 1 for a template learned on these poses, 0 for
    a static trial's on a moving subject."""
    from mocapkit.identify import identify

    picks = np.unique(
        np.linspace(0, seq.n_frames - 1, min(frames, seq.n_frames)).round().astype(int)
    )
    found = 0
    for f in picks:
        res = identify(seq.frame(int(f)), [template])
        found += any(m.n_found >= MOST * template.n_markers for m in res.instances)
    return found / max(len(picks), 1)


def tightened(
    seq: PointCloudSequence, templates: list[Template]
) -> tuple[list[Template], dict[str, float]]:
    """The templates with a loose relative stretch (:data:`LOOSE_STRETCH`) given the
    tight one (:data:`TIGHT_STRETCH`) where that identifies at least as many probe
    frames (:func:`fit_share`) as their own, and some; the others as they are.

    Returns the templates and, for each one tightened, its original stretch.
    """
    out, original = [], {}
    for t in templates:
        if t.links and t.tolerance_mode == RELATIVE and t.tolerance > LOOSE_STRETCH:
            tight = t.with_tolerance(TIGHT_STRETCH)
            share = fit_share(seq, tight)
            if share > 0 and share >= fit_share(seq, t):
                out.append(tight)
                original[t.name] = float(t.tolerance)
                continue
        out.append(t)
    return out, original


def can_calibrate(templates: list[Template], instances: list[int]) -> bool:
    """Whether the reference-pose labeler applies: one subject, one template with a
    reference pose."""
    return len(templates) == 1 and list(instances) == [1] and has_reference(templates[0])


def labeled_share(result) -> float:
    """Share of a :class:`~mocapkit.track.LabelResult`'s template marker-frames that are
    labeled: how much of the template it found (other points of the file, virtual
    markers or ghosts, do not count)."""
    assigned = result.assigned
    return float((assigned >= 0).mean()) if assigned.size else 0.0


def reference_checked(
    assigned: np.ndarray,
    seq: PointCloudSequence,
    template: Template,
    doubtful: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """``assigned`` (F, M) with the labels the reference pose says are on the wrong
    point moved: two close markers exchanged (:mod:`~mocapkit.track._exchanged`),
    stretches shifted along a limb (:mod:`~mocapkit.track._shifted`; those
    of ``doubtful`` markers that fit none unlabeled) and markers fixed in the lab
    (:mod:`~mocapkit.track._fixed`); and what moved."""
    mm = unit_scale(seq.units) / 1000.0
    assigned, exchanged = repair_exchanged_pairs(assigned, seq.points, template.reference, mm=mm)
    assigned, shifted = repair_shifted_labels(
        assigned, seq.points, template.reference, mm=mm, doubtful=doubtful
    )
    fixed = fixed_markers(seq.points, seq.offsets, template.reference, mm=mm)
    return label_fixed_markers(assigned, fixed), {
        "pairs_exchanged": exchanged,
        "shifted_moved": shifted["moved"],
        "doubtful_dropped": shifted["dropped"],
        "fixed_in_lab": [template.marker_names[m] for m in fixed],
    }


def label_by_reference(
    seq: PointCloudSequence,
    template: Template,
    *,
    fragments: bool = False,
    options: PoseOptions | None = None,
):
    """Label one subject by the template's reference pose (label, calibrate, relabel).

    Parameters
    ----------
    seq : PointCloudSequence
        In the template's units.
    template : Template
        With a reference pose (:func:`has_reference`).
    fragments : bool
        Label whole input fragments (the channels of a C3D/TRC) by majority.
    options : PoseOptions, optional

    Returns
    -------
    LabelResult
        ``stats["calibrated"]`` holds the pose labeler's figures.
    """
    from mocapkit.track._labeler import LabelResult

    t0 = time.perf_counter()
    from mocapkit.track._labeler import _assigned, _labels_of, drop_short_runs

    segments = [[template.index(n) for n in g] for g in template.rigid_groups]
    res = label_by_pose(seq, template.reference, options, segments)
    # a label held for a few frames only is a ghost taken while the marker was hidden
    assigned, dropped = drop_short_runs(
        _assigned(res.labels, seq, template.n_markers), max(3, round(SHORT_RUN * seq.rate))
    )
    res.stats["short_runs_dropped"] = dropped
    mm = unit_scale(seq.units) / 1000.0
    assigned, res.stats["mirror_exchanged"] = repair_mirrored_groups(
        assigned, seq.points, template.reference, mm=mm
    )
    assigned, checks = reference_checked(assigned, seq, template)
    res.stats.update(checks)
    labels = _labels_of(assigned, len(seq.points))
    splits = 0
    if fragments and "channel" in seq.source:
        frame_of = np.repeat(np.arange(seq.n_frames), seq.counts)
        frag = fragment_ids(seq.source["channel"], frame_of)
        labels, splits = vote_fragments(labels, frag, frame_of)
    stats = {"calibrated": {**res.stats, "method": "reference pose"}}
    flags = [[] for _ in range(seq.n_frames)]
    slots = np.arange(template.n_markers)
    return LabelResult(
        names=template.marker_names,
        instances=[slots],
        sequence=seq,
        labels=labels,
        flags=flags,
        splits=splits,
        seconds=time.perf_counter() - t0,
        stats=stats,
        templates=[template],
    )
