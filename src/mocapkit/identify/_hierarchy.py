"""Identification by parts, for a template learned on another subject.

A body template's link ranges are the subject's: on another body the whole-template search
finds no instance (every range is a little off, and widening them all explodes the
search). Its rigid groups (marker plates, clusters) are physical objects, the same on
every subject. So: find each plate alone (small searches, plate shapes taken a little
loosely), with each turn of it that fits as well; choose one match per group with the
links between plates taken loosely (relative ``stretch``), fewest wrongly long or short
links first; then complete the markers outside plates with the whole-template search
anchored on the plates, its other links scaled to the subject and widened by ``fine``.
"""

from __future__ import annotations

import copy
from itertools import permutations

import numpy as np

from mocapkit.identify._search import identify
from mocapkit.template.model import ABSOLUTE, Link, Template
from mocapkit.units import mm_per_unit

# Relative tolerance of plate shapes: markers sit on other holes, flexible plates bend
# round another limb
PLATE_STRETCH = 0.08
# ... but a group may hold a far marker of the same bone, whose distance to the plate is
# the subject's: no more slack than this
PLATE_SLACK_MM = 6.0
# A relabeling of a plate this much (RMS relative length error) worse than its best fit
# is another plate shape, not the same plate turned
TURN_MARGIN = 0.015
MIN_PLATE = 3  # a plate match of fewer markers fixes no pose and is ambiguous
MIN_VOLUME = 0.05  # of a regular tetrahedron: flatter plates have no reliable handedness
# subject scales are rounded to this step, well inside the completion's 10 % slack:
# frames of one subject then share a few completion templates (and compiled matchers)
SCALE_STEP = 0.05
TIE_WEIGHT = 1e-3
PLATE_INSTANCES = 3  # plates of one shape on a body (e.g. left and right, a spare)


def rigid_pairs(template: Template) -> np.ndarray:
    """(K,) bool: the links of ``template`` inside one of its rigid groups."""
    group = {n: g for g, names in enumerate(template.rigid_groups) for n in names}
    return np.array(
        [l.a in group and group[l.a] == group.get(l.b) for l in template.links], dtype=bool
    )


def stretched(template: Template, stretch: float, scale: float = 1.0) -> Template:
    """A copy whose links outside rigid groups accept from their length to ``scale``
    times it, and ``stretch`` (relative) more."""
    out = copy.deepcopy(template)
    for link, rigid in zip(out.links, rigid_pairs(template), strict=True):
        if not rigid:
            link.min = link.min * min(scale, 1.0) * (1.0 - stretch)
            link.max = link.max * max(scale, 1.0) * (1.0 + stretch)
    return out


def subject_scale(points: np.ndarray, found: np.ndarray, template: Template) -> float:
    """How much longer this subject's links outside rigid groups are than the template's
    (median over the links between found markers of length / mid-range), 1 if none."""
    ends = template.link_index
    keep = ~rigid_pairs(template) & (found[ends[:, 0]] >= 0) & (found[ends[:, 1]] >= 0)
    if not keep.any():
        return 1.0
    a, b = found[ends[keep, 0]], found[ends[keep, 1]]
    mid = np.array([0.5 * (l.min + l.max) for l, k in zip(template.links, keep, strict=True) if k])
    ratio = np.linalg.norm(points[a] - points[b], axis=1) / np.maximum(mid, 1e-9)
    # rounded (SCALE_STEP)
    return round(float(np.median(ratio)) / SCALE_STEP) * SCALE_STEP


def plate_template(template: Template, group: list[str]) -> Template:
    """The sub-template of one rigid group: its markers, links (ranges with the template's
    tolerance, then :data:`PLATE_STRETCH` relative, at most :data:`PLATE_SLACK_MM`) and
    reference pose."""
    idx = [template.index(n) for n in group]
    names = set(group)
    keep = [k for k, l in enumerate(template.links) if l.a in names and l.b in names]
    lo, hi = template.link_bounds()
    cap = PLATE_SLACK_MM / mm_per_unit(template.units)
    links = [
        Link(
            template.links[k].a,
            template.links[k].b,
            float(lo[k] - min(PLATE_STRETCH * lo[k], cap)),
            float(hi[k] + min(PLATE_STRETCH * hi[k], cap)),
            tolerance=0.0,
        )
        for k in keep
    ]
    ref = None if template.reference is None else template.reference[idx]
    if ref is not None and np.isnan(ref).any():
        ref = None
    # reference pairs not linked get the cap (the compiled search links every pair)
    return Template(
        name=group[0],
        markers=[copy.copy(template.markers[i]) for i in idx],
        links=links,
        tolerance=cap,
        tolerance_mode=ABSOLUTE,
        rigid_groups=[list(group)],
        reference=ref,
        units=template.units,
    )


def plate_templates(template: Template) -> list[tuple[np.ndarray, Template]]:
    """(marker positions in ``template``, sub-template) of each rigid group that can be
    found alone (at least :data:`MIN_PLATE` markers)."""
    return [
        (np.array([template.index(n) for n in g]), plate_template(template, g))
        for g in template.rigid_groups
        if len(g) >= MIN_PLATE
    ]


def plate_candidates(points: np.ndarray, plates, budget: int) -> list[list[np.ndarray]]:
    """Per plate, the point indices (G,) of each match (-1 where a marker is missing).

    Every relabeling of a match that fits the plate about as well as the best one (links
    in range, relative length error within :data:`TURN_MARGIN` of the best) is a
    candidate too: a rectangular plate turned half a turn fits almost as well, and only
    the links to the other plates tell which way it sits.
    """
    out = []
    for _, sub in plates:
        res = identify(
            points,
            [sub],
            instances=PLATE_INSTANCES,
            budget=budget,
            relax=None,
            ambiguity=None,
            mirror_check=False,
        )
        ends = sub.link_index
        lo, hi = sub.link_bounds()
        mid = np.array([0.5 * (l.min + l.max) for l in sub.links])
        cands = []
        for m in res.instances:
            if m.n_found < min(MIN_PLATE, sub.n_markers):
                continue
            fits = []
            for perm in _relabelings(m.indices):
                c = np.array(perm, dtype=np.int64)
                err = _shape_error(points, c, ends, lo, hi, mid)
                if err is not None and not _mirrored(points, c, sub.reference):
                    fits.append((err, perm, c))
            fits.sort(key=lambda f: f[:2])
            cands += [c for err, _, c in fits if err <= fits[0][0] + TURN_MARGIN]
        out.append(cands)
    return out


MAX_TURNED = 6  # plates up to this size are tried in every relabeling (6! = 720)


def _relabelings(indices: np.ndarray) -> set[tuple]:
    """The relabelings of a plate match tried for a turned plate: all of them for a small
    plate; for a larger one (its shape fixes its turn) the match as found, since all
    would be factorial (18 markers: 6.4e15)."""
    if len(indices) <= MAX_TURNED:
        return set(permutations(indices.tolist()))
    return {tuple(indices.tolist())}


def _shape_error(
    points: np.ndarray,
    c: np.ndarray,
    ends: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    mid: np.ndarray,
) -> float | None:
    """RMS relative length error of the plate labeled ``c`` (G,), None if a link is out
    of range."""
    a, b = c[ends[:, 0]], c[ends[:, 1]]
    both = (a >= 0) & (b >= 0)
    d = np.linalg.norm(points[a[both]] - points[b[both]], axis=1)
    if not ((d >= lo[both]) & (d <= hi[both])).all():
        return None
    return float(np.sqrt(np.mean(((d - mid[both]) / mid[both]) ** 2)))


def _mirrored(points: np.ndarray, c: np.ndarray, reference: np.ndarray | None) -> bool:
    """Whether the four found markers ``c`` (G,) are the mirror image of the reference.

    Flat plates tell nothing (noise flips their sign): their turn is left to the links.
    """
    if reference is None or (c >= 0).sum() < 4:
        return False
    k = np.flatnonzero(c >= 0)[:4]
    ref, got = reference[k], points[c[k]]
    v_ref = np.linalg.det(ref[1:] - ref[0])
    edge = np.mean([np.linalg.norm(ref[i] - ref[j]) for i in range(4) for j in range(i)])
    if abs(v_ref) < MIN_VOLUME * edge**3 / np.sqrt(2):
        return False
    return bool(np.sign(np.linalg.det(got[1:] - got[0])) != np.sign(v_ref))


def _between(template: Template, plates, stretch: float):
    """Links between two plates: (plate a, marker a, plate b, marker b, stretched lo, hi,
    own lo, hi) rows."""
    where = {}
    for p, (idx, _) in enumerate(plates):
        for k, m in enumerate(idx):
            where[int(m)] = (p, k)
    lo, hi = template.link_bounds()
    rows = []
    for (a, b), l, h in zip(template.link_index, lo, hi, strict=True):
        if int(a) in where and int(b) in where and where[int(a)][0] != where[int(b)][0]:
            rows.append(
                (*where[int(a)], *where[int(b)], l * (1 - stretch), h * (1 + stretch), l, h)
            )
    return rows


def assign_plates(
    points: np.ndarray, candidates: list[list[np.ndarray]], between, max_nodes: int = 20000
) -> list[int]:
    """Choose one candidate per plate (-1: none), points disjoint, every link between
    chosen plates in range; most markers, then the smallest summed relative error.

    Returns the chosen candidate of each plate.
    """
    n = len(candidates)
    links: list[list[tuple]] = [[] for _ in range(n)]
    for pa, ka, pb, kb, lo, hi, amin, amax in between:
        links[pa].append((ka, pb, kb, lo, hi, amin, amax))
        links[pb].append((kb, pa, ka, lo, hi, amin, amax))
    order = _linked_order(links, [len(c) for c in candidates])
    size = [max((int((c >= 0).sum()) for c in cands), default=0) for cands in candidates]
    rest = np.concatenate([np.cumsum([size[p] for p in order][::-1])[::-1], [0]])
    choice = [-1] * n
    best = {"score": (-1, 0.0), "choice": list(choice)}
    used: set[int] = set()
    nodes = 0

    def fits(p: int, c: np.ndarray) -> float | None:
        err = 0.0
        for k, q, kq, lo, hi, amin, amax in links[p]:
            if choice[q] < 0 or c[k] < 0:
                continue
            other = candidates[q][choice[q]][kq]
            if other < 0:
                continue
            d = float(np.linalg.norm(points[c[k]] - points[other]))
            if not lo <= d <= hi:
                return None
            # out of the template subject's own range, relative: the other subject's
            # body is bigger or smaller all over, a plate turned wrongly is off here;
            # ties go to the length nearest the middle of the range
            off = max(amin - d, d - amax, 0.0) + TIE_WEIGHT * abs(d - 0.5 * (amin + amax))
            err += off / amax
        return err

    def search(depth: int, found: int, err: float):
        nonlocal nodes
        nodes += 1
        if found + rest[depth] < best["score"][0] or nodes > max_nodes:
            return
        if depth == n:
            if (found, -err) > (best["score"][0], -best["score"][1]):
                best["score"], best["choice"] = (found, err), list(choice)
            return
        p = order[depth]
        for k, c in enumerate(candidates[p]):
            pts = {int(i) for i in c if i >= 0}
            if pts & used:
                continue
            e = fits(p, c)
            if e is None:
                continue
            choice[p] = k
            used.update(pts)
            search(depth + 1, found + len(pts), err + e)
            used.difference_update(pts)
            choice[p] = -1
        search(depth + 1, found, err)

    search(0, 0, 0.0)
    return best["choice"]


def _linked_order(links: list[list[tuple]], n_candidates: list[int]) -> list[int]:
    """Plates in search order: each next one the most linked to those before (ties: the
    fewest candidates), so that every choice is checked against the earlier ones."""
    n = len(links)
    left = set(range(n))
    order: list[int] = []
    while left:

        def key(p: int) -> tuple:
            near = sum(1 for row in links[p] if row[1] in order)
            return (-near, n_candidates[p], -len(links[p]), p)

        nxt = min(left, key=key)
        order.append(nxt)
        left.discard(nxt)
    return order


def identify_by_parts(
    points,
    template: Template,
    *,
    stretch: float = 0.25,
    fine: float = 0.1,
    budget: int = 20000,
    plates=None,
) -> np.ndarray:
    """Label one frame with a template of another subject (see the module docstring).

    Parameters
    ----------
    points : (N, 3) array_like
        One frame; rows with NaN are ignored.
    template : Template
        With rigid groups.
    stretch : float
        Relative extra length accepted on the links between plates (subjects differ).
    fine : float
        The same for the completion of the markers outside plates, once the links have
        been scaled to the subject (:func:`subject_scale` of the plates found).
    budget : int
        Search nodes of each plate search and of the completion.
    plates : optional
        :func:`plate_templates` of ``template``, when labeling many frames.

    Returns
    -------
    (M,) ndarray of int64
        Point index of each template marker, -1 where not found.
    """
    pts = np.asarray(points, dtype=np.float64)
    plates = plate_templates(template) if plates is None else plates
    out = np.full(template.n_markers, -1, dtype=np.int64)
    if not plates or len(pts) == 0:
        return out
    cands = plate_candidates(pts, plates, budget)
    choice = assign_plates(pts, cands, _between(template, plates, stretch))
    for (idx, _), cand, k in zip(plates, cands, choice, strict=True):
        if k >= 0:
            out[idx] = cand[k]
    if (out >= 0).sum() < MIN_PLATE:
        return np.full(template.n_markers, -1, dtype=np.int64)
    # Links scale with the body, but not all alike (a head is not taller than it is on a
    # smaller subject): each accepts from the template's lengths to the subject's.
    return complete(pts, stretched(template, fine, subject_scale(pts, out, template)), out, budget)


def complete(points: np.ndarray, template: Template, found: np.ndarray, budget: int) -> np.ndarray:
    """``found`` (M,) with markers added by the whole-template search anchored on it."""
    # any marker not found yet may be hidden: the anchors are the instance already (as
    # many as the template has, not the frame's count: anchors are never missing, so the
    # search is the same, and every frame reuses one compiled matcher)
    res = identify(
        points,
        [template],
        anchors=[(0, found)],
        budget=budget,
        relax=None,
        max_missing=template.n_markers,
    )
    if not res.instances:
        return found
    # the anchored search keeps the anchors; it only adds markers
    return np.where(found >= 0, found, res.instances[0].indices)
