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

import copy
import time

import numpy as np

from mocapkit._geometry import rigid_align
from mocapkit.template.model import MEASURED, RELATIVE, Template
from mocapkit.track._adapt import sample_frames
from mocapkit.track._clusters import SIZE, segments_by_shape
from mocapkit.track._exchanged import repair_exchanged_pairs
from mocapkit.track._fixed import fixed_markers, label_fixed_markers
from mocapkit.track._fragments import fragment_ids, vote_fragments
from mocapkit.track._kalman import unit_scale
from mocapkit.track._mirror import repair_mirrored_groups
from mocapkit.track._pose import (
    REGISTER_GATE,
    PoseOptions,
    label_by_pose,
    marker_spacing,
    nearest_neighbours,
    registrations,
)
from mocapkit.track._register import headings, register, up_axis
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
# Another subject's template has another body's size: PiG BELT_C's walk labels 12 % of
# ANTO_M's (11-21 % taller by the distances of neighbouring markers) as it is, 82 % scaled.
SCALE_FRAMES = 20  # frames registered to measure the subject's size against the template's
SCALE_NEAR = 4  # each marker's nearest neighbours in the reference whose distances are compared
SCALE_AGREE = 0.03  # a distance ratio within this of the scale agrees with it
# share of the ratios that must agree for the scale to be believed: 0.18-0.41 where the
# registrations found the subject (PiG, same subject or another), 0.05-0.07 where they
# did not (CMU subjects in other poses: the ratios scatter and their median means nothing)
SCALE_TRUSTED = 0.12
SCALE_MIN = 0.03  # a body within this of the template's size is taken for its own
FIT_FRAMES = 20  # frames registered to tell which of two poses the trial fits better
FIT_BEST = 3  # of them, the best whose kept markers are counted (the labeler starts there)
POSTURE_GAIN = 1.25  # times the markers the reference keeps that the posture must keep
POSE_FROM = 4  # found markers nearest a lost one whose motion carries it into the trial's pose
# share of the markers a registration must keep for its frame to give the pose: pycgm's
# Sample_SM.vsk and RoboSM.vsk keep 16 and 18 of 35 in their static trials (labeled
# 39 -> 64 % and 29 -> 66 % right reposed); 59993_Frame_SM.vsk, whose default pose has
# the knees 6 mm apart, 7 (4 of them wrong: 2.2 -> 9.1 % wrong labels reposed)
REPOSE_SHARE = 0.4
SHAPE_SEGMENTS = 2  # segments found by their shape alone that give a pose to start from


def has_reference(template: Template) -> bool:
    """Whether ``template`` has a reference pose of at least a few markers."""
    ref = template.reference
    return ref is not None and int(np.isfinite(ref).all(axis=1).sum()) >= MIN_REFERENCE


def fit_share(seq: PointCloudSequence, template: Template, frames: int = PROBE_FRAMES) -> float:
    """Share of frames spread over ``seq`` in which the template's link ranges identify
    most of its markers (:data:`MOST`): 1 for a template learned on these poses, 0 for
    a static trial's on a moving subject."""
    from mocapkit.identify import identify

    picks = sample_frames(seq.n_frames, frames)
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


def subject_scale(seq: PointCloudSequence, reference: np.ndarray) -> tuple[float, float]:
    """How many times larger the subject in ``seq`` is than the reference pose's.

    The reference is registered (:func:`~mocapkit.track._register.register`) in
    :data:`SCALE_FRAMES` frames spread over the trial; each marker's distance to its
    :data:`SCALE_NEAR` nearest reference neighbours there, over the reference's distance,
    is a ratio. A wrong assignment gives any ratio, a right one the body's scale (a
    neighbour mostly rides on the same segment): the scale is the median of the ratios
    near their median, twice narrowed to within 10 %.

    Parameters
    ----------
    seq : PointCloudSequence
    reference : (M, 3) ndarray
        NaN for markers without a position.

    Returns
    -------
    scale : float
        1.0 where no ratio was measured.
    agreement : float
        Share of the ratios within :data:`SCALE_AGREE` of the scale (0 to 1).
    """
    ok = np.isfinite(reference).all(axis=1)
    ref = reference[ok]
    if len(ref) < MIN_REFERENCE or seq.n_frames == 0:
        return 1.0, 0.0
    near = nearest_neighbours(ref, SCALE_NEAR)
    d_ref = np.linalg.norm(ref[:, None] - ref[np.maximum(near, 0)], axis=2)
    gate = REGISTER_GATE * marker_spacing(ref)
    starts = headings(up_axis(ref))
    ratios = []
    for f in sample_frames(seq.n_frames, SCALE_FRAMES):
        pts = seq.frame(int(f))
        if len(pts) < MIN_REFERENCE:
            continue
        idx, _ = register(pts, ref, gate, starts=starts)
        have = (near >= 0) & (idx >= 0)[:, None] & (idx[np.maximum(near, 0)] >= 0)
        p = pts[np.maximum(idx, 0)]
        d_now = np.linalg.norm(p[:, None] - p[np.maximum(near, 0)], axis=2)
        ratios.append((d_now / np.maximum(d_ref, 1e-12))[have & (d_ref > 0)])
    r = np.concatenate(ratios) if ratios else np.empty(0)
    if r.size == 0:
        return 1.0, 0.0
    scale = float(np.median(r))
    for _ in range(2):
        near_scale = r[np.abs(r - scale) <= 0.1 * scale]
        scale = float(np.median(near_scale)) if near_scale.size else scale
    return scale, float(np.mean(np.abs(r - scale) <= SCALE_AGREE * scale))


def scaled_to_subject(seq: PointCloudSequence, template: Template) -> tuple[Template, dict]:
    """``template`` scaled to the subject of ``seq`` (:func:`subject_scale`) where the
    registrations agree on a size (:data:`SCALE_TRUSTED`) that is not the template's
    (:data:`SCALE_MIN`); as it is elsewhere. Returns the template and what was measured
    (``scale``, ``agreement``, ``applied``)."""
    scale, agreement = subject_scale(seq, template.reference)
    applied = agreement >= SCALE_TRUSTED and abs(scale - 1.0) >= SCALE_MIN
    info = {"scale": round(scale, 4), "agreement": round(agreement, 3), "applied": applied}
    return (template.scaled(scale) if applied else template), info


def from_posture(seq: PointCloudSequence, template: Template) -> tuple[Template, dict]:
    """``template`` with its typical posture as the reference pose (a motion's:
    :attr:`~mocapkit.template.model.Template.posture`) where the trial's frames fit it
    clearly better than the reference: its registrations in :data:`FIT_FRAMES` frames
    keep :data:`POSTURE_GAIN` times the markers in the :data:`FIT_BEST` best of them,
    where the pose labeler starts.

    The reference is the motion's frame typical by its links; another subject's trial
    is found from the typical posture (CMU 135_02 → cmu_02_05: 37 → 85 % right), the
    rest of a capture from the pose it started in (KneeltoProne01's last 70 % from its
    first 30 %: 89.3 % right from the reference, 56.2 % from the posture, which kept
    136 markers against the reference's 130; 135_02's posture in cmu_02_05: 64 against
    31).

    Returns the template and ``{"kept_reference", "kept_posture", "posture"}`` (whether
    the posture was taken), ``{}`` where there is no posture.
    """
    if template.posture is None or template.reference is None:
        return template, {}
    kept = [_kept_markers(seq, pose) for pose in (template.reference, template.posture)]
    taken = kept[1] >= POSTURE_GAIN * kept[0] and kept[1] > kept[0]
    info = {"kept_reference": kept[0], "kept_posture": kept[1], "posture": taken}
    if not info["posture"]:
        return template, info
    out = copy.deepcopy(template)
    out.reference = out.posture
    return out, info


def _kept_markers(seq: PointCloudSequence, pose: np.ndarray) -> int:
    """Markers kept by the registrations of ``pose`` in the :data:`FIT_BEST` best of
    :data:`FIT_FRAMES` frames spread over ``seq``."""
    options = PoseOptions(start_frames=FIT_FRAMES)
    ranked, hints = registrations(seq, pose, marker_spacing(pose), options)
    return int(sum((hints[f] >= 0).sum() for f in ranked[:FIT_BEST]))


def reposed(seq: PointCloudSequence, template: Template) -> tuple[Template, dict]:
    """A model's default pose (``template.reference_pose == "model"``: a ``.vsk``'s or an
    OpenSim model's, every joint at zero) put into the pose the subject holds in
    ``seq``; a measured reference as it is.

    A skeleton at zero has its arms at its sides and its feet together, a subject in a
    static trial its arms out and feet apart: the distances across joints that the pose
    labeler starts from are those of no frame (pycgm Sample_SM.vsk: LFIN-LTHI 130 mm,
    572 in the static trial). The default pose is registered in frames spread over the
    trial (:func:`~mocapkit.track._pose.registrations`); in the frame where most markers
    kept their distances, those markers take their points' positions and each other
    marker is carried by the rigid motion of the :data:`POSE_FROM` found markers nearest
    it in the default pose. Where no registration kept :data:`REPOSE_SHARE` of the
    markers (59993_Frame_SM.vsk's default pose has the knees 6 mm apart), the rigid
    segments of four markers or more are found by their shape alone
    (:func:`_segments_found`), and at least :data:`SHAPE_SEGMENTS` of them give the
    pose; else the default pose is kept.

    Returns the template (a copy with the trial's pose, ``reference_pose`` "measured")
    and ``{"frame", "found"}``: the frame and (M,) whether each marker was found there
    (not carried), or ``{}`` when the reference was kept.
    """
    ref = template.reference
    if template.reference_pose == MEASURED or ref is None:
        return template, {}
    ranked, hints = registrations(seq, ref, marker_spacing(ref), PoseOptions())
    frame = ranked[0]
    idx = hints[frame]
    known = int(np.isfinite(ref).all(axis=1).sum())
    if (idx >= 0).sum() < REPOSE_SHARE * known:  # the segments alone, by their shape
        frame, idx = _segments_found(seq, template)
    found = np.flatnonzero(idx >= 0)
    if len(found) < max(MIN_REFERENCE, POSE_FROM, SHAPE_SEGMENTS * SIZE):
        return template, {}
    pts = seq.frame(frame)
    pose = np.full(ref.shape, np.nan)
    pose[found] = pts[idx[found]]
    for m in np.flatnonzero((idx < 0) & np.isfinite(ref).all(axis=1)):
        near = found[np.argsort(np.linalg.norm(ref[found] - ref[m], axis=1))[:POSE_FROM]]
        # x_now = R x_ref + t, the nearest found markers' rigid motion
        rot, shift = rigid_align(ref[near], pose[near])
        pose[m] = rot @ ref[m] + shift
    out = copy.deepcopy(template)
    out.reference, out.reference_pose = pose, MEASURED
    return out, {"frame": int(frame), "found": idx >= 0}


def _segments_found(seq: PointCloudSequence, template: Template) -> tuple[int, np.ndarray]:
    """The frame of :data:`SCALE_FRAMES` spread over ``seq`` in which the template's
    rigid groups of four or more markers are found by their shape alone
    (:func:`~mocapkit.track._clusters.segments_by_shape`) with the most markers, and
    (M,) the point of each marker there (-1 elsewhere)."""
    groups = [[template.index(n) for n in g] for g in template.rigid_groups if len(g) >= SIZE]
    mm = unit_scale(seq.units) / 1000.0
    best = (0, np.full(template.n_markers, -1, dtype=np.int64))
    if not groups:
        return best
    for f in sample_frames(seq.n_frames, SCALE_FRAMES):
        idx = segments_by_shape(seq.frame(int(f)), template.reference, groups, mm)
        if (idx >= 0).sum() > (best[1] >= 0).sum():
            best = (int(f), idx)
    return best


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
    lab_fixed: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """``assigned`` (F, M) with the labels the reference pose says are on the wrong
    point moved: two close markers exchanged (:mod:`~mocapkit.track._exchanged`),
    stretches shifted along a limb (:mod:`~mocapkit.track._shifted`; those
    of ``doubtful`` markers that fit none unlabeled) and markers fixed in the lab
    (:mod:`~mocapkit.track._fixed`), of those ``lab_fixed`` (M,) allows where given: a
    reference taken from this very trial (:func:`reposed`) has the markers it found
    there at their points, and the others only where their neighbours' motion carried
    them, on whatever point is near; and what moved."""
    mm = unit_scale(seq.units) / 1000.0
    assigned, exchanged = repair_exchanged_pairs(assigned, seq.points, template.reference, mm=mm)
    assigned, shifted = repair_shifted_labels(
        assigned, seq.points, template.reference, mm=mm, doubtful=doubtful
    )
    fixed = fixed_markers(seq.points, seq.offsets, template.reference, mm=mm)
    if lab_fixed is not None:
        fixed = {m: at for m, at in fixed.items() if lab_fixed[m]}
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
    lab_fixed: np.ndarray | None = None,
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
    assigned, checks = reference_checked(assigned, seq, template, lab_fixed=lab_fixed)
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
