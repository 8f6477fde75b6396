"""Label, learn this trial's link ranges from the labels, relabel.

A template's link ranges come from other frames (the first part of a capture, another
session): poses they never saw stretch some links a few millimetres past them. Tracking
lets a tracked link stretch by a slack (:class:`~mocapkit.track.Labeler`'s
``link_slack``) but identification and re-acquisition do not, so markers are lost where
the trial leaves the template's poses. The first labeling measures every link over the
whole trial; ranges widened to what it measured label the trial again, and the two
labelings are merged: a label both give, or one gives where the other has none, is kept;
where they disagree the point is left unlabeled (on protocol (c) of
``bench_label_transfer``, the second labeling alone mirrored the pelvis of a CMU subject
in frames the first had right).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from mocapkit.template import build_template
from mocapkit.template.model import Link, Template
from mocapkit.trial import Trial
from mocapkit.units import mm_per_unit

# links whose learned range exceeds the template's by less than this (mm) are not worth a
# second labeling
WIDEN_MM = 1.0
# the learned range: these quantiles of the measured lengths (a few wrong labels in the
# first labeling stretch the extremes)
QUANTILES = (0.002, 0.998)
MIN_SAMPLES = 20  # frames with both ends labeled needed to learn a link's range
# relabel when at least this share of the links measured were widened: a template learned
# on the trial's own frames has 0-6 % (tracking lets links stretch by its slack), one
# from the first 30 % of the capture 40-86 % (bench_label_transfer protocol c)
RELEARN_SHARE = 0.1
# tolerance (mm) of a template learned from a labeling, here and for the one saved from a
# labeled output (``label --save-template``): the labeled frames hold most of the poses
LEARNED_STRETCH_MM = 3.0
MIN_LABELED = 0.2  # share of a marker's frames a labeling must hold to learn from it
# A marker the labeling never found joins the learned template by the template's links to
# its nearest learned markers (within this factor of the nearest one's distance), loosened
# by JOINT_MM + JOINT_REL of their length (the link may cross a joint: PiG's heel to the
# ankle marker), and by its links within its rigid group. Looser (8 mm + 10 %) found as
# many markers on bench_label_transfer (a) with more wrong labels (PiG Hole fragments
# 1.7 -> 3.4 %)
NEAR_FACTOR = 1.5
JOINT_MM, JOINT_REL = 4.0, 0.05


def link_samples(positions: np.ndarray, slots: np.ndarray, template: Template) -> list:
    """Lengths of each of ``template``'s links in one instance's labeled positions:
    ``positions`` (F, T, 3), NaN where unlabeled, ``slots`` (M,) the instance's. A list
    of (K_l,) arrays, one per link."""
    out = []
    for link in template.links:
        a, b = slots[template.index(link.a)], slots[template.index(link.b)]
        d = np.linalg.norm(positions[:, a] - positions[:, b], axis=1)
        out.append(d[np.isfinite(d)])
    return out


def widened(
    templates: Sequence[Template],
    counts: Sequence[int],
    instances: Sequence[np.ndarray],
    positions: np.ndarray,
    mm: float = 1.0,
) -> tuple[list[Template], int, int]:
    """Templates whose link ranges also cover what a labeling measured.

    Parameters
    ----------
    templates : list of Template
    counts : list of int
        Instances of each template; ``instances`` (list of (M,) int arrays) are the slots
        of each instance, the copies of one template in turn (as
        :attr:`~mocapkit.track.LabelResult.instances`).
    positions : (F, T, 3) ndarray
        Labeled position of every slot, NaN where unlabeled.
    mm : float
        Millimetres in the data's units (``WIDEN_MM`` is in mm).

    Returns
    -------
    templates : list of Template
    n_widened : int
        Links widened by more than :data:`WIDEN_MM`.
    n_measured : int
        Links measured in enough frames (:data:`MIN_SAMPLES`) to learn from.
    """
    out, n_widened, n_measured, k = [], 0, 0, 0
    for tpl, n in zip(templates, counts, strict=True):
        samples = [link_samples(positions, instances[k + i], tpl) for i in range(n)]
        k += n
        links = []
        for j, link in enumerate(tpl.links):
            d = np.concatenate([s[j] for s in samples])
            if d.size < MIN_SAMPLES:
                links.append(link)
                continue
            n_measured += 1
            lo, hi = np.quantile(d, QUANTILES)
            new_min, new_max = min(link.min, float(lo)), max(link.max, float(hi))
            if link.min - new_min > WIDEN_MM * mm or new_max - link.max > WIDEN_MM * mm:
                n_widened += 1
            links.append(dataclasses.replace(link, min=new_min, max=new_max))
        out.append(dataclasses.replace(tpl, links=links))
    return out, n_widened, n_measured


def merge_assigned(first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, int]:
    """Merge two labelings, (F, T) point of each slot (-1 for none): a slot keeps the
    point both give it or the one either gives alone; a slot they give different points,
    and a point given to two slots, are left unlabeled. Returns the merge and the number
    of conflicts."""
    out = np.where(first < 0, second, first)
    clash = (first >= 0) & (second >= 0) & (first != second)
    out[clash] = -1
    # a point one labeling gave slot s and the other slot s' (each leaving the other
    # slot empty) is now held twice in its frame
    frames, slots = np.nonzero(out >= 0)
    key = frames.astype(np.int64) * (int(out.max(initial=0)) + 1) + out[frames, slots]
    _, inverse, n = np.unique(key, return_inverse=True, return_counts=True)
    twice = n[inverse] > 1
    out[frames[twice], slots[twice]] = -1
    return out, int(clash.sum() + twice.sum())


def learnable(labeled: np.ndarray) -> np.ndarray:
    """(M,) bool: the markers a labeling (F, M: True where labeled) holds in enough
    frames (:data:`MIN_LABELED`) for :func:`learned_template` to learn them; the others
    join the learned template by the old template's links only."""
    return labeled.mean(axis=0) >= MIN_LABELED


def learned_template(
    template: Template, positions: np.ndarray, rate: float, units: str
) -> Template | None:
    """A template learned afresh from one subject's labeled positions (its links, ranges,
    rigid groups and reference pose of this motion), with ``template``'s marker order.

    A template from a static trial or another subject holds links and rigid groups of
    another pose or body (a static trial's whole body is rigid): widening its ranges is
    not enough, the labeling's own frames are a better template for the trial.

    Parameters
    ----------
    template : Template
    positions : (F, M, 3) ndarray
        Labeled position of each of ``template``'s markers, NaN where unlabeled.
    rate : float
    units : str

    Returns
    -------
    Template or None
        None when fewer than half the markers (or 3) were labeled in a fifth of the
        frames (:data:`MIN_LABELED`).
    """
    seen = learnable(np.isfinite(positions).all(axis=2))
    if seen.sum() < max(3, 0.5 * template.n_markers):
        return None
    keep = [m for m, s in zip(template.marker_names, seen, strict=True) if s]
    trial = Trial(positions[:, seen], keep, rate=rate, units=units)
    learned = build_template(trial, stretch=LEARNED_STRETCH_MM)[0]
    return _with_unlearned(dataclasses.replace(learned, name=template.name), template)


def _with_unlearned(learned: Template, template: Template) -> Template:
    """``learned`` with ``template``'s markers it lacks, tied by ``template``'s links
    (see :data:`NEAR_FACTOR`); a marker with no such link is left out."""
    have = set(learned.marker_names)
    missing = [m for m in template.marker_names if m not in have]
    if not missing or template.reference is None:
        return learned
    links: dict[frozenset, Link] = {}  # one per pair: a link within a group comes twice
    added = []
    for m in missing:
        own = _unlearned_links(m, template, have, set(missing))
        links.update((ln.pair, ln) for ln in own)
        added += [m] if own else []
    if not added:
        return learned
    order = [m for m in template.marker_names if m in have or m in added]
    markers = {mk.name: mk for mk in template.markers if mk.name in added}
    markers.update({mk.name: mk for mk in learned.markers})
    rows = [i for i, m in enumerate(order) if m in have]
    taken = [learned.index(order[i]) for i in rows]

    def pose(learned_pose):  # the learned pose; none for the added markers
        if learned_pose is None:
            return None
        out = np.full((len(order), 3), np.nan)
        out[rows] = learned_pose[taken]
        return out

    return dataclasses.replace(
        learned,
        markers=[markers[m] for m in order],
        links=learned.links + [ln for ln in links.values() if set(ln.pair) <= set(order)],
        reference=pose(learned.reference),
        posture=pose(learned.posture),
    )


def _unlearned_links(marker: str, template: Template, have: set, missing: set) -> list[Link]:
    """``template``'s links of ``marker`` (one the labeling never found) worth keeping:
    to the learned markers nearest it in the reference pose (within :data:`NEAR_FACTOR` of
    the nearest), loosened by ``JOINT_MM + JOINT_REL`` of their length, and, as they are,
    to the other unlearned markers of its rigid group. None without a learned one."""
    ref = template.reference
    here = ref[template.index(marker)]
    group = next((set(g) for g in template.rigid_groups if marker in g), set())
    to_learned, in_group = [], []
    for link in template.links:
        if marker not in link.pair:
            continue
        other = link.b if link.a == marker else link.a
        d = float(np.linalg.norm(here - ref[template.index(other)]))
        if other in have and np.isfinite(d):
            to_learned.append((d, link))
        elif other in missing and other in group:
            in_group.append(link)
    if not to_learned:
        return []
    nearest = min(d for d, _ in to_learned)
    per_mm = 1.0 / mm_per_unit(template.units)
    kept = []
    for d, link in to_learned:
        if d <= NEAR_FACTOR * nearest:
            slack = JOINT_MM * per_mm + JOINT_REL * link.max
            kept.append(dataclasses.replace(link, min=link.min - slack, max=link.max + slack))
    return kept + in_group
