"""Batch labeling of a whole trial: the streaming forward pass, a backward pass, swap
repair, fragment voting and a last link check."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template import computed_columns
from mocapkit.template.model import ABSOLUTE, Template
from mocapkit.track._adapt import adapt_templates
from mocapkit.track._fragments import fragment_ids, vote_fragments
from mocapkit.track._kalman import unit_scale
from mocapkit.track._mirror import repair_mirrored_groups
from mocapkit.track._relearn import (
    RELEARN_SHARE,
    learnable,
    learned_template,
    merge_assigned,
    widened,
)
from mocapkit.track._rigid import learn_references
from mocapkit.track._shape import repair_by_shape
from mocapkit.track._stream import Labeler, instance_names
from mocapkit.track._swaps import Swap, drop_spikes, repair_swaps
from mocapkit.track._transfer import (
    KEEP_SHARE,
    can_calibrate,
    fit_share,
    from_posture,
    has_reference,
    label_by_reference,
    labeled_share,
    reference_checked,
    reposed,
    scaled_to_subject,
    tightened,
)
from mocapkit.trial import PointCloudSequence, Trial

# Off its constant-velocity path by more than this (or 10 mm), a marker is suspect: a
# swap when it landed where a neighbour was going (and the neighbour where it was going,
# which motion alone almost never does), a ghost when it comes straight back.
SWAP_ACCELERATION = 100.0  # m/s^2
SPIKE_ACCELERATION = 400.0  # m/s^2
SHAPE_FLOOR = 2.0  # mm: link lengths vary at least this much (reconstruction noise)


@dataclass(kw_only=True)
class LabelResult:
    """What :func:`label` found (built by keyword: twelve fields).

    Attributes
    ----------
    names : list of str
        Label of each slot (template marker of one instance).
    instances : list of (M,) ndarray of int
        Slots of each instance.
    sequence : PointCloudSequence
        The labeled points.
    labels : (N,) ndarray of int
        Slot of every point of ``sequence``, -1 where unlabeled.
    flags : list of list of str
        What happened in each frame.
    swaps : list of Swap
        Label exchanges repaired.
    templates : list of Template
        The templates used (in the data's units, with learned reference poses).
    left_out : list of str
        Markers of the given templates that calibration to the subject left out
        (``adapt``); :meth:`to_trial` still writes an empty trajectory for each.
    """

    names: list[str]
    instances: list[np.ndarray]
    sequence: PointCloudSequence
    labels: np.ndarray
    flags: list[list[str]]
    swaps: list[Swap] = field(default_factory=list)
    spikes: int = 0
    splits: int = 0
    seconds: float = 0.0
    stats: dict = field(default_factory=dict)
    templates: list[Template] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)

    @property
    def assigned(self) -> np.ndarray:
        """(F, T) point of ``sequence.points`` labeled with each slot, -1 for none."""
        return _assigned(self.labels, self.sequence, len(self.names))

    @property
    def positions(self) -> np.ndarray:
        """(F, T, 3) labeled trajectories, NaN where unlabeled."""
        a = self.assigned
        pos = np.full(a.shape + (3,), np.nan)
        pos[a >= 0] = self.sequence.points[a[a >= 0]]
        return pos

    @property
    def labeled_fraction(self) -> np.ndarray:
        """(T,) fraction of frames in which each slot is labeled."""
        return (
            (self.assigned >= 0).mean(axis=0)
            if self.sequence.n_frames
            else np.zeros(len(self.names))
        )

    @property
    def rf_instances(self) -> np.ndarray:
        """(I,) the paper's RF per instance: frames in which its whole template is labeled."""
        a = self.assigned >= 0
        return np.array([a[:, s].all(axis=1).mean() for s in self.instances])

    @property
    def rf(self) -> float:
        """Fraction of frames in which every marker of every instance is labeled."""
        return float((self.assigned >= 0).all(axis=1).mean())

    @property
    def fps(self) -> float:
        return self.sequence.n_frames / self.seconds if self.seconds > 0 else float("inf")

    def report(self) -> dict:
        """JSON-ready summary: RF, labeled fraction per marker, repairs, speed, flags.

        Counted from the labels :meth:`to_trial` writes: ``rf`` is the share of frames in
        which every instance is whole (all its markers labeled), ``all_partial`` the share
        with every instance at least partly found; ``instances`` gives each instance's
        ``whole`` and ``partial`` shares and its ``ambiguous_frames`` (0-based frames in
        which identification of its labeled points alone finds another labeling as good:
        the labels there were kept by tracking, see
        :func:`~mocapkit.track._ambiguous.ambiguous_labels`).
        """
        from mocapkit.track._ambiguous import instance_report

        frac = self.labeled_fraction
        per = instance_report(self)
        return {
            "frames": self.sequence.n_frames,
            "points": int(len(self.sequence.points)),
            "labeled_points": int(np.count_nonzero(self.labels >= 0)),
            "rf": per["all_whole"],
            "all_partial": per["all_partial"],
            "instances": per["instances"],
            "rf_instances": self.rf_instances.tolist(),
            "labeled_fraction": {n: float(f) for n, f in zip(self.names, frac, strict=True)},
            "swaps_repaired": len(self.swaps),
            "swaps": [s._asdict() for s in self.swaps],
            "spikes_dropped": self.spikes,
            "fragments_split": self.splits,
            "seconds": self.seconds,
            "fps": self.fps,
            "stats": self.stats,
            "frame_flags": {str(f): fl for f, fl in enumerate(self.flags) if fl},
        }

    def to_trial(self, like: Trial | None = None) -> Trial:
        """Labeled trajectories, then every unlabeled point as unlabeled trajectories.

        Parameters
        ----------
        like : Trial, optional
            The input trial: its rate, units, log and source (analog data, parameters)
            carry over, and the model outputs held out of the labeling
            (``sequence.source["held"]``) are written back as they were.
        """
        seq = self.sequence
        F = seq.n_frames
        frame_of = np.repeat(np.arange(F), seq.counts)
        free = np.flatnonzero(self.labels < 0)
        channel = seq.source.get("channel")
        old = seq.source.get("labels")
        if channel is not None and old is not None:
            chan = np.asarray(channel)[free]
            cols, col_of = np.unique(chan, return_inverse=True)
            extra = [old[c] if _is_star(old[c]) else f"*{c}" for c in cols]
        else:  # a point cloud: the k-th unlabeled point of a frame goes to column k
            fr = frame_of[free]
            start = np.searchsorted(fr, np.arange(F))
            col_of = np.arange(free.size) - start[fr]
            extra = [f"*{k}" for k in range(int(col_of.max()) + 1 if free.size else 0)]
        # the template markers, then those calibration left out (empty: one trajectory
        # per marker of the templates given), then the unlabeled points
        T = len(self.names) + len(self.left_out)
        pos = np.full((F, T + len(extra), 3), np.nan)
        pos[:, : len(self.names)] = self.positions
        pos[frame_of[free], T + col_of] = seq.points[free]
        held = list(seq.source.get("held", []))
        if like is not None and held:  # a model's outputs, as they were
            pos = np.concatenate([pos, like.positions[:, held]], axis=1)
            extra = extra + [like.labels[c] for c in held]
        labels = _unique_names(self.names + self.left_out + extra)
        if like is not None:
            out = like.copy()
            out.positions, out.labels = pos, labels
            out.residuals = None
            out.filled = np.zeros(pos.shape[:2], dtype=bool)
            return out
        return Trial(
            pos,
            labels,
            rate=seq.rate,
            units=seq.units,
            first_frame=seq.first_frame,
            log=list(seq.log),
            source={k: v for k, v in seq.source.items() if k not in ("channel", "labels", "held")},
        )


def _is_star(name: str) -> bool:
    from mocapkit.trial import is_unlabeled, split_subject

    return is_unlabeled(split_subject(name)[1])


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0)
        seen[n] = k + 1
        out.append(n if k == 0 else f"{n}_{k}")
    return out


def _assigned(labels: np.ndarray, seq: PointCloudSequence, n_slots: int) -> np.ndarray:
    frame_of = np.repeat(np.arange(seq.n_frames), seq.counts)
    a = np.full((seq.n_frames, n_slots), -1, dtype=np.int64)
    has = np.flatnonzero(labels >= 0)
    a[frame_of[has], labels[has]] = has
    return a


def _labels_of(assigned: np.ndarray, n_points: int) -> np.ndarray:
    labels = np.full(n_points, -1, dtype=np.int64)
    f, s = np.nonzero(assigned >= 0)
    labels[assigned[f, s]] = s
    return labels


def scaled_template(template: Template, units: str) -> Template:
    """The template in other length units (link ranges, absolute tolerance, reference)."""
    if template.units == units:
        return template
    k = unit_scale(units) / unit_scale(template.units)
    out = copy.deepcopy(template)
    for link in out.links:
        link.min, link.max = link.min * k, link.max * k
        if link.tolerance is not None and out.tolerance_mode == ABSOLUTE:
            link.tolerance *= k
    if out.tolerance_mode == ABSOLUTE:
        out.tolerance *= k
    if out.reference is not None:
        out.reference = out.reference * k
    if out.posture is not None:
        out.posture = out.posture * k
    out.units = units
    return out


def check_links(
    assigned: np.ndarray, points: np.ndarray, link: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, int]:
    """Unlabel, frame by frame, the markers in most out-of-range links until none is left.

    Returns the repaired copy of ``assigned`` (F, T) and the number of labels dropped.
    """
    out = np.array(assigned, copy=True)
    F, T = out.shape
    dropped = 0
    for _ in range(T):
        a, b = out[:, link[:, 0]], out[:, link[:, 1]]
        both = (a >= 0) & (b >= 0)
        d = np.full(both.shape, np.nan)
        d[both] = np.linalg.norm(points[a[both]] - points[b[both]], axis=1)
        bad = both & ((d < lo) | (d > hi))
        rows = np.flatnonzero(bad.any(axis=1))
        if rows.size == 0:
            break
        count = np.zeros((rows.size, T))
        r, k = np.nonzero(bad[rows])
        np.add.at(count, (r, link[k, 0]), 1)
        np.add.at(count, (r, link[k, 1]), 1)
        out[rows, count.argmax(axis=1)] = -1
        dropped += rows.size
    return out, dropped


def drop_short_runs(assigned: np.ndarray, min_run: int) -> tuple[np.ndarray, int]:
    """Unlabel runs of consecutive labeled frames shorter than ``min_run`` (per slot).

    Returns the copy of ``assigned`` (F, T) and the number of labels dropped.
    """
    out = np.array(assigned, copy=True)
    has = out >= 0
    pad = np.zeros((1, has.shape[1]), dtype=bool)
    edges = np.diff(np.concatenate([pad, has, pad]).astype(np.int8), axis=0)
    starts = np.argwhere(edges == 1)  # (frame, slot), in slot-major order below
    stops = np.argwhere(edges == -1)
    starts = starts[np.lexsort((starts[:, 0], starts[:, 1]))]
    stops = stops[np.lexsort((stops[:, 0], stops[:, 1]))]
    short = (stops[:, 0] - starts[:, 0]) < min_run
    dropped = 0
    for (f0, s), (f1, _) in zip(starts[short], stops[short], strict=True):
        out[f0:f1, s] = -1
        dropped += f1 - f0
    return out, int(dropped)


def carry_relabel(assigned: np.ndarray, frame: int, moves: Sequence[tuple[int, int, int]]) -> None:
    """Carry a relabeling found at ``frame`` back, in place: the points tracked as slot
    ``a`` from frame ``first`` on are slot ``b``, for each ``(a, b, first)`` of
    ``moves``."""
    first = min((m[2] for m in moves), default=frame)
    rows = slice(max(first, 0), frame)
    old = assigned[rows].copy()
    new = old.copy()
    filled = np.zeros(old.shape, dtype=bool)
    for a, b, f in moves:
        k = max(f - first, 0)
        new[k:, b] = old[k:, a]
        filled[k:, b] = True
    for a, _, f in moves:  # a source keeps no point unless another move gave it one
        k = max(f - first, 0)
        new[k:, a] = np.where(filled[k:, a], new[k:, a], -1)
    assigned[rows] = new


def drop_released(assigned: np.ndarray, released) -> np.ndarray:
    """Unlabel, in ``assigned`` (F, T), what tracks that the labeler gave up for a fresh
    identification labeled since they started: ``released`` lists (frame, slots, start
    frames) (:attr:`Labeler.released`)."""
    out = assigned.copy()
    for frame, slots, starts in released:
        for s, start in zip(slots, starts, strict=True):
            out[start:frame, s] = -1
    return out


def drop_unconfirmed(assigned: np.ndarray, confirmed: np.ndarray) -> tuple[np.ndarray, int]:
    """Unlabel each slot before the run of labeled frames through its ``confirmed`` frame
    (T,) (no change where that is -1 or the slot is unlabeled there).

    Returns the copy of ``assigned`` (F, T) and the number of labels dropped.
    """
    out = np.array(assigned, copy=True)
    dropped = 0
    for s in np.flatnonzero(confirmed >= 0):
        f = int(confirmed[s])
        if f >= len(out) or out[f, s] < 0:
            continue
        gaps = np.flatnonzero(out[:f, s] < 0)
        if gaps.size:
            dropped += int(np.count_nonzero(out[: gaps[-1], s] >= 0))
            out[: gaps[-1], s] = -1
    return out, dropped


def _as_sequence(
    data: Trial | PointCloudSequence, templates: Sequence[Template] = ()
) -> tuple[PointCloudSequence, bool]:
    """The points to label, and whether their channels are trajectory fragments.

    A trial's model outputs (a C3D's POINT:ANGLES, FORCES, MOMENTS, POWERS, SCALARS,
    and the segment and joint-centre points models write, by name) are no marker: they
    are held out of the points (a processed Plug-in Gait static trial holds 102 of them
    beside its 35 markers; angles in degrees and moments in N mm land anywhere) unless a
    template names them, and :meth:`LabelResult.to_trial` writes them back as they were.
    """
    if isinstance(data, PointCloudSequence):
        return data, False
    if not isinstance(data, Trial):
        raise MocapkitError(
            f"cannot label a {type(data).__name__}; give a Trial or a PointCloudSequence"
        )
    held = computed_columns(data, keep=(m for t in templates for m in t.marker_names))
    seq = PointCloudSequence.from_trial(data, held)
    seq.source["path"] = data.source.get("path")
    return seq, data.source.get("format") != "pointcloud"


def label(
    data: Trial | PointCloudSequence,
    templates: Sequence[Template],
    instances: int | Sequence[int] = 1,
    *,
    backward: bool = True,
    repair: bool = True,
    fragments: bool | None = None,
    progress: bool = False,
    learn_reference: bool = True,
    adapt: bool | None = None,
    calibrate: bool | None = None,
    relearn: bool = True,
    **options,
) -> LabelResult:
    """Label a whole trial.

    Parameters
    ----------
    data : Trial or PointCloudSequence
        Unlabeled (or labeled) trajectories, or raw points per frame. The channels of a
        trial read from C3D/TRC are trajectory fragments of the capture software; their
        continuity is used (``fragments``).
    templates : list of Template
        Converted to the data's units when theirs differ.
    instances : int or list of int
        Copies of each template.
    backward : bool
        Run a second, backward pass that carries labels to frames before a marker or
        subject was first identified.
    repair : bool
        Undo label swaps (seen in the motion, or in the trial's own link lengths:
        :func:`~mocapkit.track._shape.repair_by_shape`) and single-frame excursions, and
        carry relabelings by the labeler's periodic identification checks back to where
        the tracks took their points. With ``backward``, labels from before a check first
        confirmed a marker that are not continuous with the confirmed run are given
        back to the backward pass.
    fragments : bool, optional
        Label whole input fragments by majority (default: when the input is a trial read
        from C3D/TRC).
    progress : bool
        Show a progress bar on stderr.
    learn_reference : bool
        Give rigid templates without a reference pose (:func:`~mocapkit.track.is_rigid`,
        e.g. a seed link table) one learned from the first frames
        (:func:`mocapkit.identify.estimate_reference`), so that identification and
        tracking use all their pairwise distances; a marker with a single link is then
        found too. The learned templates are in ``result.templates`` and
        ``result.stats["reference_learned"]`` (name -> frames used); a :class:`Labeler`
        given them labels as the forward pass did.
    adapt : bool, optional
        Calibrate templates with rigid groups that were learned on another subject
        (:func:`mocapkit.track.adapt_template`: plates found alone, links between them
        taken loosely, link ranges re-learned from those frames; markers it rarely finds
        are left out). ``None``: only the templates that find no instance in a few probe
        frames. ``result.stats["adapted"]`` says which.
    calibrate : bool, optional
        Label by the template's reference pose, calibrating the subject's geometry pass
        after pass (:func:`~mocapkit.track._transfer.label_by_reference`): for a template
        from elsewhere (a static trial, a system file, another part of the capture,
        another subject), whose link ranges describe other poses. ``None``: when
        labeling with the template's own ranges labels less than half of its
        marker-frames (one template, one subject, with a reference pose): label,
        calibrate, relabel. The pose it starts from is a motion template's typical
        posture, a skeleton's default pose (a ``.vsk``'s) put into the one the subject
        holds in the trial, and another subject's scaled to this one's size.
        ``result.stats["calibrated"]`` says when it was used (``"reposed"``,
        ``"subject_scale"``).
    relearn : bool
        Label, learn, relabel: where the link ranges this labeling measured exceed the
        template's, label again with the wider ranges and merge the two
        (:mod:`~mocapkit.track._relearn`; ``result.stats["relearned"]``); then, for one
        subject, and after calibration, label again with the template learned from the
        labels and merge (``result.stats["relabeled"]``). A template learned on the
        trial's own frames is used once.
    **options
        Passed to :class:`Labeler` (``model``, ``acceleration``, ``gate``, ``max_coast``,
        ``identify_options``...).

    Returns
    -------
    LabelResult
    """
    seq, fragmented = _as_sequence(data, templates)
    if seq.n_frames == 0 or len(seq.points) == 0:
        raise MocapkitError("nothing to label: the trial holds no points")
    templates = [scaled_template(t, seq.units) for t in templates]
    for t in templates:
        if not t.links and not has_reference(t):
            raise MocapkitError(
                f"template {t.name!r} has neither links nor a reference "
                "pose: labeling needs its geometry (build one from a "
                "labeled or static trial: mocapkit template build TRIAL "
                "--links FILE)",
                seq.source.get("path"),
            )
    templates, tight = tightened(seq, templates)
    fragments = fragmented if fragments is None else fragments
    counts = [instances] * len(templates) if isinstance(instances, int) else list(instances)
    if calibrate is None and can_calibrate(templates, counts):
        # label as the template says; a template from elsewhere labels little (and one
        # whose ranges identify no probe frame at all is not worth trying): calibrate
        calibrate = True if fit_share(seq, templates[0]) == 0 else None

    def run(tpls, adapt=adapt) -> LabelResult:
        return _label_with_ranges(
            seq,
            tpls,
            instances,
            backward=backward,
            repair=repair,
            fragments=fragments,
            progress=progress,
            options=options,
            learn_reference=learn_reference,
            adapt=adapt,
        )

    if calibrate is None and can_calibrate(templates, counts):
        first = run(templates)
        if labeled_share(first) >= KEEP_SHARE:
            return _tight_noted(_relearned(run, first, counts) if relearn else first, tight)
        calibrate = True
    if calibrate:
        if not can_calibrate(templates, counts):
            raise MocapkitError(
                "calibration labels one subject with one template that has a reference pose",
                seq.source.get("path"),
            )
        return _tight_noted(_calibrated(run, seq, templates[0], fragments, relearn), tight)
    first = run(templates)
    return _tight_noted(_relearned(run, first, counts) if relearn else first, tight)


def _calibrated(
    run, seq: PointCloudSequence, template: Template, fragments: bool, relearn: bool
) -> LabelResult:
    """Label, calibrate, relabel from the reference pose
    (:func:`~mocapkit.track._transfer.label_by_reference`): a motion's typical posture
    as the reference where the trial fits it better, a skeleton's default pose put into
    the subject's, another subject's template at this subject's size; then relabeled by
    the learned template (:func:`_relabeled`) and checked against the reference
    (:func:`_reference_checked`)."""
    template, posture = from_posture(seq, template)
    template, posed = reposed(seq, template)
    template, size = scaled_to_subject(seq, template)
    lab_fixed = posed.get("found")  # of a reference from this trial, those found
    first = label_by_reference(seq, template, fragments=fragments, lab_fixed=lab_fixed)
    first.stats["calibrated"].update(subject_scale=size, posture=posture)
    if posed:
        first.stats["calibrated"]["reposed"] = {
            "frame": posed["frame"],
            "found": [template.marker_names[m] for m in np.flatnonzero(lab_fixed)],
        }
    out = _relabeled(run, first) if relearn else first
    # markers only the relabeling found: nothing but its loosened links says so
    doubtful = ~learnable(first.assigned >= 0)
    return _reference_checked(out, template, doubtful, lab_fixed)


def _reference_checked(
    result: LabelResult,
    template: Template,
    doubtful: np.ndarray | None = None,
    lab_fixed: np.ndarray | None = None,
) -> LabelResult:
    """``result`` with the labels its reference pose says are on the wrong point moved
    (:func:`~mocapkit.track._transfer.reference_checked`: the relabeling can find a
    marker the first labeling left out, or label a lab-fixed one on the subject);
    ``stats["reference_checked"]`` says what moved."""
    if template.reference is None:
        return result
    seq = result.sequence
    assigned, checks = reference_checked(result.assigned, seq, template, doubtful, lab_fixed)
    result.stats["reference_checked"] = checks
    if checks["shifted_moved"] or checks["doubtful_dropped"] or checks["fixed_in_lab"]:
        result = dataclasses.replace(result, labels=_labels_of(assigned, len(seq.points)))
    return result


def _tight_noted(result: LabelResult, tight: dict[str, float]) -> LabelResult:
    """``result`` with ``stats["tightened"]``: the templates labeled with the tight
    stretch first (:func:`~mocapkit.track._transfer.tightened`), and their own."""
    result.stats["tightened"] = tight
    return result


def _relearned(run, first: LabelResult, counts: list[int]) -> LabelResult:
    """Label again with the link ranges ``first`` measured, where they exceed the
    template's, and merge the two labelings (:mod:`~mocapkit.track._relearn`); one
    subject's merged labeling is then labeled again with the template learned from it
    (:func:`_relabeled`: links and rigid groups of this motion, not only wider ranges;
    bench_label_transfer (c) shuffle, mean of 10 captures: 94.3 -> 96.1 % right,
    0.25 -> 0.30 % wrong)."""
    mm = unit_scale(first.sequence.units) / 1000.0
    wide, n_widened, n_measured = widened(
        first.templates, counts, first.instances, first.positions, mm=mm
    )
    info = {"links_widened": n_widened, "links": n_measured}
    if n_widened == 0 or n_widened < RELEARN_SHARE * n_measured:
        first.stats["relearned"] = info
        return first
    second = run(wide, adapt=False)
    out = _merged(first, second, first.assigned, second.assigned, info, "relearned")
    if out is first:
        return first
    out.templates = second.templates  # the ranges that labeled it
    return _relabeled(run, out) if counts == [1] else out


def _relabeled(run, first: LabelResult) -> LabelResult:
    """Label one subject again with the template learned from ``first``'s labels (its
    template's links and groups are of another pose, part of the capture or body), and
    merge the two labelings."""
    seq = first.sequence
    template = first.templates[0]
    mine = first.assigned
    # a labeling of less than half the marker-frames (another subject's template) holds
    # too many wrong labels to learn from: its template spreads them (CMU subjects on
    # bench_label_transfer (d): 34-52 % right but 1.8-2.5 -> 4.3-4.5 % wrong)
    share = float((mine >= 0).mean()) if mine.size else 0.0  # labeled_share(first)
    learned = (
        None
        if share < KEEP_SHARE
        else learned_template(template, first.positions, seq.rate, seq.units)
    )
    if learned is None:
        first.stats["relabeled"] = {"learned_markers": 0, "first_share": share}
        return first
    second = run([learned], adapt=False)
    # second's slots are the learned template's markers: first's, less those unlearned
    theirs = np.full_like(mine, -1)
    theirs[:, [template.index(m) for m in learned.marker_names]] = second.assigned
    info = {"learned_markers": learned.n_markers}
    return _merged(first, second, mine, theirs, info, "relabeled")


def _merged(
    first: LabelResult,
    second: LabelResult,
    first_assigned: np.ndarray,
    second_assigned: np.ndarray,
    info: dict,
    key: str,
) -> LabelResult:
    """``first`` with its labels merged with ``second``'s (both (F, T) in ``first``'s
    slots), or ``first`` as it is when their conflicts take away more labels than the
    second adds: a second labeling that disagrees that much is no better evidence (on the
    seed's identical boards at 30 Hz it exchanged two of them for the whole trial)."""
    seq = first.sequence
    merged, conflicts = merge_assigned(first_assigned, second_assigned)
    n_first, n_merged = int((first.labels >= 0).sum()), int((merged >= 0).sum())
    info = {
        **info,
        "conflicts": conflicts,
        "first_labeled": n_first,
        "second_labeled": int((second.labels >= 0).sum()),
        "merged_labeled": n_merged,
        "kept": "merged" if n_merged > n_first else "first",
    }
    out = (
        first
        if n_merged <= n_first
        else dataclasses.replace(
            first,
            labels=_labels_of(merged, len(seq.points)),
            seconds=first.seconds + second.seconds,
            stats=dict(first.stats),
        )
    )
    out.stats[key] = info
    return out


def _label_with_ranges(
    seq: PointCloudSequence,
    templates: list[Template],
    instances,
    *,
    backward: bool,
    repair: bool,
    fragments: bool,
    progress: bool,
    learn_reference: bool,
    adapt: bool | None,
    options: dict,
) -> LabelResult:
    """:func:`label` by the templates' link ranges: forward pass, repairs, backward pass,
    fragment votes and the final link check."""
    t0 = time.perf_counter()
    learned: dict[str, int] = {}
    adapted: dict[str, dict] = {}
    if adapt is not False:
        templates, adapted = adapt_templates(seq, templates, force=bool(adapt))
    if learn_reference:
        templates, learned = learn_references(seq, templates)
    fwd = Labeler(templates, instances, rate=seq.rate, units=seq.units, **options)
    labels = np.full(len(seq.points), -1, dtype=np.int64)
    flags: list[list[str]] = []
    off = seq.offsets
    for f in _frames(range(seq.n_frames), progress, "forward"):
        labels[off[f] : off[f + 1]] = fwd.push(seq.frame(f))
        flags.append(sorted(fwd.flags))
    stats = dict(fwd.stats)
    if learned:
        stats["reference_learned"] = learned
    if adapted:
        stats["adapted"] = adapted
    T = fwd.n_slots
    if repair and fwd.exchanges:
        # a relabeling by the checks was wrong from where each track took its point (not
        # before the last check that agreed with it)
        assigned = _assigned(labels, seq, T)
        for f, moves, _ in fwd.exchanges:
            carry_relabel(assigned, f, moves)
        labels = _labels_of(assigned, len(seq.points))
    if fwd.released:
        labels = _labels_of(
            drop_released(_assigned(labels, seq, T), fwd.released), len(seq.points)
        )
    groups = [i.slots for i in fwd.instances]
    metre = unit_scale(seq.units)
    swap_jump = max(SWAP_ACCELERATION / seq.rate**2, 0.01) * metre
    swaps: list[Swap] = []
    if backward and repair:
        # undo exchanges first: the backward pass keeps the forward labels as given, and
        # an exchanged pair would reject the labels it carries back next to them
        assigned, swaps = repair_swaps(
            _assigned(labels, seq, T), seq.points, groups, jump=swap_jump
        )
        labels = _labels_of(assigned, len(seq.points))
    if backward:
        # Labels that no track carried for long (a wrong early identification, a ghost
        # taken for a frame) are dropped; the backward pass gives the frames back to the
        # long tracks they belong to.
        min_run = max(3, round(0.03 * seq.rate))
        assigned, stats["short_runs_dropped"] = drop_short_runs(_assigned(labels, seq, T), min_run)
        # before a check first agreed with a marker, its labels rest on one frame's
        # identification; those not continuous with the confirmed run are given back
        assigned, stats["unconfirmed_dropped"] = drop_unconfirmed(assigned, fwd.first_agreed)
        labels = _labels_of(assigned, len(seq.points))
        back = Labeler(
            templates, instances, rate=seq.rate, units=seq.units, **{**options, "identify": False}
        )
        for f in _frames(range(seq.n_frames - 1, -1, -1), progress, "backward"):
            rows = slice(off[f], off[f + 1])
            labels[rows] = back.push(seq.frame(f), known=labels[rows])
        stats["backward_reacquired"] = back.stats["reacquired"]
    assigned = _assigned(labels, seq, T)
    spikes = splits = 0
    # a move this far off its constant-velocity path is suspect (40 g, or 10 mm)
    if repair:
        assigned, late = repair_swaps(assigned, seq.points, groups, jump=swap_jump)
        swaps += late
        jump = max(SPIKE_ACCELERATION / seq.rate**2, 0.01) * metre
        assigned, spikes = drop_spikes(assigned, seq.points, jump=jump)
        assigned, stats["shape_exchanged"] = repair_by_shape(
            assigned,
            seq.points,
            fwd.link,
            floor=SHAPE_FLOOR * metre / 1000.0,
            reference=_slot_reference(fwd),
        )
    labels = _labels_of(assigned, len(seq.points))
    if fragments and "channel" in seq.source:
        frame_of = np.repeat(np.arange(seq.n_frames), seq.counts)
        frag = fragment_ids(seq.source["channel"], frame_of)
        labels, splits = vote_fragments(labels, frag, frame_of)
        assigned = _assigned(labels, seq, T)
    if repair and len(fwd.instances) == 1:  # one body: its reference pose has a handedness
        assigned, stats["mirror_exchanged"] = repair_mirrored_groups(
            assigned, seq.points, _slot_reference(fwd), mm=metre / 1000.0
        )
    assigned, stats["final_link_drops"] = check_links(
        assigned, seq.points, fwd.link, fwd.link_lo, fwd.link_hi
    )
    labels = _labels_of(assigned, len(seq.points))
    seconds = time.perf_counter() - t0
    left_out = []  # "Name:" prefixed as the slots of each instance are
    for inst, prefix in zip(fwd.instances, instance_names(templates, fwd.counts), strict=True):
        for m in templates[inst.template].extra.get("adapted", {}).get("left_out", []):
            left_out.append(f"{prefix}:{m}" if prefix else m)
    return LabelResult(
        names=fwd.names,
        instances=groups,
        sequence=seq,
        labels=labels,
        flags=flags,
        swaps=swaps,
        spikes=spikes,
        splits=splits,
        seconds=seconds,
        stats=stats,
        templates=templates,
        left_out=left_out,
    )


def _slot_reference(labeler: Labeler) -> np.ndarray:
    """(T, 3) reference pose of every slot, NaN where its template has none."""
    ref = np.full((labeler.n_slots, 3), np.nan)
    for inst in labeler.instances:
        tpl = labeler.templates[inst.template]
        if tpl.reference is not None:
            ref[inst.slots] = np.asarray(tpl.reference, dtype=np.float64)
    return ref


def _frames(frames, progress: bool, desc: str):
    if not progress:
        return frames
    from tqdm import tqdm

    return tqdm(frames, desc=desc, unit="frame", disable=None, leave=False)
