"""Labeling from a reference pose: register the marker set in frames spread over the trial,
keep the markers that kept their distances to their neighbours, then track the set forward
and backward, finding each lost marker again by its distances to its partners.

This is the labeler for templates from elsewhere (a static trial, a system's template
file, another part of the capture, another subject): nothing in it hinges on the
template's link ranges, which describe another body or other poses. It needs a reference
pose (a static trial's frame, a ``.mars`` ModelPose, a ``.vsk``'s marker positions) and
continuity in time.

A marker's *partners* are the markers that locate it: in the first pass its nearest
markers in the reference pose, each distance as the reference has it (a partner on the
same segment keeps it in every pose, one across a joint does not, so two of them must
agree); in the next passes the markers whose distance to it varied least over the frames
the pass before labeled, each with the range it spanned there (label, calibrate,
relabel).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from mocapkit._geometry import pairwise_distances, rigid_fits
from mocapkit.track._adapt import sample_frames
from mocapkit.track._clusters import (
    Clusters,
    clusters_from_reference,
    find_lost_clusters,
    rigid_in,
)
from mocapkit.track._disputed import settled
from mocapkit.track._register import assign_nearest, consistent, headings, register, up_axis
from mocapkit.trial import PointCloudSequence

PARTNERS = 6  # markers whose distances locate a lost one (a segment has 3-6)
TRACK_GATE = 0.25  # of the marker spacing: farthest a tracked marker lands from prediction
REGISTER_GATE = 0.45  # of the spacing, for a registration's assignment
START_FRAMES = 60  # frames registered, spread over the trial
# a distance to a partner agrees within this (reference pose: another pose, so looser)
REF_MM, REF_REL = 8.0, 0.05
JOINT_MM, JOINT_REL = 8.0, 0.05  # a partner across a joint: only an anatomical bound
LEARNED_MM, LEARNED_REL = 4.0, 0.02
LEARNED_PERCENTILE = 1.0  # a learned range drops this share of samples at each end
MIN_SAMPLES = 20  # frames a pair must be seen together in to learn its range
STEP_MM = 6.0  # a distance to a partner changes by no more in one frame
SLACK_MM, SLACK_REL = 8.0, 0.05  # a labeled marker may exceed a range by this
RIGID_WIDTH_MM = 18.0  # a learned range this narrow (tolerance included) is one body
RECENT = 10  # frames: a marker lost this recently is found by prediction only
DISAGREE = 0.5  # two starts sharing less of their labels: one of them went astray


@dataclass
class PoseOptions:
    """How :func:`label_by_pose` labels.

    Attributes
    ----------
    partners : int
        Markers whose distances locate a lost one.
    track_gate, register_gate : float
        Distances as multiples of the marker spacing (median distance from a reference
        marker to its nearest other one).
    start_frames : int
        Frames spread over the trial registered to start from.
    passes : int
        Labeling passes; each after the first takes partners and ranges from the last.
    starts : int
        Independent runs from registered frames a third of the trial apart; a label is
        kept where they all agree. When two of them agree on less than
        :data:`DISAGREE` of their labels, one more run is made from another frame and
        the two runs that agree most are kept (a registration can be turned about,
        taking the left leg for the right, and still keep every distance: its run then
        stands alone).
    clusters : bool
        Find a segment whose markers are all lost by its shape
        (:mod:`mocapkit.track._clusters`).
    """

    partners: int = PARTNERS
    track_gate: float = TRACK_GATE
    register_gate: float = REGISTER_GATE
    start_frames: int = START_FRAMES
    passes: int = 2
    starts: int = 2
    clusters: bool = True


@dataclass
class Partners:
    """Each marker's partners and the distances it keeps to them.

    Attributes
    ----------
    index : (M, K) ndarray of int64
        Partner markers, -1 padded.
    lo, hi : (M, K) ndarray
        Accepted distance to each partner, tolerance included.
    """

    index: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    mm: float = 1.0  # data units per mm
    spread: np.ndarray | None = None  # (M, K) range width seen, tolerance not included

    @property
    def weight(self) -> np.ndarray:
        """(M, K) how rigidly each partner is tied: 1 / (spread seen + 1 mm)^2 (a fit's
        weights as inverse variances)."""
        if self.spread is None:
            return np.ones(self.index.shape)
        return 1.0 / (np.nan_to_num(self.spread, nan=np.inf) + self.mm) ** 2

    @classmethod
    def from_reference(
        cls, reference: np.ndarray, k: int, segments: list[list[int]] | None = None
    ) -> Partners:
        """The ``k`` nearest markers in the reference pose, at their reference distance.

        With ``segments`` (marker indices riding on one body), a marker's segment mates
        come first, at their reference distance; its other partners cross a joint and
        keep only an anatomical bound (:data:`JOINT_MM`, :data:`JOINT_REL`).
        """
        mm = _mm(reference)
        index = nearest_neighbours(reference, k)
        joint = np.zeros(index.shape, dtype=bool)
        if segments:
            index, joint = _segment_first(reference, index, segments, k)
        d = _partner_distances(reference[None], index)[0]
        tol = np.where(joint, JOINT_MM * mm + JOINT_REL * d, REF_MM * mm + REF_REL * d)
        return cls(index, d - tol, d + tol, mm, np.where(joint, JOINT_REL * d, 0.0))

    @classmethod
    def learned(cls, positions: np.ndarray, k: int, fallback: Partners, mm: float) -> Partners:
        """The ``k`` markers whose distance to each varied least over labeled frames
        (F, M, 3), with the range it spanned; ``fallback`` rows for markers seen in too
        few frames."""
        step = max(1, len(positions) // 3000)
        x = positions[::step]
        M = x.shape[1]
        index = np.full((M, k), -1, dtype=np.int64)
        lo = np.full((M, k), np.nan)
        hi = np.full((M, k), np.nan)
        spread_seen = np.full((M, k), np.nan)
        for i in range(M):
            d = np.linalg.norm(x - x[:, i : i + 1], axis=2)  # (F, M)
            seen = np.isfinite(d)
            n = seen.sum(axis=0)
            q = np.full((2, M), np.nan)
            enough = n >= MIN_SAMPLES
            enough[i] = False
            if enough.sum() < 2:
                continue
            q[:, enough] = np.nanpercentile(
                d[:, enough], [LEARNED_PERCENTILE, 100 - LEARNED_PERCENTILE], axis=0
            )
            # absolute spread: a far marker varies little relative to its distance, yet
            # says little of where this one is; ties go to the nearer partner
            spread = np.where(enough, (q[1] - q[0]) + 0.02 * q[1], np.inf)
            order = np.argsort(spread)[:k]
            order = order[np.isfinite(spread[order])]
            index[i, : order.size] = order
            tol = LEARNED_MM * mm + LEARNED_REL * q[1, order]
            lo[i, : order.size] = q[0, order] - tol
            hi[i, : order.size] = q[1, order] + tol
            spread_seen[i, : order.size] = q[1, order] - q[0, order]
        weak = (index >= 0).sum(axis=1) < 2
        index[weak], lo[weak], hi[weak] = (
            fallback.index[weak],
            fallback.lo[weak],
            fallback.hi[weak],
        )
        spread_seen[weak] = 0.0
        return cls(index, lo, hi, mm, spread_seen)


def _segment_first(
    reference: np.ndarray, nearest: np.ndarray, segments: list[list[int]], k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Partners (M, k) with each marker's segment mates first, then its nearest others,
    and (M, k) whether each partner is across a joint (not a mate)."""
    M = len(reference)
    mates: list[list[int]] = [[] for _ in range(M)]
    for seg in segments:
        for i in seg:
            mates[i] += [j for j in seg if j != i and j not in mates[i]]
    index = np.full((M, k), -1, dtype=np.int64)
    joint = np.zeros((M, k), dtype=bool)
    for i in range(M):
        if not mates[i]:
            index[i] = nearest[i]
            continue
        d = np.linalg.norm(reference[mates[i]] - reference[i], axis=1)
        own = [mates[i][j] for j in np.argsort(d)][:k]
        rest = [int(j) for j in nearest[i] if j >= 0 and j not in own][: k - len(own)]
        row = own + rest
        index[i, : len(row)] = row
        joint[i, len(own) : len(row)] = True
    return index, joint


def _mm(reference: np.ndarray) -> float:
    """Data units per mm, guessed from the pose's size (a body or a board: metres when
    its markers are within a few units of each other)."""
    ok = np.isfinite(reference).all(axis=1)
    extent = float(np.ptp(reference[ok], axis=0).max()) if ok.sum() > 1 else 1000.0
    return 0.001 if extent < 20.0 else 1.0


def _partner_distances(pose: np.ndarray, index: np.ndarray) -> np.ndarray:
    """(F, M, K) distance of each marker to each partner in poses (F, M, 3)."""
    nb = np.where(index >= 0, index, 0)
    d = np.linalg.norm(pose[:, nb] - pose[:, :, None], axis=3)
    d[:, index < 0] = np.nan
    return d


@dataclass
class PoseResult:
    """What :func:`label_by_pose` found.

    Attributes
    ----------
    labels : (N,) ndarray of int64
        Template marker of every point of the sequence, -1 where unlabeled.
    start : int
        Frame of the first registration.
    partners : Partners
        The partners of the last pass.
    stats : dict
    """

    labels: np.ndarray
    start: int
    partners: Partners
    stats: dict = field(default_factory=dict)


def marker_spacing(reference: np.ndarray) -> float:
    """Median distance from each marker of a pose (M, 3) to its nearest other marker."""
    ok = np.isfinite(reference).all(axis=1)
    ref = reference[ok]
    if len(ref) < 2:
        return 1.0
    d = pairwise_distances(ref)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def nearest_neighbours(reference: np.ndarray, k: int) -> np.ndarray:
    """(M, k) the k nearest markers of each in the pose (-1 where fewer are known)."""
    M = len(reference)
    d = pairwise_distances(reference)
    d[~np.isfinite(d)] = np.inf
    np.fill_diagonal(d, np.inf)
    k = min(k, max(M - 1, 0))
    order = np.argsort(d, axis=1)[:, :k]
    return np.where(np.isfinite(np.take_along_axis(d, order, axis=1)), order, -1)


class _Track:
    """The labeled pose and points of every frame of one pass."""

    def __init__(self, n_frames: int, n_markers: int):
        self.pos = np.full((n_frames, n_markers, 3), np.nan)
        self.point = np.full((n_frames, n_markers), -1, dtype=np.int64)
        self.last = np.full(n_markers, -1, dtype=np.int64)  # frame each was last seen in

    def set(self, f: int, idx: np.ndarray, points: np.ndarray) -> None:
        ok = idx >= 0
        self.point[f] = idx
        self.pos[f] = np.nan
        self.pos[f, ok] = points[idx[ok]]
        self.last[ok] = f

    def predicted(self, markers: np.ndarray, now: np.ndarray, partners: Partners) -> np.ndarray:
        """(B, 3) where ``markers`` are now, by the rigid motion of their partners since
        each was last seen (NaN where not seen yet or fewer than three partners)."""
        out = np.full((len(markers), 3), np.nan)
        seen = self.last[markers] >= 0
        if seen.any():
            then = self.pos[self.last[markers[seen]]]
            out[seen] = predict_from_partners(
                markers[seen], then, now, partners.index, partners.weight
            )
        return out


def predict_from_partners(
    markers: np.ndarray,
    then: np.ndarray,
    now: np.ndarray,
    index: np.ndarray,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """(B, 3) where each marker is now, by the rigid motion of its partners from
    ``then`` (B, M, 3: a pose in which that marker was seen) to ``now`` (M, 3); NaN where
    fewer than three partners are in both. ``weight`` (M, K) weighs each partner in the
    fit (the more rigidly tied, the more).

    The fit is :func:`mocapkit._geometry.rigid_fits` (weighted Kabsch, C++ where built)
    of the partners' offsets from the marker then onto their positions now.
    """
    nb = index[markers]
    nbc = np.where(nb >= 0, nb, 0)
    b = np.arange(len(markers))[:, None]
    src, dst = then[b, nbc], now[nbc]
    ok = (nb >= 0) & np.isfinite(src).all(axis=2) & np.isfinite(dst).all(axis=2)
    ok &= np.isfinite(then[np.arange(len(markers)), markers]).all(axis=1)[:, None]
    out = np.full((len(markers), 3), np.nan)
    sel = np.flatnonzero(ok.sum(axis=1) >= 3)
    if sel.size == 0:
        return out
    w = ok[sel].astype(np.float64)
    if weight is not None:
        w = w * weight[markers[sel]]
        # three rigid partners fix a pose: the loosely tied ones then only bend it
        firm = w >= 0.1 * w.max(axis=1, keepdims=True)
        w = np.where(firm.sum(axis=1, keepdims=True) >= 3, w * firm, w)
    w = w / w.sum(axis=1, keepdims=True)
    okc = ok[sel, :, None]
    # offsets p_s = x_s(then) - x_m(then): the marker sits at p = 0 of the fit
    offsets = np.where(okc, src[sel] - then[sel, markers[sel]][:, None], 0.0)
    out[sel], _ = rigid_fits(offsets, np.where(okc, dst[sel], 0.0), w)
    return out


def _tracked(
    p1: np.ndarray, p2: np.ndarray, points: np.ndarray, gate: float, partners: Partners
) -> np.ndarray:
    """(M,) point of each marker seen in the frame before (``p1``), one-to-one, within
    ``gate`` of its prediction: constant velocity where it was seen in the frame before
    that too (``p2``), else where its partners' rigid motion since ``p1`` carries it (a
    fast limb moves farther in a frame than its markers are apart: standing still is no
    prediction)."""
    M = len(p1)
    idx = np.full(M, -1, dtype=np.int64)
    seen = np.isfinite(p1).all(axis=1)
    moving = seen & np.isfinite(p2).all(axis=1)
    if not seen.any() or len(points) == 0:
        return idx
    fast = np.flatnonzero(moving)
    idx[fast] = assign_nearest(2.0 * p1[fast] - p2[fast], points, gate)  # x + v
    rest = np.flatnonzero(seen & ~moving)
    if rest.size:
        now = _pose_of(idx, points)
        pred = predict_from_partners(
            rest, np.broadcast_to(p1, (rest.size, M, 3)), now, partners.index, partners.weight
        )
        # no partner moved yet (the first frames): where it was
        pred = np.where(np.isfinite(pred).all(axis=1)[:, None], pred, p1[rest])
        free = np.ones(len(points), dtype=bool)
        free[idx[idx >= 0]] = False
        cand = np.flatnonzero(free)
        if cand.size:
            got = assign_nearest(pred, points[cand], gate)
            idx[rest[got >= 0]] = cand[got[got >= 0]]
    return idx


def _self_agreement(
    now: np.ndarray, partners: Partners, before: np.ndarray | None, step_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M,) partners agreeing with each labeled marker of ``now`` (M, 3), summed
    disagreement, and partners known. A partner agrees when the distance is in its range
    and, where both were labeled in the frame ``before`` (M, 3), changed by at most
    ``step_mm`` (plus 5 %) since: in one frame no joint moves a partner far, a permuted
    or swapped assignment does."""
    nb = np.where(partners.index >= 0, partners.index, 0)
    d = np.linalg.norm(now[nb] - now[:, None], axis=2)  # (M, K)
    known = (partners.index >= 0) & np.isfinite(d)
    off = np.where(known, np.maximum(partners.lo - d, 0.0) + np.maximum(d - partners.hi, 0.0), 0.0)
    # a labeled marker is given the benefit of the doubt: a range exceeded by a little
    # (a pose the ranges did not see) is no disagreement
    off = np.maximum(off - (SLACK_MM * partners.mm + SLACK_REL * d), 0.0)
    if before is not None:
        d0 = np.linalg.norm(before[nb] - before[:, None], axis=2)
        jump = np.abs(d - d0) - (step_mm + 0.05 * d0)
        off = off + np.where(known & np.isfinite(jump), np.maximum(jump, 0.0), 0.0)
    return (known & (off == 0)).sum(axis=1), off.sum(axis=1), known.sum(axis=1)


def _drop_disagreeing(
    idx: np.ndarray,
    points: np.ndarray,
    partners: Partners,
    before: np.ndarray | None = None,
    step_mm: float = 0.0,
) -> None:
    """Unlabel, in place, markers most of whose known partners disagree with them
    (a ghost or a neighbour's point taken), worst first, until none is left."""
    for _ in range(len(idx)):
        agree, off, known = _self_agreement(_pose_of(idx, points), partners, before, step_mm)
        bad = (idx >= 0) & (known >= 2) & (2 * agree < known)
        if not bad.any():
            return
        idx[np.flatnonzero(bad)[np.argmax(off[bad])]] = -1


def _pose_of(idx: np.ndarray, points: np.ndarray) -> np.ndarray:
    now = np.full((len(idx), 3), np.nan)
    now[idx >= 0] = points[idx[idx >= 0]]
    return now


def _adopt(idx: np.ndarray, hint: np.ndarray) -> None:
    """Take, in place, the proposed point of each lost marker where no marker has it."""
    take = (idx < 0) & (hint >= 0)
    taken = np.zeros(int(max(idx.max(), hint.max(), 0)) + 1, dtype=bool)
    taken[idx[idx >= 0]] = True
    take &= ~taken[np.maximum(hint, 0)]
    idx[take] = hint[take]


def _reacquire(
    idx: np.ndarray,
    points: np.ndarray,
    partners: Partners,
    hint: np.ndarray,
    track: _Track,
    reach: float,
    f: int,
) -> None:
    """Label, in place, lost markers by their distances to their labeled partners.

    Rounds of a one-to-one assignment of lost markers to free points that enough partners
    agree with (a hinted point first when it agrees), until a round finds none. A marker
    whose partners' rigid motion says where it is now must be within ``reach`` of that;
    markers without such a prediction are taken only when no predicted one is left, and
    only when they were not seen in the last few frames (a marker just lost is where its
    partners will say, once they are found).
    """
    for _ in range(len(idx)):
        lost = np.flatnonzero(idx < 0)
        free = np.ones(len(points), dtype=bool)
        free[idx[idx >= 0]] = False
        cand = np.flatnonzero(free)
        if lost.size == 0 or cand.size == 0:
            return
        now = _pose_of(idx, points)
        pred = track.predicted(lost, now, partners)
        has = np.isfinite(pred).all(axis=1)
        cost = _reacquire_cost(lost, cand, points, now, pred, has, partners, hint, reach)
        if not np.isfinite(cost).any():
            # blind ones last: markers not seen for a while (or never in this pass)
            recent = (track.last[lost] >= 0) & (np.abs(f - track.last[lost]) <= RECENT)
            blind = ~has & ~recent
            cost = _reacquire_cost(lost, cand, points, now, pred, blind, partners, hint, np.inf)
            if not np.isfinite(cost).any():
                return
        big = np.where(np.isfinite(cost), cost, 1e9)
        rows, cols = linear_sum_assignment(big)
        hit = np.isfinite(cost[rows, cols])
        if not hit.any():
            return
        idx[lost[rows[hit]]] = cand[cols[hit]]


def _reacquire_cost(
    lost: np.ndarray,
    cand: np.ndarray,
    points: np.ndarray,
    now: np.ndarray,
    pred: np.ndarray,
    allowed: np.ndarray,
    partners: Partners,
    hint: np.ndarray,
    reach: float,
) -> np.ndarray:
    """(L, C) cost of giving lost marker l candidate point c (inf where not allowed): the
    summed disagreement with its labeled partners (:func:`agreement`, all markers at once)
    and a little for each partner that does not agree."""
    out = np.full((len(lost), len(cand)), np.inf)
    rows = np.flatnonzero(allowed)  # the others cost inf: computed for these only
    if rows.size:
        out[rows] = _cost_rows(lost[rows], cand, points, now, pred[rows], partners, hint, reach)
    return out


def _cost_rows(
    lost: np.ndarray,
    cand: np.ndarray,
    points: np.ndarray,
    now: np.ndarray,
    pred: np.ndarray,
    partners: Partners,
    hint: np.ndarray,
    reach: float,
) -> np.ndarray:
    """:func:`_reacquire_cost` for lost markers that are all allowed."""
    nb = partners.index[lost]  # (L, K)
    nbc = np.where(nb >= 0, nb, 0)
    at = now[nbc]  # (L, K, 3)
    known = (nb >= 0) & np.isfinite(at).all(axis=2)
    pts = points[cand]  # (C, 3)
    d = np.linalg.norm(pts[None, :, None, :] - np.nan_to_num(at)[:, None], axis=3)  # L,C,K
    lo, hi = partners.lo[lost][:, None], partners.hi[lost][:, None]
    off = np.maximum(lo - d, 0.0) + np.maximum(d - hi, 0.0)
    off = np.where(known[:, None], np.nan_to_num(off, nan=np.inf), 0.0)
    agree = (known[:, None] & (off == 0)).sum(axis=2)  # (L, C)
    n_known = known.sum(axis=1)  # (L,)
    need = np.where(n_known <= 3, 2, 3)[:, None]
    ok = (n_known >= 2)[:, None] & (agree >= need)
    near = np.isfinite(pred).all(axis=1)
    if near.any():  # and where its partners carried it
        dist = np.linalg.norm(pts[None] - np.nan_to_num(pred)[:, None], axis=2)
        ok &= ~near[:, None] | (dist <= reach)
    bonus = np.where(cand[None] == hint[lost][:, None], -1.0, 0.0)  # a proposal wins ties
    total = np.where(known[:, None], off, 0.0).sum(axis=2)
    return np.where(ok, total + 1.0 / (1.0 + agree) + bonus, np.inf)


def _step(
    track: _Track,
    f: int,
    prev: int,
    prev2: int,
    points: np.ndarray,
    partners: Partners,
    gate: float,
    reach: float,
    hint: np.ndarray,
    clusters: Clusters | None = None,
) -> np.ndarray:
    """Label frame ``f`` from frames ``prev`` and ``prev2`` (the frames before it in the
    pass's direction; -1 when there is none); ``hint`` (M,) proposes points (a
    registration, an earlier pass) that the partners must confirm; ``clusters`` find
    the segments whose markers are all lost by their shape."""
    M = track.pos.shape[1]
    before = None
    if prev >= 0:
        before = track.pos[prev]
        p2 = track.pos[prev2] if prev2 >= 0 else np.full((M, 3), np.nan)
        idx = _tracked(before, p2, points, gate, partners)
    else:
        idx = np.full(M, -1, dtype=np.int64)
    _drop_disagreeing(idx, points, partners, before, STEP_MM * partners.mm)
    _adopt(idx, hint)
    _drop_disagreeing(idx, points, partners)
    _reacquire(idx, points, partners, hint, track, reach, f)
    if clusters is not None and find_lost_clusters(idx, points, clusters):
        _drop_disagreeing(idx, points, partners)
        _reacquire(idx, points, partners, hint, track, reach, f)
    _drop_disagreeing(idx, points, partners)
    return idx


def registrations(
    seq: PointCloudSequence, reference: np.ndarray, spacing: float, opt: PoseOptions
) -> tuple[list[int], np.ndarray]:
    """Register the reference pose in frames spread over the trial, keeping the markers
    that keep their distances to their reference neighbours.

    Returns the registered frames, most markers kept first, and (F, M) the kept point of
    each marker in each registered frame (-1 elsewhere).
    """
    frames = sample_frames(seq.n_frames, opt.start_frames)
    ok = np.isfinite(reference).all(axis=1)
    ref = reference[ok]
    starts = headings(up_axis(ref))
    near = nearest_neighbours(ref, 4)
    mm = _mm(reference)
    hints = np.full((seq.n_frames, len(reference)), -1, dtype=np.int64)
    scores = []  # (markers kept, -residual, frame)
    for f in frames:
        pts = seq.frame(int(f))
        if len(pts) < 3:
            continue
        sub, res = register(pts, ref, opt.register_gate * spacing, starts=starts)
        sub = np.where(consistent(sub, pts, ref, near, REF_MM * mm, REF_REL), sub, -1)
        hints[f, ok] = sub
        scores.append((int((sub >= 0).sum()), -res, int(f)))
    scores.sort(reverse=True)
    return [s[2] for s in scores] or [0], hints


def _starts(ranked: list[int], n_frames: int, count: int, taken: tuple = ()) -> list[int]:
    """The best registered frames, a third of the trial apart at least, and a quarter
    from the ``taken`` ones (independent starts: a wrong first labeling is not repeated
    from another pose)."""
    out: list[int] = []
    for f in ranked:
        if all(abs(f - g) >= n_frames / 3 for g in out) and all(
            abs(f - g) >= n_frames / 4 for g in taken
        ):
            out.append(f)
        if len(out) == count:
            break
    return out


def _agreement(a: np.ndarray, b: np.ndarray) -> int:
    """Marker-frames two labelings (F, M) give the same point."""
    return int(((a == b) & (a >= 0)).sum())


def consensus(points: list[np.ndarray]) -> tuple[np.ndarray, tuple[int, int]]:
    """The labels (F, M) on which two runs agree (-1 elsewhere), and those two: the two
    that agree most, where they share :data:`DISAGREE` of their labels at least (a
    static trial's starts see one pose: none is evidence for another), else the first
    two; a single run stands alone."""
    if len(points) == 1:
        return points[0], (0, 0)
    pairs = [(i, j) for i in range(len(points)) for j in range(i + 1, len(points))]
    share = [_shared(points[i], points[j]) for i, j in pairs]
    k = int(np.argmax(share))
    i, j = pairs[k] if share[k] >= DISAGREE else pairs[0]
    return np.where(points[i] == points[j], points[i], -1), (i, j)


def _shared(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the labels of the one with fewer that two labelings (F, M) agree on."""
    fewer = min(int((a >= 0).sum()), int((b >= 0).sum()))
    return _agreement(a, b) / max(fewer, 1)


def _astray(runs: list) -> bool:
    """Whether the first two runs share less than :data:`DISAGREE` of their labels."""
    return len(runs) >= 2 and _shared(runs[0][0].point, runs[1][0].point) < DISAGREE


def _pass(
    seq: PointCloudSequence,
    start: int,
    hints: np.ndarray,
    partners: Partners,
    gate: float,
    reach: float | None = None,
    clusters: Clusters | None = None,
) -> _Track:
    """One labeling pass from ``start``, forward then backward; ``hints`` (F, M) point
    proposals (``hints[start]`` starts it)."""
    reach = 1.2 * gate if reach is None else reach
    track = _Track(seq.n_frames, hints.shape[1])
    first = hints[start].copy()
    pts = seq.frame(start)
    _drop_disagreeing(first, pts, partners)
    _reacquire(first, pts, partners, hints[start], track, reach, start)
    track.set(start, first, pts)
    for order in (range(start + 1, seq.n_frames), range(start - 1, -1, -1)):
        step = 1 if order.step > 0 else -1
        if step < 0:  # the backward run starts from the starting frame again
            track.last[:] = -1
            track.last[track.point[start] >= 0] = start
        for f in order:
            prev, prev2 = f - step, f - 2 * step
            prev2 = prev2 if 0 <= prev2 < seq.n_frames else -1
            pts = seq.frame(f)
            idx = _step(track, f, prev, prev2, pts, partners, gate, reach, hints[f], clusters)
            track.set(f, idx, pts)
    return track


def _handedness(pose: np.ndarray, a: int, b: int, c: int, d: int) -> np.ndarray:
    """Sign of the volume of the tetrahedra (a, b, c, d) in poses (F, M, 3)."""
    ab, ac, ad = (pose[..., k, :] - pose[..., a, :] for k in (b, c, d))
    return np.sign(np.einsum("...i,...i->...", np.cross(ab, ac), ad))


def _witnesses(reference: np.ndarray, a: int, b: int, near: np.ndarray) -> tuple[int, int] | None:
    """The two markers among ``near`` that make the most solid tetrahedron with the pair
    in the reference pose (the pair's handedness is read against them), or None."""
    best, pair = 0.25, None  # flatter than this, noise flips the sign
    ref = reference
    for i, c in enumerate(near):
        for d in near[i + 1 :]:
            if {int(c), int(d)} & {a, b}:
                continue
            e = [ref[b] - ref[a], ref[c] - ref[a], ref[d] - ref[a]]
            norm = np.prod([np.linalg.norm(x) for x in e])
            if not np.isfinite(norm) or norm == 0:
                continue
            q = abs(np.linalg.det(np.array(e))) / norm
            if q > best:
                best, pair = q, (int(c), int(d))
    return pair


def _rigid_partners(partners: Partners, m: int) -> np.ndarray:
    """Partners of ``m`` whose learned distance range is no wider than a rigid body's."""
    width = partners.hi[m] - partners.lo[m]
    rigid = (partners.index[m] >= 0) & (
        width <= RIGID_WIDTH_MM * partners.mm + 2 * LEARNED_REL * partners.hi[m]
    )
    return partners.index[m][rigid]


def unmirror(track: _Track, reference: np.ndarray, partners: Partners) -> int:
    """Exchange, in place, every pair of partner markers whose labeled points sit the
    other way round from the reference pose in most frames that tell (distances alone
    cannot tell a mirrored pair: the reference pose's handedness does).

    Returns the number of pairs exchanged.
    """
    swapped = 0
    done = set()
    for a in range(len(reference)):
        for b in partners.index[a]:
            b = int(b)
            if b < 0 or (min(a, b), max(a, b)) in done:
                continue
            done.add((min(a, b), max(a, b)))
            # witnesses on the pair's own rigid body only: a limb turned otherwise than in
            # the reference (a forearm pronated) reads the other way against the rest
            near = np.intersect1d(_rigid_partners(partners, a), _rigid_partners(partners, b))
            near = near[(near != a) & (near != b)]
            wit = _witnesses(reference, a, b, near)
            if wit is None:
                continue
            want = _handedness(reference, a, b, *wit)
            got = _handedness(track.pos, a, b, *wit)  # (F,), 0 where unknown
            got = np.nan_to_num(got)
            tells = got != 0
            if tells.sum() >= 5 and (got[tells] != want).mean() > 0.6:
                track.point[:, [a, b]] = track.point[:, [b, a]]
                track.pos[:, [a, b]] = track.pos[:, [b, a]]
                swapped += 1
    return swapped


def _passes(
    seq: PointCloudSequence,
    reference: np.ndarray,
    start: int,
    hints: np.ndarray,
    prior: Partners,
    spacing: float,
    opt: PoseOptions,
    stats: dict,
) -> tuple[_Track, Partners]:
    """Label, calibrate, relabel from one starting frame: ``opt.passes`` passes, each
    after the first with partners and ranges learned from the one before."""
    partners, track = prior, None
    every = clusters_from_reference(reference, _mm(reference)) if opt.clusters else None
    clusters = None  # the first pass has no evidence of which clusters are rigid
    for k in range(max(opt.passes, 1)):
        if k:  # calibrate: partners and their ranges from the pass before
            partners = Partners.learned(track.pos, opt.partners, prior, _mm(reference))
            hints = np.where(track.point >= 0, track.point, hints)
            clusters = rigid_in(every, track.pos, MIN_SAMPLES)
        track = _pass(seq, start, hints, partners, opt.track_gate * spacing, clusters=clusters)
        if k:  # the reference's partners are no rigid bodies yet
            key = f"start_{start}_pass_{k}_unmirrored"
            stats[key] = unmirror(track, reference, partners)
        stats[f"start_{start}_pass_{k}_labeled"] = int((track.point >= 0).sum())
    return track, partners


def label_by_pose(
    seq: PointCloudSequence,
    reference: np.ndarray,
    options: PoseOptions | None = None,
    segments: list[list[int]] | None = None,
) -> PoseResult:
    """Label one marker set in every frame from its reference pose.

    Parameters
    ----------
    seq : PointCloudSequence
        The points of every frame, in the reference's units.
    reference : (M, 3) ndarray
        The marker set in some pose (NaN for markers without a position: never found).
    options : PoseOptions, optional
    segments : list of list of int, optional
        Markers riding on one body (the template's rigid groups), as indices.

    Returns
    -------
    PoseResult
    """
    opt = options or PoseOptions()
    reference = np.asarray(reference, dtype=np.float64)
    spacing = marker_spacing(reference)
    ranked, hints = registrations(seq, reference, spacing, opt)
    prior = Partners.from_reference(reference, opt.partners, segments)
    starts = _starts(ranked, seq.n_frames, opt.starts)
    stats: dict = {
        "start_frames": starts,
        "start_found": [int((hints[f] >= 0).sum()) for f in starts],
    }
    runs = [_passes(seq, reference, f, hints, prior, spacing, opt, stats) for f in starts]
    if _astray(runs):  # one more start decides which of the two went astray
        for f in _starts(ranked, seq.n_frames, 1, tuple(starts)):
            runs.append(_passes(seq, reference, f, hints, prior, spacing, opt, stats))
            starts.append(f)
    point, (best, other) = consensus([track.point for track, _ in runs])
    # two runs that share less than DISAGREE of their labels: no agreement to judge by
    if best != other and _shared(runs[best][0].point, runs[other][0].point) >= DISAGREE:
        before = int((point >= 0).sum())
        point = settled(
            point, runs[best][0].point, runs[other][0].point, seq, reference, _mm(reference)
        )
        stats["disputes_settled"] = int((point >= 0).sum()) - before
    stats["start_pair"] = [starts[best], starts[other]]
    partners, start = runs[best][1], starts[best]
    labels = np.full(len(seq.points), -1, dtype=np.int64)
    off = seq.offsets
    f, m = np.nonzero(point >= 0)
    labels[off[f] + point[f, m]] = m
    stats["labeled_points"] = int((labels >= 0).sum())
    return PoseResult(labels, start, partners, stats)
