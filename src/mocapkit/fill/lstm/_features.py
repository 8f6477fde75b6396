"""From marker positions to network features and back, for both representations.

``"bone"`` is the seed's F2 representation of hips-centred poses; ``"raw"`` is the baseline
of Kucherenko et al. (2018): hips-centred coordinates.  Going back, observed samples are
kept; a missing marker is placed from its parent along the predicted bone direction at the
subject's own bone length (Eq. 4) and, where its children are seen, back from each of them
the same way; each of these estimates is shifted so that it meets the marker's observed
trajectory at both ends of the gap (a linear correction), and they are averaged (both
beyond the seed: on the CMU test parts they halve the error of 100-600-frame gaps).
Models whose config asks for it (``decode``, the shipped default) instead place a marker
with at least 3 observed neighbours within a few bones by fitting the predicted
neighbourhood rigidly onto them, then move it onto its bone lengths, with an edge shift
that fades into the gap (beyond the seed too: on the same data it cuts the error of
100-250-frame gaps by another half).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.fill.lstm._fit import (
    distance_spread,
    gap_runs,
    neighbourhood,
    neighbourhood_fit,
    onto_bones,
    predicted_pose,
)
from mocapkit.fill.lstm._representation import (
    bone_lengths,
    signed_square,
    standardized_f1,
    unit_bones,
)
from mocapkit.fill.lstm._skeleton import BoneTree

KINDS = ("bone", "raw")
INPUTS = ("zero", "interp")  # what a network sees in unknown rows


def fill_unknown(X: np.ndarray, known: np.ndarray, period: int | None = None) -> np.ndarray:
    """Unknown rows of (N, M, 3) features, interpolated linearly over time.

    Between the known frames on either side of a gap the values go linearly from one to
    the other; before the first and after the last known frame they are held.  Rows never
    known stay NaN.  With ``period`` the frames are ``period`` independent sequences laid
    end to end (a training batch) and nothing is interpolated across their boundaries.
    """
    out = X.copy()
    n = len(X)
    period = period or n
    t = np.arange(period)
    for start in range(0, n, period):
        seg, ok = out[start : start + period], known[start : start + period]
        for m in np.flatnonzero(~ok.all(axis=0) & ok.any(axis=0)):
            good = ok[:, m]
            for i in range(3):
                seg[:, m, i] = np.interp(t[: len(seg)], t[: len(seg)][good], seg[good, m, i])
    return out


def interp_over_time(y: np.ndarray) -> np.ndarray:
    """(N, 3) trajectory with its NaN frames linearly interpolated (held at the ends)."""
    ok = ~np.isnan(y).any(axis=1)
    if ok.all() or not ok.any():
        return y.copy()
    t = np.arange(len(y))
    return np.stack([np.interp(t, t[ok], y[ok, i]) for i in range(3)], axis=1)


@dataclass
class Featurizer:
    """Turns (N, M, 3) positions in model marker order into (N, M, 3) features.

    Attributes
    ----------
    kind : {"bone", "raw"}
    tree : BoneTree
    reference : (M,) ndarray
        Reference bone lengths ``L`` (mm) of the standardisation.
    centre_rows : list of int
        Markers whose mean is the origin (the hips for the CMU set).
    anchors : bool
        Place a missing marker from its observed children as well as from its parent.
    segment : int
        When > 0, a missing marker with at least 3 observed markers within ``segment``
        bones is placed by fitting the predicted neighbourhood rigidly onto them
        (:func:`~mocapkit.fill.lstm._fit.neighbourhood_fit`) instead of from its parent
        and children.
    rigid_floor : float
        Millimetres added (in quadrature) to the spread of each neighbour's distance in
        the neighbour weights of that fit.
    bone_iterations : int
        The fitted position is then moved, by this many rounds of averaged projections,
        towards the subject's bone lengths (Eq. 4) to its parent and observed children
        (0: not moved).
    edge_decay : float
        Seconds; when > 0 (and the rate is known), the shift that makes a fitted marker
        meet its observed trajectory at the gap's ends fades as ``exp(-d / edge_decay)``
        with the distance ``d`` from the nearest end, instead of running linearly across
        the gap: the fit is anchored to the neighbours in every frame and has no drift
        for a linear shift to remove (on the CMU test parts this lowers 150-250-frame gap
        errors by 10-25 %).
    fit_min_gap : float
        Seconds; with the rate known, gaps shorter than this are not fitted: over a few
        frames the parent and children estimates, shifted linearly to meet the gap's
        ends, are all but exact (single-frame dropouts: 0.28 cm against 1.0 cm fitted).
    edge_poses : bool
        Also fit the neighbourhood's observed poses at the gap's two edge frames
        (:meth:`_with_edge_poses`).
    edge_floor : float
        Millimetres, the ``floor`` of the neighbour weights of those edge-pose fits.
    max_segment, min_neighbours : int
        A gap with fewer than ``min_neighbours`` markers seen through it within
        ``segment`` bones is fitted with a radius widened one bone at a time, up to
        ``max_segment``, until it has them (a limb hidden with the marker: on the CMU
        test parts, 100-frame gaps of 15 and 30 markers, one marker set per file, 5.7 ->
        3.6 cm and 14.5 -> 9.3 cm with ``rigid_partner`` 5).
    rigid_partner : float
        Millimetres; when > 0, markers whose distance to the marker varies by less (s.d.
        over the trial) join its neighbourhood however many bones away (a head's four
        markers: a back-head marker fitted to the other three).
    """

    kind: str
    tree: BoneTree
    reference: np.ndarray
    centre_rows: list[int]
    anchors: bool = True  # also place a missing marker from its observed children
    segment: int = 0  # radius (bones) of the predicted neighbourhood fitted (0: off)
    rigid_floor: float = 10.0  # mm, in the neighbour weights 1 / (sd^2 + floor^2)
    bone_iterations: int = 20  # of the projection of the fit onto its bones' lengths
    edge_decay: float = 0.0  # s; > 0: the fit's edge shift fades like exp(-d / decay)
    fit_min_gap: float = 0.0  # s; shorter gaps are not fitted
    edge_poses: bool = False  # also fit the observed poses at the gap's edges
    edge_floor: float = 3.0  # mm, the floor of the neighbour weights of those fits
    max_segment: int = 0  # the radius may widen up to this for a gap ...
    min_neighbours: int = 3  # ... while fewer neighbours than this are seen through it
    rigid_partner: float = 0.0  # mm; markers whose distance to k varies less also fit

    def __post_init__(self):
        if self.kind not in KINDS:
            raise MocapkitError(f"unknown representation {self.kind!r}; use one of {KINDS}")

    def centre(self, Y: np.ndarray) -> np.ndarray:
        """(N, 3) origin per frame: the mean of the centre markers, each interpolated
        over its gaps so that one hidden hip marker does not move the origin."""
        c = np.mean([interp_over_time(Y[:, r]) for r in self.centre_rows], axis=0)
        return interp_over_time(c)

    def features(self, Y: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features and their (N, M) known mask; unknown rows are NaN."""
        Yc = Y - centre[:, None]
        if self.kind == "raw":
            return Yc, ~np.isnan(Yc).any(axis=2)
        f2 = signed_square(standardized_f1(Yc, self.tree, self.reference))
        return f2, ~np.isnan(f2).any(axis=2)

    def subject_lengths(self, Y: np.ndarray) -> np.ndarray:
        """(M,) the subject's own bone lengths: the median over frames where both ends are
        observed; a bone never seen whole falls back to the reference length, scaled like
        the subject's other bones."""
        bones = self.tree.bones
        per_frame = bone_lengths(Y, self.tree)
        lengths = np.full(len(bones), np.nan)
        for k in np.flatnonzero(bones):
            ok = np.isfinite(per_frame[:, k])
            if ok.any():
                lengths[k] = np.median(per_frame[ok, k])
        seen = bones & np.isfinite(lengths)
        scale = np.median(lengths[seen] / self.reference[seen]) if seen.any() else 1.0
        lengths[bones & ~seen] = self.reference[bones & ~seen] * scale
        return lengths

    def positions(
        self,
        pred: np.ndarray,
        Y: np.ndarray,
        centre: np.ndarray,
        fill: np.ndarray,
        match_edges: bool = True,
        rate: float | None = None,
        every: int = 1,
    ) -> np.ndarray:
        """Positions from predicted features, keeping every observed sample.

        Parameters
        ----------
        pred : (N, M, 3) ndarray
            Predicted features (de-normalised).
        Y : (N, M, 3) ndarray
            The input positions, NaN where missing.
        centre : (N, 3) ndarray
        fill : (N, M) ndarray of bool
            Samples to fill (missing ones).
        match_edges : bool
            Shift each filled run linearly so it meets the observed samples at its ends.
        rate : float, optional
            Frame rate (Hz) of ``Y``: with ``edge_decay`` the shift of a fitted marker
            fades away from the gap's ends instead.
        every : int
            Fit the neighbourhood at every ``every``-th frame of a gap (and its edges) and
            interpolate linearly in between: the network's own frames when ``pred`` was
            interpolated from a slower model rate.

        Returns
        -------
        (N, M, 3) ndarray
            ``Y`` with the ``fill`` samples replaced.
        """
        Y = np.ascontiguousarray(Y, dtype=np.float64)  # once, for the C++ routines
        observed = ~np.isnan(Y).any(axis=2)
        if self.kind == "bone":
            F1, _ = unit_bones(pred, self.tree)
            lengths = self.subject_lengths(Y)
        else:
            F1 = pred
        # est: every marker at every frame, observed where it is, predicted elsewhere, so
        # that a missing child can hang from a parent that is itself missing
        est = np.where(observed[..., None], Y, np.nan)
        out = Y.copy()
        unseen = None  # built when a first gap is fitted
        for k in self.tree.order:
            miss = ~observed[:, k]
            if not miss.any():
                continue
            # k is estimated where it is missing and, for the edge shift, at the observed
            # frames next to those: not over the whole trial (most of it is observed)
            need = miss.copy()
            need[1:] |= miss[:-1]
            need[:-1] |= miss[1:]
            W = np.flatnonzero(need)
            p = self.tree.parent[k]
            # each anchor places k at given frames (NaN where it cannot); est[:, p] is
            # final here (parents come first in the tree's order)
            if self.kind == "raw" or p < 0:
                anchors = [lambda r, k=k: centre[r] + F1[r, k]]
            else:
                anchors = [lambda r, k=k, p=p: est[r, p] + F1[r, k] * lengths[k]]
            known = [observed[:, k]]  # frames each anchor's residual may be known at
            if self.kind == "bone" and self.anchors:
                for c in self.tree.children(k):  # y_k = y_c - u_c L_c where c is seen
                    anchors.append(
                        lambda r, c=c: np.where(
                            observed[r, c, None], Y[r, c] - F1[r, c] * lengths[c], np.nan
                        )
                    )
                    known.append(observed[:, k] & observed[:, c])
            seen = observed[W, k]
            if match_edges and seen.any():  # each anchor meets the gap edges
                anchors = [
                    _meeting_edges(a, Y[:, k], m, W) for a, m in zip(anchors, known, strict=True)
                ]
            else:
                anchors = [a(W) for a in anchors]
            guess = _nanmean(anchors)
            if self.kind == "bone" and self.segment > 0:  # the gaps the fit can be made for
                if unseen is None:  # (N + 1, M) unseen frames counted so far, for all k
                    unseen = np.vstack(
                        [np.zeros((1, observed.shape[1]), int), np.cumsum(~observed, axis=0)]
                    )
                fitted = self._fit_gaps(
                    k, F1, lengths, Y, observed, est, match_edges, rate, every, unseen
                )[W]
                guess = np.where(np.isfinite(fitted), fitted, guess)
            est[W[~seen], k] = guess[~seen]
            todo = fill[W, k]
            out[W[todo], k] = guess[todo]
        return out

    def _fit_gaps(
        self,
        k: int,
        F1: np.ndarray,
        lengths: np.ndarray,
        Y: np.ndarray,
        observed: np.ndarray,
        est: np.ndarray,
        match_edges: bool,
        rate: float | None,
        every: int,
        unseen: np.ndarray,
    ) -> np.ndarray:
        """(N, 3) marker ``k`` in each of its gaps the neighbourhood fit can be made for
        (:func:`~mocapkit.fill.lstm._fit.neighbourhood_fit`), moved onto its bone lengths
        and shifted to meet its observations at the gap's ends; NaN in the other frames.

        Each gap and its two edge frames use the same neighbours (those seen in all of
        them), so that the shift measured at the edges applies inside the gap; a gap
        where fewer than 3 are left is not fitted.  The fit is made at every ``every``-th
        row of a gap and at its last one, and interpolated linearly in between (then
        moved onto the bones in every row).
        """
        n = len(Y)
        gaps = gap_runs(~observed[:, k])
        if rate and self.fit_min_gap > 0:  # short gaps: the chain and the edges do better
            gaps = gaps[gaps[:, 1] - gaps[:, 0] >= self.fit_min_gap * rate]
        out = np.full((n, 3), np.nan)
        if not len(gaps):
            return out
        spread = distance_spread(k, list(range(self.tree.n_markers)), Y, observed)
        partners = []
        if self.rigid_partner > 0:  # markers that move rigidly with k, however far in bones
            partners = [j for j in np.flatnonzero(spread < self.rigid_partner) if j != k]
        radius = self._gap_radius(k, unseen, gaps, partners)
        for r in np.unique(radius):
            self._fit_runs(
                k,
                F1,
                lengths,
                Y,
                observed,
                est,
                match_edges,
                rate,
                every,
                gaps[radius == r],
                int(r),
                partners,
                spread,
                unseen,
                out,
            )
        return out

    def _seen_throughout(
        self, k: int, unseen: np.ndarray, gaps: np.ndarray, radius: int, partners: list[int]
    ) -> tuple[list[int], np.ndarray]:
        """The markers within ``radius`` bones of ``k`` or among its rigid ``partners``
        and, per gap, which of them are seen all through it and at its edge frames:
        (G, S) bool (``unseen``: the running count of unseen frames, (N + 1, M))."""
        n = len(unseen) - 1
        lo, hi = np.maximum(gaps[:, 0] - 1, 0), np.minimum(gaps[:, 1], n - 1)  # edges
        near = [j for j, _, _ in neighbourhood(self.tree, k, radius)]
        near += [j for j in partners if j not in near]
        return near, (unseen[hi + 1][:, near] - unseen[lo][:, near]) == 0

    def _gap_radius(
        self, k: int, unseen: np.ndarray, gaps: np.ndarray, partners: list[int]
    ) -> np.ndarray:
        """(G,) neighbourhood radius per gap: ``segment`` bones, widened (up to
        ``max_segment``) while fewer than ``min_neighbours`` markers are seen all through
        the gap, as when a whole limb is hidden with the marker."""
        radius = np.full(len(gaps), self.segment)
        short = np.ones(len(gaps), dtype=bool)
        for r in range(self.segment, max(self.max_segment, self.segment) + 1):
            _, whole = self._seen_throughout(k, unseen, gaps[short], r, partners)
            radius[short] = r
            short[short] = whole.sum(axis=1) < self.min_neighbours
            if not short.any():
                break
        return radius

    def _fit_runs(
        self,
        k: int,
        F1: np.ndarray,
        lengths: np.ndarray,
        Y: np.ndarray,
        observed: np.ndarray,
        est: np.ndarray,
        match_edges: bool,
        rate: float | None,
        every: int,
        gaps: np.ndarray,
        radius: int,
        partners: list[int],
        spread: np.ndarray,
        unseen: np.ndarray,
        out: np.ndarray,
    ) -> None:
        """:meth:`_fit_gaps` for ``gaps`` with a neighbourhood of ``radius`` bones,
        written into ``out``."""
        n = len(Y)
        lo, hi = np.maximum(gaps[:, 0] - 1, 0), np.minimum(gaps[:, 1], n - 1)  # edges
        size = hi - lo + 1
        gap_of = np.repeat(np.arange(len(gaps)), size)
        rows = lo[gap_of] + np.arange(size.sum()) - np.repeat(np.cumsum(size) - size, size)
        near, whole = self._seen_throughout(k, unseen, gaps, radius, partners)
        # fitted rows: every `every`-th of each gap and its last (its edges stay exact);
        # in between linear (never across gaps: each one's ends are fitted), before the
        # bone projection so that every frame meets its bone lengths
        at = np.arange(len(rows))
        pos = rows - lo[gap_of]
        sub = at[(pos % max(every, 1) == 0) | (rows == hi[gap_of])]
        if self.edge_poses and len(near) >= 3:
            fit = self._with_edge_poses(
                k,
                F1,
                lengths,
                Y,
                observed,
                near,
                rows[sub],
                lo,
                hi,
                gap_of[sub],
                whole[gap_of[sub]],
                spread[near],
            )
        else:
            fit = neighbourhood_fit(
                k,
                F1,
                lengths,
                Y,
                observed,
                self.tree,
                near,
                self.rigid_floor,
                rows[sub],
                whole[gap_of[sub]],
                spread=spread[near],
            )
        if len(sub) < len(rows):
            fit = np.stack([np.interp(at, sub, fit[:, i]) for i in range(3)], axis=1)
        if self.bone_iterations > 0:  # back onto the bones to its parent and seen children
            p = self.tree.parent[k]
            ends = ([(est[rows, p], lengths[k])] if p >= 0 else []) + [
                (np.where(observed[rows, c, None], Y[rows, c], np.nan), lengths[c])
                for c in self.tree.children(k)
            ]
            fit = onto_bones(fit, ends, self.bone_iterations)
        ok = np.isfinite(fit).all(axis=1)
        complete = np.bincount(gap_of, weights=~ok, minlength=len(gaps)) == 0
        inside = ~observed[rows, k] & complete[gap_of]
        shift = np.zeros_like(fit)
        has_a, has_b = lo < gaps[:, 0], hi >= gaps[:, 1]  # an edge before / after
        if match_edges and (has_a | has_b).any():
            # r = y - fit at the edges, linear between them (held where there is one)
            start, end = np.cumsum(size) - size, np.cumsum(size) - 1
            r = np.where(observed[rows, k, None], Y[rows, k] - fit, 0.0)
            r_a = np.where(has_a[:, None], r[start], r[end])
            r_b = np.where(has_b[:, None], r[end], r_a)
            r_a = np.where(has_a[:, None], r_a, r_b)
            r_a[~(has_a | has_b)] = r_b[~(has_a | has_b)] = 0.0
            t = (rows - lo[gap_of]) / np.maximum(size - 1, 1)[gap_of]
            shift = r_a[gap_of] + (r_b - r_a)[gap_of] * t[:, None]
            if self.edge_decay > 0 and rate:  # fading with the distance to the nearest edge
                d = np.minimum(
                    np.where(has_a[gap_of], rows - lo[gap_of], n),
                    np.where(has_b[gap_of], hi[gap_of] - rows, n),
                )
                shift *= np.exp(-d / (self.edge_decay * rate))[:, None]
        out[rows[inside]] = (fit + shift)[inside]

    def _with_edge_poses(
        self,
        k: int,
        F1: np.ndarray,
        lengths: np.ndarray,
        Y: np.ndarray,
        observed: np.ndarray,
        near: list[int],
        rows: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        gap_of: np.ndarray,
        allowed: np.ndarray,
        spread: np.ndarray,
    ) -> np.ndarray:
        """(R, 3) marker ``k`` at gap rows ``rows``: the fit of the predicted pose
        averaged with the fits of the neighbourhood's observed poses at the gap's two
        edges, each weighted by ``1 / (residual^2 + (1 mm)^2)``.

        An edge pose is the neighbours' observed offsets from ``k`` in the gap's edge
        frame; its fit is exact there, and inside the gap it is right wherever the
        neighbourhood stays rigid (a head, a pelvis, a thigh), which its residual
        measures; the two edges' fits are blended linearly over the gap.  Where the
        neighbourhood bends (wrist against elbow) the network's pose explains the
        neighbours better and takes over.  The three fits run as one batch.
        """
        poses = [predicted_pose(k, F1, lengths, self.tree, near, rows)]
        for edge in (lo[gap_of], hi[gap_of]):
            seen = observed[edge][:, near] & observed[edge, k][:, None]
            poses.append(np.where(seen[..., None], Y[edge][:, near] - Y[edge, k][:, None], np.nan))
        n = len(rows)
        floor = np.repeat([self.rigid_floor, self.edge_floor, self.edge_floor], n)
        fits, res = neighbourhood_fit(
            k,
            F1,
            lengths,
            Y,
            observed,
            self.tree,
            near,
            floor,
            np.tile(rows, 3),
            np.tile(allowed, (3, 1)),
            pose=np.concatenate(poses),
            residual=True,
            spread=spread,
        )
        ests, weights = [fits[:n]], [1.0 / (res[:n] ** 2 + 1.0)]
        (fa, ra), (fb, rb) = (fits[n : 2 * n], res[n : 2 * n]), (fits[2 * n :], res[2 * n :])
        good_a, good_b = np.isfinite(fa).all(axis=1), np.isfinite(fb).all(axis=1)
        t = (rows - lo[gap_of]) / np.maximum(hi - lo, 1)[gap_of]
        ta = np.where(good_a & good_b, 1.0 - t, good_a.astype(float))  # weight of edge a
        ests.append(
            np.where(
                (good_a | good_b)[:, None],
                np.nan_to_num(fa) * ta[:, None] + np.nan_to_num(fb) * (1.0 - ta)[:, None],
                np.nan,
            )
        )
        r = np.where(good_a, ra, 0.0) * ta + np.where(good_b, rb, 0.0) * (1.0 - ta)
        weights.append(1.0 / (r**2 + 1.0))
        E, W = np.stack(ests), np.stack(weights)
        W = np.where(np.isfinite(E).all(axis=2), W, 0.0)
        total = W.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.einsum("er,eri->ri", W, np.nan_to_num(E)) / total[:, None]
        return np.where((total > 0)[:, None], mean, np.nan)


def _nanmean(estimates: list[np.ndarray]) -> np.ndarray:
    """Frame-wise mean of (N, 3) estimates over those available (NaN where none is)."""
    if len(estimates) == 1:
        return estimates[0]
    stack = np.stack(estimates)
    ok = np.isfinite(stack).all(axis=2)
    total = np.where(ok[..., None], stack, 0.0).sum(axis=0)
    count = ok.sum(axis=0)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _meeting_edges(anchor, y: np.ndarray, observed: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(R, 3) ``anchor(rows)`` shifted by its residual ``y - anchor`` at the ``observed``
    frames, interpolated linearly between the nearest ones where it is finite (held beyond
    them): across a gap the shift goes from the residual at its first edge to the one at
    its last.  ``y`` (N, 3) and ``observed`` (N,) cover the trial; the residual is computed
    only at the observed frames that bracket ``rows`` (all that the interpolation uses).
    """
    a = anchor(rows)
    cand = np.flatnonzero(observed)
    while cand.size:
        i = np.searchsorted(cand, rows)
        near = np.unique(
            np.concatenate([cand[np.maximum(i - 1, 0)], cand[np.minimum(i, cand.size - 1)]])
        )
        r = y[near] - anchor(near)
        bad = ~np.isfinite(r).all(axis=1)
        if not bad.any():
            return a + np.stack([np.interp(rows, near, r[:, j]) for j in range(3)], axis=1)
        cand = np.setdiff1d(cand, near[bad], assume_unique=True)  # look further out
    return a
