"""The ambiguity check of a committed match (the C++ core mirrors it in ambiguity.cpp).

A wrong label is worse than a missing one: markers that an alternative assignment explains
(nearly) as well as the committed one are left unlabeled. Alternatives tried: two found
markers swapped, a found marker moved onto a free point, the point of a found marker read
as a marker not found, two pairs swapped together, two or three points passed around
among their markers and markers not found, and groups of four to six points relabeled
together (one hand traded with the other, the wrists hidden) (:func:`disambiguate`).
"""

from __future__ import annotations

from dataclasses import dataclass

from mocapkit.identify._compile import CompiledTemplate

MAX_GROUP = 6  # markers of a group swap (_group_swaps; kMaxGroup in the core)
GROUP_BUDGET = 2000  # labels tried per frame by _group_swaps (kGroupBudget)


@dataclass
class Limits:
    """Per-link lists of one compiled template (plain floats: the reference's speed)."""

    lo: list[float]
    hi: list[float]
    center: list[float]
    weight: list[float]
    support: list[int]
    ambiguity: float
    rigid: bool

    @classmethod
    def of(cls, ct: CompiledTemplate) -> Limits:
        return cls(
            ct.lo.tolist(),
            ct.hi.tolist(),
            ct.center.tolist(),
            ct.weight.tolist(),
            ct.support.tolist(),
            float(ct.ambiguity),
            bool(ct.mirror_strict),
        )


def _local(ct: Limits, adj, dist, idx, m: int, p: int, skip: int):
    """Links of marker ``m`` placed at ``p`` to the found markers of ``idx`` other than
    ``skip``: (all in range, count, sum of weighted squared residuals)."""
    row = dist[p]
    count, sse = 0, 0.0
    for l, n in adj[m]:
        q = idx[n]
        if q < 0 or n == skip:
            continue
        d = row[q]
        if d < ct.lo[l] or d > ct.hi[l]:
            return False, 0, 0.0
        r = (d - ct.center[l]) * ct.weight[l]
        sse += r * r
        count += 1
    return True, count, sse


def disambiguate(
    ct: Limits, adj, dist, idx: list[int], fixed: list[int], free: list[bool]
) -> list[int]:
    """Markers of the assignment ``idx`` that an alternative explains (nearly) as well.

    Tried: swapping two found markers ``a`` and ``b``, moving a found marker onto a free
    point, reading the point of a found marker as a marker not found, two pairs swapped
    together (:func:`_double_swaps`), two or three points relabeled together
    (:func:`_relabels`) and groups of 4 to ``MAX_GROUP`` relabeled together
    (:func:`_group_swaps`, within ``GROUP_BUDGET`` tries per call). An alternative
    counts when every changed link stays in range, each moved marker keeps its support,
    and the changed links' weighted squared residual grows by at most ``ct.ambiguity``
    per link (compared as means for a relabeling, whose links differ; negative: no
    check). Anchored markers (``fixed``) are
    never ambiguous. Markers then left with fewer than their support of links to the
    others are dropped too. Returns the markers to unlabel, in order.
    """
    m_total, margin = len(idx), ct.ambiguity
    if margin < 0:
        return []
    sup = ct.support
    found = [m for m in range(m_total) if idx[m] >= 0 and fixed[m] < 0]
    amb = [False] * m_total
    for ia, a in enumerate(found):
        pa = idx[a]
        for b in found[ia + 1 :]:
            if amb[a] and amb[b]:
                continue
            pb = idx[b]
            ok1, n1, s1 = _local(ct, adj, dist, idx, a, pb, b)
            if not ok1 or n1 < sup[a]:
                continue
            ok2, n2, s2 = _local(ct, adj, dist, idx, b, pa, a)
            if not ok2 or n2 < sup[b]:
                continue
            # the a-b link keeps its length under the swap: it is left out of both sides
            s0 = _local(ct, adj, dist, idx, a, pa, b)[2] + _local(ct, adj, dist, idx, b, pb, a)[2]
            if (s1 + s2) - s0 <= margin * (n1 + n2):
                amb[a] = amb[b] = True
        if amb[a]:
            continue
        _, n0, s0 = _local(ct, adj, dist, idx, a, pa, -1)
        for q in range(len(free)):
            if not free[q]:
                continue
            ok1, n1, s1 = _local(ct, adj, dist, idx, a, q, -1)
            if ok1 and n1 >= sup[a] and s1 - s0 <= margin * n1:
                amb[a] = True
                break
        if amb[a] or n0 == 0:
            continue
        for b in range(m_total):  # the point of a read as a marker not found
            if idx[b] >= 0:
                continue
            ok1, n1, s1 = _local(ct, adj, dist, idx, b, pa, a)
            if ok1 and n1 >= sup[b] and s1 / n1 - s0 / n0 <= margin:
                amb[a] = True
                break
    # Not on a rigid template: all its pairs are links, and (ab)(cd) of a flat board is a
    # near-rotation that the residual of the best match does tell apart.
    if not ct.rigid:
        _double_swaps(ct, adj, dist, idx, found, amb, margin)
        viable = _viable(ct, adj, dist, idx, fixed, found)
        _relabels(ct, adj, dist, idx, found, amb, margin, viable)
        _group_swaps(ct, adj, dist, idx, fixed, found, amb, margin, viable)
    if not any(amb):
        return []
    keep = [-1 if amb[m] else idx[m] for m in range(m_total)]
    changed = True
    while changed:  # a marker that lost its support is no longer identified either
        changed = False
        for m in range(m_total):
            if keep[m] < 0 or fixed[m] >= 0:
                continue
            if sum(1 for _, n in adj[m] if keep[n] >= 0) < sup[m]:
                keep[m] = -1
                changed = True
    return [m for m in range(m_total) if keep[m] < 0 and idx[m] >= 0]


def _broken(ct: Limits, adj, dist, idx, m: int, p: int, skip: int, out: list[int]) -> None:
    """Append to ``out`` the found markers (other than ``skip``) whose link to ``m`` placed
    at ``p`` is out of range, stopping once ``out`` holds 3."""
    row = dist[p]
    for l, n in adj[m]:
        q = idx[n]
        if q < 0 or n == skip or n in out:
            continue
        if row[q] < ct.lo[l] or row[q] > ct.hi[l]:
            out.append(n)
            if len(out) > 2:
                return


def _moved(ct: Limits, adj, dist, idx, moves) -> tuple[bool, int, float]:
    """Whether moving markers to new points (``moves``: (marker, point)) keeps all their
    links to found markers in range and their support; the links changed and the growth
    of their weighted squared residual."""
    new = list(idx)
    for m, p in moves:
        new[m] = p
    moved = [m for m, _ in moves]
    n_links, sse_new, sse_old = 0, 0.0, 0.0
    for m, _ in moves:
        count = 0
        for l, o in adj[m]:
            if new[o] < 0:
                continue
            d = dist[new[m]][new[o]]
            if d < ct.lo[l] or d > ct.hi[l]:
                return False, 0, 0.0
            count += 1
            if o in moved and o < m:  # a link between two moved markers counts once
                continue
            r = (d - ct.center[l]) * ct.weight[l]
            r0 = (dist[idx[m]][idx[o]] - ct.center[l]) * ct.weight[l]
            sse_new += r * r
            sse_old += r0 * r0
            n_links += 1
        if count < ct.support[m]:
            return False, 0, 0.0
    return True, n_links, sse_new - sse_old


def _double_swaps(
    ct: Limits, adj, dist, idx, found: list[int], amb: list[bool], margin: float
) -> None:
    """Two pairs swapped together (a head's four markers, left for right): each swap alone
    breaks exactly the links to the other pair. Marks the four as ambiguous when the
    double swap fits within ``margin``."""
    fails: dict[tuple[int, int], tuple[int, int]] = {}
    pairs = []
    for ia, a in enumerate(found):
        for b in found[ia + 1 :]:
            if amb[a] or amb[b]:
                continue
            f: list[int] = []
            _broken(ct, adj, dist, idx, a, idx[b], b, f)
            if len(f) <= 2:
                _broken(ct, adj, dist, idx, b, idx[a], a, f)
            if len(f) == 2:
                fails[(a, b)] = (min(f), max(f))
                pairs.append((a, b))
    for a, b in pairs:
        c, d = fails[(a, b)]
        if a > c or fails.get((c, d)) != (a, b):
            continue
        ok, n_links, grow = _moved(
            ct, adj, dist, idx, [(a, idx[b]), (b, idx[a]), (c, idx[d]), (d, idx[c])]
        )
        if ok and grow <= margin * n_links:
            amb[a] = amb[b] = amb[c] = amb[d] = True


def _viable(ct: Limits, adj, dist, idx, fixed, found: list[int]):
    """Per found marker ``a``: the labels ``x`` its point could take instead (another found
    marker, or a marker not found and not anchored) with at most 2 found markers whose link
    to ``x`` would then be out of range: ``[(x, broken)]`` in label order."""
    m_total = len(idx)
    labels = [x for x in range(m_total) if fixed[x] < 0]
    out = {}
    for a in found:
        row = dist[idx[a]]
        viable = []
        for x in labels:
            if x == a:
                continue
            broken: list[int] = []
            for l, o in adj[x]:
                q = idx[o]
                if q < 0 or o == a or o == x:
                    continue
                if row[q] < ct.lo[l] or row[q] > ct.hi[l]:
                    broken.append(o)
                    if len(broken) > 2:
                        break
            if len(broken) <= 2:
                viable.append((x, broken))
        out[a] = viable
    return out


def _relabels(
    ct: Limits, adj, dist, idx, found: list[int], amb: list[bool], margin: float, viable
) -> None:
    """Two or three found markers whose points are passed around among them and markers not
    found (a hand's markers shifted along the arm, a head seen mirrored, with one of them
    hidden): each such set ``S`` comes from a point that another label fits but for links
    to at most two other found markers, which join ``S``. Every point of ``S`` takes a new
    label, every changed link stays in range, every relabeled marker keeps its support,
    and the mean weighted squared residual of the changed links grows by at most
    ``margin``: then the markers of ``S`` are ambiguous."""
    is_found = [False] * len(idx)
    for m in found:
        is_found[m] = True
    sets = set()
    for a in found:
        for x, broken in viable[a]:
            base = {a, *broken}
            if is_found[x]:
                base.add(x)
            if len(base) > 3:
                continue
            if len(base) >= 2:
                sets.add(tuple(sorted(base)))
            if len(base) <= 2:
                for b in sorted(base):
                    for _, c in adj[b]:
                        if is_found[c] and c not in base:
                            sets.add(tuple(sorted(base | {c})))
    for group in sorted(sets):
        if all(amb[m] for m in group):
            continue
        if _relabeled(ct, adj, dist, idx, group, viable, margin):
            for m in group:
                amb[m] = True


def _relabeled(ct: Limits, adj, dist, idx, group: tuple, viable, margin: float) -> bool:
    """Whether the points of ``group`` can all take new labels (see :func:`_relabels`)."""
    inside = set(group)
    options = []
    for a in group:  # an anchored marker has no options: its point never moves
        opts = [
            x
            for x, broken in viable.get(a, ())
            if all(o in inside for o in broken) and (idx[x] < 0 or x in inside)
        ]
        if not opts:
            return False
        options.append(opts)
    sse0, n0 = _group_sse(ct, adj, dist, idx, group)
    new = list(idx)
    for a in group:
        new[a] = -1
    return _relabel_step(ct, adj, dist, idx, group, options, new, 0, [], sse0, n0, margin)


def _relabel_step(
    ct: Limits,
    adj,
    dist,
    idx,
    group,
    options,
    new,
    k: int,
    placed: list,
    sse0: float,
    n0: int,
    margin: float,
) -> bool:
    if k == len(group):
        return _relabel_fits(ct, adj, dist, new, placed, sse0, n0, margin)
    p = idx[group[k]]
    for x in options[k]:
        if new[x] >= 0 or not _placeable(ct, adj, dist, new, placed, x, p):
            continue
        new[x] = p
        placed.append(x)
        if _relabel_step(ct, adj, dist, idx, group, options, new, k + 1, placed, sse0, n0, margin):
            return True
        placed.pop()
        new[x] = -1
    return False


def _group_sse(ct: Limits, adj, dist, idx, group) -> tuple[float, int]:
    """Current weighted squared residual and count of the links that a relabeling of
    ``group`` changes: those of the group's markers."""
    inside = set(group)
    sse0, n0 = 0.0, 0
    for a in group:
        for l, o in adj[a]:
            if idx[o] < 0 or (o in inside and o < a):
                continue
            r = (dist[idx[a]][idx[o]] - ct.center[l]) * ct.weight[l]
            sse0 += r * r
            n0 += 1
    return sse0, n0


def _placeable(ct: Limits, adj, dist, new, placed: list, x: int, p: int) -> bool:
    """Whether label ``x`` at point ``p`` keeps its links to the labels placed so far in
    range."""
    row = dist[p]
    for l, o in adj[x]:
        if o in placed and (row[new[o]] < ct.lo[l] or row[new[o]] > ct.hi[l]):
            return False
    return True


def _relabel_fits(
    ct: Limits, adj, dist, new, placed: list, sse0: float, n0: int, margin: float
) -> bool:
    """A complete relabeling (labels ``placed`` at their points in ``new``): every
    relabeled marker keeps its support and the mean weighted squared residual of the
    changed links grows by at most ``margin``."""
    sse1, n1 = 0.0, 0
    for x in placed:
        count = 0
        for l, o in adj[x]:
            q = new[o]
            if q < 0:
                continue
            count += 1
            if o in placed and o < x:
                continue
            r = (dist[new[x]][q] - ct.center[l]) * ct.weight[l]
            sse1 += r * r
            n1 += 1
        if count < ct.support[x]:
            return False
    return n0 > 0 and n1 > 0 and sse1 / n1 - sse0 / n0 <= margin


def _group_swaps(
    ct: Limits, adj, dist, idx, fixed, found: list[int], amb: list[bool], margin: float, viable
) -> None:
    """Groups of 4 to ``MAX_GROUP`` found markers whose points all take new labels
    together (a hand's markers traded with the other hand's, the wrists hidden: each hand
    fits every link to the rest of the body). Grown from each found marker by a bounded
    depth-first search (:class:`_Groups`); a group that passes the test of
    :func:`_relabels` is ambiguous."""
    groups = _Groups(ct, adj, dist, idx, fixed, viable, margin)
    for a in found:
        if amb[a] or groups.nodes >= GROUP_BUDGET:
            continue
        group = groups.grow(a)
        if group:
            for m in group:
                amb[m] = True


class _Groups:
    """The search of :func:`_group_swaps` (``group_swaps`` in the core).

    Members join in order; each takes a label its point fits (:func:`_viable`). A label
    held by a found marker pulls that marker in, and so do the found markers whose links
    to the label would break: their points must move too. Tries (one per label tried) are
    counted against ``GROUP_BUDGET`` over the whole frame.
    """

    def __init__(self, ct: Limits, adj, dist, idx, fixed, viable, margin: float):
        self.ct, self.adj, self.dist, self.idx, self.fixed = ct, adj, dist, idx, fixed
        self.viable, self.margin, self.nodes = viable, margin, 0
        self.new = list(idx)
        self.group: list[int] = []
        self.placed: list[int] = []

    def grow(self, a: int) -> list[int]:
        self.group, self.placed = [a], []
        self.new = list(self.idx)
        self.new[a] = -1
        return list(self.group) if self._step(0) else []

    def _join(self, members: list[int]) -> list[int]:
        joined = []
        for m in members:
            if m not in self.group:
                self.group.append(m)
                self.new[m] = -1  # its point moves (the label is free until retaken)
                joined.append(m)
        return joined

    def _step(self, k: int) -> bool:
        group = self.group
        if k == len(group):
            if len(group) < 4:  # smaller sets are _relabels's
                return False
            sse0, n0 = _group_sse(self.ct, self.adj, self.dist, self.idx, group)
            return _relabel_fits(
                self.ct, self.adj, self.dist, self.new, self.placed, sse0, n0, self.margin
            )
        p = self.idx[group[k]]
        for x, broken in self.viable[group[k]]:
            if self.nodes >= GROUP_BUDGET:
                return False
            self.nodes += 1
            if x in self.placed:
                continue
            pulled = ([x] if self.idx[x] >= 0 else []) + broken
            if (
                any(self.fixed[m] >= 0 for m in pulled)  # anchored points never move
                or len(set(group) | set(pulled)) > MAX_GROUP
            ):
                continue
            joined = self._join(pulled)
            if _placeable(self.ct, self.adj, self.dist, self.new, self.placed, x, p):
                self.new[x] = p
                self.placed.append(x)
                if self._step(k + 1):
                    return True
                self.placed.pop()
                self.new[x] = -1
            for m in reversed(joined):
                group.pop()
                self.new[m] = self.idx[m]
        return False
