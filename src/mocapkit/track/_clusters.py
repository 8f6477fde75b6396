"""Finding a lost segment whole, by its shape in the reference pose.

The pose labeler (:mod:`mocapkit.track._pose`) finds a lost marker by its distances to
labeled partners. A segment whose markers are all lost at once has no labeled partner
left: a foot that swung out of the static trial's pose at the start, or moved farther
in one frame than the tracking gate (a sprint at 60 Hz). It is found again here, as
identification finds a rigid body: four markers that are close in the reference pose
(a *cluster*) are matched to four free points with the same distances, the fit is a
proper rotation (so a left foot does not pass for the right one: the mirror image of
four markers not in one plane fits no rotation), and the cluster must still be roughly
where the reference pose has it relative to one of the labeled markers nearest to it
(its *anchors*; one, since the nearest in a static trial can be on the other foot,
which is elsewhere in a stride). A match is taken only when no other set of points
fits about as well.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations, permutations

import numpy as np

from mocapkit._geometry import pairwise_distances, rigid_align

SIZE = 4  # markers per cluster: the fewest whose mirror image a rotation cannot fit
NEAR = 4  # a cluster is a marker and three of its nearest this many
ANCHORS = 6  # markers nearest the cluster, one of which must agree with its place
SHAPE_MM, SHAPE_REL = 8.0, 0.05  # a distance inside the cluster agrees within this
FIT_MM, FIT_REL = 5.0, 0.03  # RMS residual of the cluster's rigid fit (of its size)
ANCHOR_MM, ANCHOR_REL = 40.0, 0.35  # a distance to an anchor may change this much
SOLID = 1.0  # times the fit tolerance: a mirror image fitting better passes the fit test
MAX_TRIPLES = 20000  # more candidate triangles than this in a frame: left to tracking
CLEAR = 2.0  # a match is taken when the next other points fit this much worse


@dataclass
class Clusters:
    """Sets of markers close together in the reference pose, the most compact first.

    Attributes
    ----------
    members : (C, 4) ndarray of int64
        Marker indices; the first three span the cluster's largest triangle.
    shape : (C, 4, 4) ndarray
        Distances among the members in the reference pose.
    anchors : (C, A) ndarray of int64
        The markers nearest each cluster's centre that are not in it (-1 padded).
    anchor_d : (C, 4, A) ndarray
        Reference distance of each member to each anchor.
    reference : (M, 3) ndarray
    mm : float
        Data units per mm.
    """

    members: np.ndarray
    shape: np.ndarray
    anchors: np.ndarray
    anchor_d: np.ndarray
    reference: np.ndarray
    mm: float


def _mirror_misfit(pts: np.ndarray) -> float:
    """RMS residual of the best rotation of the mirror image of (k, 3) points onto them,
    in any order: 0 for points in one plane, whose mirror image a rotation reaches."""
    mirrored = pts * [-1.0, 1.0, 1.0]
    orders = np.array(list(permutations(range(len(pts)))))
    src = mirrored[orders]  # (P, k, 3)
    R, t = rigid_align(src, pts)
    fit = np.einsum("pij,pkj->pki", R, src) + t[:, None]
    return float(np.sqrt(((fit - pts) ** 2).sum(axis=2).mean(axis=1)).min())


def _basis_first(members: list[int], reference: np.ndarray) -> list[int]:
    """``members`` with the three spanning the largest triangle first."""
    best, order = -1.0, members
    for drop in range(len(members)):
        tri = [m for k, m in enumerate(members) if k != drop]
        a, b, c = reference[tri]
        area = float(np.linalg.norm(np.cross(b - a, c - a)))
        if area > best:
            best, order = area, tri + [members[drop]]
    return order


def clusters_from_reference(reference: np.ndarray, mm: float) -> Clusters | None:
    """Every marker with three of its :data:`NEAR` nearest in the reference pose (M, 3),
    where no rotation fits the four's mirror image (they are not in one plane),
    deduplicated, the most compact first; None when there is none. (The nearest three
    alone can straddle a joint where a segment's own four are a little farther: a
    pelvis's with a trochanter.)"""
    ok = np.isfinite(reference).all(axis=1)
    d = pairwise_distances(reference)
    d[~(ok[:, None] & ok[None])] = np.inf
    np.fill_diagonal(d, np.inf)
    seen, rows, sizes = set(), [], []
    for m in np.flatnonzero(ok):
        near = [int(j) for j in np.argsort(d[m])[:NEAR] if np.isfinite(d[m, j])]
        for others in combinations(near, SIZE - 1):
            key = tuple(sorted((int(m),) + others))
            if key in seen:
                continue
            seen.add(key)
            pts = reference[list(key)]
            size = float(np.linalg.norm(pts[:, None] - pts[None], axis=2).max())
            if _mirror_misfit(pts) >= SOLID * (FIT_MM * mm + FIT_REL * size):
                rows.append(_basis_first(list(key), reference))
                sizes.append(size)
    if not rows:
        return None
    rows = [rows[k] for k in np.argsort(sizes, kind="stable")]
    members = np.array(rows, dtype=np.int64)
    ref = np.where(ok[:, None], reference, np.nan)
    shape = np.linalg.norm(ref[members][:, :, None] - ref[members][:, None], axis=3)
    centre = ref[members].mean(axis=1)  # (C, 3)
    to_centre = np.linalg.norm(ref[None] - centre[:, None], axis=2)  # (C, M)
    to_centre[~np.isfinite(to_centre)] = np.inf
    np.put_along_axis(to_centre, members, np.inf, axis=1)
    anchors = np.argsort(to_centre, axis=1)[:, :ANCHORS]
    anchors = np.where(np.isfinite(np.take_along_axis(to_centre, anchors, 1)), anchors, -1)
    safe = np.maximum(anchors, 0)
    anchor_d = np.linalg.norm(ref[members][:, :, None] - ref[safe][:, None], axis=3)
    return Clusters(members, shape, anchors, anchor_d, ref, mm)


def rigid_in(clusters: Clusters | None, poses: np.ndarray, min_frames: int) -> Clusters | None:
    """The clusters not seen to bend in the labeled poses (F, M, 3) of a pass: those
    whose members were seen together in fewer than ``min_frames`` frames (nothing is
    known of them yet: a foot the pass never found) or kept their shape there (every
    distance within the shape tolerance in 95 % of those frames). A set of markers close
    in a static trial may straddle a joint, or two legs standing together."""
    if clusters is None:
        return None
    keep = []
    for c, members in enumerate(clusters.members):
        x = poses[:, members]
        whole = np.isfinite(x).all(axis=(1, 2))
        if whole.sum() < min_frames:
            keep.append(c)
            continue
        d = np.linalg.norm(x[whole][:, :, None] - x[whole][:, None], axis=3)  # (F, 4, 4)
        shape = clusters.shape[c]
        off = np.abs(d - shape) > SHAPE_MM * clusters.mm + SHAPE_REL * shape
        if (off.any(axis=(1, 2))).mean() <= 0.05:
            keep.append(c)
    if not keep:
        return None
    k = np.array(keep)
    return Clusters(
        clusters.members[k],
        clusters.shape[k],
        clusters.anchors[k],
        clusters.anchor_d[k],
        clusters.reference,
        clusters.mm,
    )


def _quads(D: np.ndarray, shape: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(Q, 4) point indices whose six distances (``D`` among the candidates) agree with
    a cluster's ``shape`` within ``tol`` (both 4 x 4)."""

    def near(a: int, b: int) -> np.ndarray:
        return np.abs(D - shape[a, b]) <= tol[a, b]

    i, j = np.nonzero(near(0, 1))
    if i.size == 0:
        return np.empty((0, 4), dtype=np.int64)
    p, k = np.nonzero(near(0, 2)[i] & near(1, 2)[j])
    if p.size > MAX_TRIPLES:  # a cloud this dense in such shapes: no clear match
        return np.empty((0, 4), dtype=np.int64)
    i, j = i[p], j[p]
    q, m = np.nonzero(near(0, 3)[i] & near(1, 3)[j] & near(2, 3)[k])
    quads = np.stack([i[q], j[q], k[q], m], axis=1)
    distinct = (quads[:, :, None] != quads[:, None]).sum(axis=(1, 2)) == 12
    return quads[distinct]


def _match(
    cl: Clusters, c: int, cand: np.ndarray, D: np.ndarray, now: np.ndarray
) -> np.ndarray | None:
    """(4,) candidate rows (into ``cand``) that cluster ``c`` clearly is, or None."""
    anchors = cl.anchors[c]
    seen = (anchors >= 0) & np.isfinite(now[np.maximum(anchors, 0)]).all(axis=1)
    if not seen.any():
        return None  # nothing says where it should be
    shape = cl.shape[c]
    quads = _quads(D, shape, SHAPE_MM * cl.mm + SHAPE_REL * shape)
    if len(quads) == 0:
        return None
    ref = cl.reference[cl.members[c]]  # (4, 3)
    pts = cand[quads]  # (Q, 4, 3)
    R, t = rigid_align(ref, pts)
    fit = np.einsum("qij,kj->qki", R, ref) + t[:, None]
    rms = np.sqrt(((fit - pts) ** 2).sum(axis=2).mean(axis=1))
    size = float(np.nanmax(shape))
    # p_anchor = where the anchor is now; |x_k - p_a| should stay near the reference's
    at = now[anchors[seen]]  # (A', 3)
    want = cl.anchor_d[c][:, seen]  # (4, A')
    got = np.linalg.norm(pts[:, :, None] - at[None, None], axis=3)  # (Q, 4, A')
    dev = np.abs(got - want)
    agree = (dev <= ANCHOR_MM * cl.mm + ANCHOR_REL * want).all(axis=1)  # (Q, A')
    ok = (rms <= FIT_MM * cl.mm + FIT_REL * size) & agree.any(axis=1)
    if not ok.any():
        return None
    # the agreeing anchors' mean deviation; fewer agreeing costs more
    mean_dev = (dev.mean(axis=1) * agree).sum(axis=1) / np.maximum(agree.sum(axis=1), 1)
    cost = (
        rms / (FIT_MM * cl.mm) + mean_dev / (ANCHOR_MM * cl.mm) + 1.0 / agree.sum(axis=1).clip(1)
    )
    cost = np.where(ok, cost, np.inf)
    best = int(np.argmin(cost))
    rest = np.delete(cost, best)
    if rest.size and rest.min() < CLEAR * cost[best] + 0.1:
        return None  # other points, or these in another order, match about as well
    return quads[best]


def find_lost_clusters(idx: np.ndarray, points: np.ndarray, clusters: Clusters) -> int:
    """Label, in place, the clusters none of whose markers is labeled (``idx`` (M,): the
    point of each marker, -1 where none) by their shape, on free points.

    Returns the number of clusters found.
    """
    lost = np.flatnonzero((idx[clusters.members] < 0).all(axis=1))
    if lost.size == 0 or len(points) < SIZE:
        return 0
    free = np.ones(len(points), dtype=bool)
    free[idx[idx >= 0]] = False
    rows = np.flatnonzero(free)
    if rows.size < SIZE:
        return 0
    cand = points[rows]
    D = np.linalg.norm(cand[:, None] - cand[None], axis=2)
    found = 0
    for c in lost:
        members = clusters.members[c]
        if (idx[members] >= 0).any():
            continue  # a cluster found before shares a marker with it
        now = np.full((len(idx), 3), np.nan)
        now[idx >= 0] = points[idx[idx >= 0]]
        got = _match(clusters, int(c), cand, D, now)
        if got is None:
            continue
        idx[members] = rows[got]
        D[got, :] = np.inf  # these points are taken
        D[:, got] = np.inf
        found += 1
    return found


def segments_by_shape(
    points: np.ndarray, reference: np.ndarray, groups: list[list[int]], mm: float
) -> np.ndarray:
    """(M,) the point of each marker of the rigid ``groups`` (marker indices, four or
    more each) found in one frame by their shape alone, -1 elsewhere.

    A group's first four markers with a reference pose are matched to four points
    whose six distances agree with the reference's (:data:`SHAPE_MM`,
    :data:`SHAPE_REL`) and that a proper rotation fits (:data:`FIT_MM`,
    :data:`FIT_REL`: the mirror image of four markers not in one plane fits none);
    only where no other four points, or these in another order, fit about as well
    (:data:`CLEAR`: four markers in one plane, a pelvis's, are taken where their
    distances tell left from right). Its other
    markers take the free point nearest where that fit carries them, within the shape
    tolerance. Nothing but the segment's own geometry is used: the skeleton's default
    pose may hold its joints anywhere.
    """
    idx = np.full(len(reference), -1, dtype=np.int64)
    if len(points) < SIZE:
        return idx
    D = np.linalg.norm(points[:, None] - points[None], axis=2)
    for group in groups:
        members = [m for m in group if np.isfinite(reference[m]).all()]
        if len(members) < SIZE:
            continue
        basis = _basis_first(members[:SIZE], reference)
        ref = reference[basis]
        shape = np.linalg.norm(ref[:, None] - ref[None], axis=2)
        quads = _quads(D, shape, SHAPE_MM * mm + SHAPE_REL * shape)
        if len(quads) == 0:
            continue
        R, t = rigid_align(ref, points[quads])  # p_now = R p_ref + t
        fit = np.einsum("qij,kj->qki", R, ref) + t[:, None]
        rms = np.sqrt(((fit - points[quads]) ** 2).sum(axis=2).mean(axis=1))
        order = np.argsort(rms)
        best = int(order[0])
        if rms[best] > FIT_MM * mm + FIT_REL * float(shape.max()):
            continue
        if len(order) > 1 and rms[order[1]] < CLEAR * rms[best] + 0.1 * mm:
            continue  # other points, or these in another order, fit about as well
        taken = quads[best]
        if np.isin(taken, idx).any():
            continue  # points another segment took
        idx[basis] = taken
        for m in members[SIZE:]:  # the rest where the fit carries them
            where = R[best] @ reference[m] + t[best]
            d = np.linalg.norm(points - where, axis=1)
            d[idx[idx >= 0]] = np.inf
            k = int(np.argmin(d))
            if d[k] <= SHAPE_MM * mm + SHAPE_REL * float(shape.max()):
                idx[m] = k
    return idx
