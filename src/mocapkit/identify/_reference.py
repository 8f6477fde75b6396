"""Pure Python reference of the single-frame search; the C++ core mirrors it line by line.

Per template (seed paper, Algorithm 1):

1. all point pairs sorted by length, candidate edges per link by binary search
   (:func:`mocapkit.pairs.candidate_pairs_reference`);
2. candidate points per marker: points with a candidate edge for ``need[m]`` of its links
   (the seed's intersection over all links when no marker may be missing);
3. depth-first search, most constrained marker first: at each depth the undecided marker
   with the fewest free candidates consistent with its placed neighbours (ties: more
   placed neighbours, then lower index; the template order starts each connected part).
   A marker with a placed neighbour only tries that neighbour's partners along the
   candidate edges of their link (the seed's edge refinement, done lazily), and a point
   is kept only when every link to an already placed marker has a length in range; a
   marker may also be declared missing.

Beyond the seed:

* best, not first: most markers found, then the smallest RMS length residual; ties keep
  the first in search order, so the result is deterministic;
* iterative deepening on the number of missing markers (0, 1, ... ``max_missing``), with
  forward checking (a neighbour left without a consistent candidate is "dead" and counts
  as missing in the bound) and a residual bound within a level; declaring a marker
  missing although a point fits it ("chosen") is capped, the cap growing only while
  nothing is found, which keeps frames with ghosts and occlusions polynomial;
* every found marker needs ``support[m]`` consistent links to other found markers (a
  marker that can no longer reach it is missing at once);
* a leaf whose signed quadruple volumes mostly disagree with the reference pose is a
  mirror image and is rejected;
* a node budget per frame (each point tried and each "missing" is a node);
* ambiguity: when a committed match has an alternative nearly as good (two found markers
  swapped, a marker moved onto a free point or read as a marker not found, two pairs
  swapped together on a non-rigid template), those markers are left unlabeled and the
  instance is flagged, since a wrong label is worse than a missing one
  (:func:`disambiguate`).

Templates and instances are assigned jointly, best first: each template's best match on
the free points is computed, the overall best (fewest missing markers, then residual,
then template order) is committed, and only the matches that lost a point are searched
again. A board therefore cannot take another board's points just by being listed first.
A second, more tolerant pass then looks for the instances still missing among the points
the first pass left, so a slightly deformed board is found without letting loose
tolerances pull points away from well-fitting ones.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from mocapkit.identify._compile import CompiledTemplate
from mocapkit.pairs import candidate_pairs_reference

# flag bits shared with the C++ core
PARTIAL, MIRRORED, ANCHORED, BUDGET, RELAXED, AMBIGUOUS = 1, 2, 4, 8, 16, 32
MAX_CHOSEN_MISSES = 1  # shared with the core (kMaxChosenMisses)


@dataclass
class RawInstance:
    template: int
    instance: int
    indices: np.ndarray  # (M,) int64 point per marker, -1 when absent
    residual: float
    n_found: int
    flags: int


@dataclass
class RawFrame:
    instances: list[RawInstance]
    flags: int
    nodes: int


class _Budget:
    """Search nodes left in this frame; every point tried and every 'missing' is a node."""

    def __init__(self, limit: int):
        self.limit, self.nodes, self.exhausted = limit, 0, False

    def take(self) -> bool:
        if self.nodes >= self.limit:
            self.exhausted = True
            return False
        self.nodes += 1
        return True


def _signed_volume(p, a, b, c, d) -> float:
    # det[b - a, c - a, d - a], written out in the order the core uses
    ux, uy, uz = p[b][0] - p[a][0], p[b][1] - p[a][1], p[b][2] - p[a][2]
    vx, vy, vz = p[c][0] - p[a][0], p[c][1] - p[a][1], p[c][2] - p[a][2]
    wx, wy, wz = p[d][0] - p[a][0], p[d][1] - p[a][1], p[d][2] - p[a][2]
    return ux * (vy * wz - vz * wy) - uy * (vx * wz - vz * wx) + uz * (vx * wy - vy * wx)


def adjacency(ct: CompiledTemplate) -> list[list[tuple[int, int]]]:
    """Per marker, ``(link, other marker)`` in increasing link order."""
    adj: list[list[tuple[int, int]]] = [[] for _ in range(ct.n_markers)]
    for l, (a, b) in enumerate(zip(ct.link_a.tolist(), ct.link_b.tolist(), strict=True)):
        adj[a].append((l, b))
        adj[b].append((l, a))
    return adj


class _Search:
    """Best assignment of one template instance on the free points."""

    def __init__(self, ct, adj, dist, points, cand, partners, fixed, used, budget,
                 mirror_check):
        m = ct.n_markers
        self.ct, self.adj, self.dist, self.points = ct, adj, dist, points
        self.lo, self.hi, self.center = ct.lo.tolist(), ct.hi.tolist(), ct.center.tolist()
        self.weight = ct.weight.tolist()
        self.req = ct.support.tolist()
        self.fixed = fixed
        self.n_fixed = sum(1 for p in fixed if p >= 0)
        # anchored markers first, then the template order
        order = ct.order.tolist()
        self.order = [k for k in order if fixed[k] >= 0] + [k for k in order if fixed[k] < 0]
        self.cand = [[p for p in c if not used[p]] for c in cand]
        self.is_cand = [set(c) for c in self.cand]
        self.partners = partners
        self.max_missing = m - self.n_fixed if self.n_fixed else ct.max_missing
        self.limit = self.max_missing
        self.cap = MAX_CHOSEN_MISSES
        self.quads = [tuple(q) for q in ct.quads.tolist()]
        self.quad_sign = ct.quad_sign.tolist()
        self.mirror_check = mirror_check
        self.budget = budget
        self.assign = [-1] * m
        self.support = [0] * m
        self.taken: set[int] = set()
        self.flags = 0
        self.best: list[int] | None = None
        self.best_found, self.best_misses, self.best_rms = 0, 0, 0.0
        # Forward checking: a marker is dead when no free candidate is consistent with its
        # placed neighbours; dead markers will be missing, which bounds the search.
        self.missing = [False] * m
        self.dead = [fixed[k] < 0 and not self.cand[k] for k in range(m)]
        self.n_dead = sum(self.dead)
        self.n_links = ct.link_a.size
        self.lost = 0  # links with a missing end: they will not count in the residual

    def run(self):
        # two Python frames per marker deep; bodies of a few hundred markers need more
        sys.setrecursionlimit(max(sys.getrecursionlimit(), 4 * self.ct.n_markers + 200))
        # Iterative deepening on the number of missing markers: the first limit with a
        # leaf gives the most markers found, and the tight bound keeps wrong early choices
        # from spawning every combination of misses.
        # Misses by choice (a point fits but the marker is declared missing) are capped;
        # the cap only grows when no assignment exists under it.
        for cap in range(MAX_CHOSEN_MISSES, max(self.max_missing, MAX_CHOSEN_MISSES) + 1):
            self.cap = cap
            for limit in range(self.max_missing + 1):
                self.limit = limit
                self._visit(0, 0, 0, 0.0, 0)
                if self.best is not None or self.budget.exhausted:
                    break
            if self.best is not None or self.budget.exhausted:
                break
        if self.budget.exhausted:
            self.flags |= BUDGET
        return self.best

    def _pruned(self, misses: int, sse: float) -> bool:
        bound = misses + self.n_dead  # markers that will be missing, at least
        if bound > self.limit:
            return True
        if self.best is None:
            return False
        if bound > self.best_misses:
            return True
        # Every leaf of this level has as many misses as the best (fewer were ruled out at
        # lower levels), so only a smaller RMS could win; the leaf keeps at most
        # n_links - lost links and its squared residuals only grow.
        nl_most = self.n_links - self.lost
        return nl_most > 0 and math.sqrt(sse / nl_most) > self.best_rms

    def _visit(self, k: int, misses: int, chosen: int, sse: float, nl: int) -> None:
        if self.budget.exhausted or self._pruned(misses, sse):
            return
        if k == len(self.order):
            self._leaf(misses, sse, nl)
            return
        m = self._next(k)
        if self.fixed[m] >= 0:
            if self.budget.take():
                p = self.fixed[m]
                _, sse2, nl2 = self._links(m, p, sse, nl, check=False)
                self._place(k, m, p, misses, chosen, sse2, nl2)
            return
        placed_any = False
        # a marker that can no longer reach its support is missing, not a choice
        if not self.dead[m] and self._potential(m) >= self.req[m]:
            for p in self._options(m):
                if not self.budget.take():
                    return
                if p in self.taken:
                    continue
                ok, sse2, nl2 = self._links(m, p, sse, nl, check=True)
                if ok:
                    placed_any = True
                    self._place(k, m, p, misses, chosen, sse2, nl2)
        # Declaring a marker missing although a point fits it is a choice; at most
        # ``cap`` per instance keep the search polynomial. Forced misses (no consistent
        # point) are free.
        if placed_any and chosen >= self.cap:
            return
        if misses < self.limit and (self.best is None or misses < self.best_misses):
            if self.budget.take():
                self._skip(k, m, misses, chosen + placed_any, sse, nl)

    def _next(self, k: int) -> int:
        """The marker to decide at depth ``k``: anchored markers first; then, most
        constrained first, the undecided marker with the fewest free candidates consistent
        with its placed neighbours (a dead one has none; ties: more placed neighbours, then
        lower index); when none has a placed neighbour, the first undecided one in the
        template order."""
        if k < self.n_fixed:
            return self.order[k]
        pick, fewest, most = -1, 0, 0
        for m in range(self.ct.n_markers):
            if self.assign[m] >= 0 or self.missing[m]:
                continue
            if self.dead[m]:
                return m  # nothing fits: the lowest index with no candidate
            linked = sum(1 for _, n in self.adj[m] if self.assign[n] >= 0)
            if not linked:
                continue
            count = 0
            for q in self._options(m):
                if q not in self.taken and self._consistent(m, q):
                    count += 1
                    if pick >= 0 and count > fewest:
                        break  # cannot beat the earlier pick
            if pick < 0 or count < fewest or (count == fewest and linked > most):
                pick, fewest, most = m, count, linked
                if count == 0:
                    return m
        if pick >= 0:
            return pick
        return next(m for m in self.order if self.assign[m] < 0 and not self.missing[m])

    def _links(self, m: int, p: int, sse: float, nl: int, check: bool):
        """Check the links of ``m`` to placed markers; accumulate their squared residuals."""
        row = self.dist[p]
        for l, n in self.adj[m]:
            q = self.assign[n]
            if q < 0:
                continue
            d = row[q]
            if check and (d < self.lo[l] or d > self.hi[l]):
                return False, sse, nl
            r = (d - self.center[l]) * self.weight[l]
            sse += r * r
            nl += 1
        return True, sse, nl

    def _options(self, m: int) -> list[int]:
        """Candidates of ``m`` worth trying: the partners, along the placed link with the
        fewest, of its placed neighbour (the seed's candidate edges, by length)."""
        shortest = None
        for l, n in self.adj[m]:
            q = self.assign[n]
            if q >= 0:
                lst = self.partners[l].get(q, ())
                if shortest is None or len(lst) < len(shortest):
                    shortest = lst
        if shortest is None:
            return self.cand[m]
        return [p for p in shortest if p in self.is_cand[m]]

    def _potential(self, m: int) -> int:
        """Links of ``m`` that may still be consistent: to markers not missing nor dead."""
        return sum(1 for _, n in self.adj[m] if not self.missing[n] and not self.dead[n])

    def _doomed(self, markers) -> bool:
        """Whether a placed neighbour of ``markers`` can no longer reach its support."""
        for m in markers:
            for _, n in self.adj[m]:
                if (self.assign[n] >= 0 and self.fixed[n] < 0
                        and self._potential(n) < self.req[n]):
                    return True
        return False

    def _consistent(self, n: int, q: int) -> bool:
        row = self.dist[q]
        for l, other in self.adj[n]:
            q2 = self.assign[other]
            if q2 >= 0 and (row[q2] < self.lo[l] or row[q2] > self.hi[l]):
                return False
        return True

    def _forward(self, m: int) -> list[int]:
        """Mark the unplaced neighbours of ``m`` left without a consistent candidate."""
        newly = []
        for _, n in self.adj[m]:
            if (self.assign[n] >= 0 or self.missing[n] or self.dead[n]
                    or self.fixed[n] >= 0):
                continue
            if not any(q not in self.taken and self._consistent(n, q)
                       for q in self._options(n)):
                self.dead[n] = True
                newly.append(n)
        self.n_dead += len(newly)
        return newly

    def _place(self, k, m, p, misses, chosen, sse, nl) -> None:
        self.assign[m] = p
        self.taken.add(p)
        for _, n in self.adj[m]:
            if self.assign[n] >= 0 and n != m:
                self.support[m] += 1
                self.support[n] += 1
        newly = self._forward(m)
        if not self._doomed(newly):
            self._visit(k + 1, misses, chosen, sse, nl)
        for n in newly:
            self.dead[n] = False
        self.n_dead -= len(newly)
        for _, n in self.adj[m]:
            if self.assign[n] >= 0 and n != m:
                self.support[m] -= 1
                self.support[n] -= 1
        self.taken.discard(p)
        self.assign[m] = -1

    def _skip(self, k, m, misses, chosen, sse, nl) -> None:
        """Declare ``m`` missing (a dead marker moves from the bound into ``misses``)."""
        was_dead = self.dead[m]
        self.n_dead -= was_dead
        lost = sum(1 for _, n in self.adj[m] if not self.missing[n])
        self.missing[m] = True
        self.lost += lost
        if not self._doomed((m,)):
            self._visit(k + 1, misses + 1, chosen, sse, nl)
        self.missing[m] = False
        self.lost -= lost
        self.n_dead += was_dead

    def _leaf(self, misses: int, sse: float, nl: int) -> None:
        m_total = self.ct.n_markers
        for m in range(m_total):
            if self.assign[m] >= 0 and self.fixed[m] < 0 and self.support[m] < self.req[m]:
                return
        n_found = m_total - misses
        if self.n_fixed == 0 and n_found < min(3, m_total):
            return
        rms = math.sqrt(sse / nl) if nl > 0 else 0.0
        if self.best is not None and not (
                n_found > self.best_found or (n_found == self.best_found and rms < self.best_rms)):
            return
        if self.mirror_check and self._mirrored():
            self.flags |= MIRRORED
            return
        self.best = list(self.assign)
        self.best_found, self.best_misses, self.best_rms = n_found, misses, rms

    def _mirrored(self) -> bool:
        """Most complete quadruples flip sign (a tie too, on a rigid template, where having
        none complete also rejects: a partial mirror image must not slip through)."""
        if not self.quads:
            return False
        agree = flip = 0
        for (a, b, c, d), s in zip(self.quads, self.quad_sign, strict=True):
            pa, pb, pc, pd = self.assign[a], self.assign[b], self.assign[c], self.assign[d]
            if pa < 0 or pb < 0 or pc < 0 or pd < 0:
                continue
            v = _signed_volume(self.points, pa, pb, pc, pd)
            if v == 0.0:
                continue
            if (v > 0.0) == (s > 0):
                agree += 1
            else:
                flip += 1
        return flip >= agree if self.ct.mirror_strict else flip > agree


@dataclass
class _Limits:
    """Per-link lists of one compiled template (plain floats: the reference's speed)."""

    lo: list[float]
    hi: list[float]
    center: list[float]
    weight: list[float]
    support: list[int]
    ambiguity: float
    rigid: bool

    @classmethod
    def of(cls, ct: CompiledTemplate) -> _Limits:
        return cls(ct.lo.tolist(), ct.hi.tolist(), ct.center.tolist(), ct.weight.tolist(),
                   ct.support.tolist(), float(ct.ambiguity), bool(ct.mirror_strict))


def _local(ct: _Limits, adj, dist, idx, m: int, p: int, skip: int):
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


def disambiguate(ct: _Limits, adj, dist, idx: list[int], fixed: list[int],
                 free: list[bool]) -> list[int]:
    """Markers of the assignment ``idx`` that an alternative explains (nearly) as well.

    Tried: swapping two found markers ``a`` and ``b``, moving a found marker onto a free
    point, reading the point of a found marker as a marker not found, and two pairs
    swapped together (:func:`_double_swaps`). An alternative counts when every changed
    link stays in range, each moved marker keeps its support, and the changed links'
    weighted squared residual grows by at most ``ct.ambiguity`` per link (compared as
    means for a relabeling, whose links differ; negative: no check). Anchored markers
    (``fixed``) are never ambiguous. Markers then left with fewer than their support of
    links to the others are dropped too. Returns the markers to unlabel, in order.
    """
    m_total, margin = len(idx), ct.ambiguity
    if margin < 0:
        return []
    sup = ct.support
    found = [m for m in range(m_total) if idx[m] >= 0 and fixed[m] < 0]
    amb = [False] * m_total
    for ia, a in enumerate(found):
        pa = idx[a]
        for b in found[ia + 1:]:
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


def _broken(ct: _Limits, adj, dist, idx, m: int, p: int, skip: int, out: list[int]) -> None:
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


def _moved(ct: _Limits, adj, dist, idx, moves) -> tuple[bool, int, float]:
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


def _double_swaps(ct: _Limits, adj, dist, idx, found: list[int], amb: list[bool],
                  margin: float) -> None:
    """Two pairs swapped together (a head's four markers, left for right): each swap alone
    breaks exactly the links to the other pair. Marks the four as ambiguous when the
    double swap fits within ``margin``."""
    fails: dict[tuple[int, int], tuple[int, int]] = {}
    pairs = []
    for ia, a in enumerate(found):
        for b in found[ia + 1:]:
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
        ok, n_links, grow = _moved(ct, adj, dist, idx,
                                   [(a, idx[b]), (b, idx[a]), (c, idx[d]), (d, idx[c])])
        if ok and grow <= margin * n_links:
            amb[a] = amb[b] = amb[c] = amb[d] = True


def _candidates(ct: CompiledTemplate, cp, first_link: int, n: int):
    """Points with a candidate edge for at least ``need[m]`` links of marker ``m``, and per
    link the partners of each point along its candidate edges (in edge order: by length,
    then pair index)."""
    count = np.zeros((ct.n_markers, n), dtype=np.int64)
    partners = []
    for l in range(ct.link_a.size):
        rows = cp.of(first_link + l)
        i, j = cp.pairs.i[rows].tolist(), cp.pairs.j[rows].tolist()
        ends = np.unique(np.array(i + j, dtype=np.int64))
        count[ct.link_a[l], ends] += 1
        count[ct.link_b[l], ends] += 1
        table: dict[int, list[int]] = {}
        for a, b in zip(i, j, strict=True):
            table.setdefault(a, []).append(b)
            table.setdefault(b, []).append(a)
        partners.append(table)
    cand = [np.flatnonzero(count[m] >= ct.need[m]).tolist() for m in range(ct.n_markers)]
    return cand, partners


def identify_frame_reference(cts: list[CompiledTemplate], quotas: list[int],
                             points: np.ndarray, usable: np.ndarray,
                             anchors: list[tuple[int, np.ndarray]], budget: int,
                             mirror_check: bool) -> RawFrame:
    """Joint identification of one frame; see the module docstring.

    Parameters
    ----------
    cts : list of CompiledTemplate
        ``P * T`` entries: pass ``p`` of template ``t`` is ``cts[p * T + t]``. Each pass
        only sees the points the earlier ones left (later passes are more tolerant).
    quotas : list of int
        Most instances of each of the ``T`` templates.
    points : (N, 3) ndarray
    usable : (N,) bool ndarray
        Finite points the search may use.
    anchors : list of (int, (M,) int ndarray)
        Partial assignments to complete (with the first pass), one instance each.
    budget : int
        Search nodes for the whole frame.
    mirror_check : bool
    """
    n = len(points)
    n_templates = len(quotas)
    lo = np.concatenate([ct.lo for ct in cts]) if cts else np.empty(0)
    hi = np.concatenate([ct.hi for ct in cts]) if cts else np.empty(0)
    cp = candidate_pairs_reference(points, lo, hi)
    dist = np.full((n, n), np.nan)
    dist[cp.pairs.i, cp.pairs.j] = cp.pairs.dist
    dist[cp.pairs.j, cp.pairs.i] = cp.pairs.dist
    dist = dist.tolist()
    pts = points.tolist()
    first = np.concatenate([[0], np.cumsum([ct.link_a.size for ct in cts])]).astype(int)
    cand: list = [None] * len(cts)  # computed when an entry is first searched
    adjs = [adjacency(ct) for ct in cts]
    used = [not u for u in usable.tolist()]
    state = _Budget(budget)
    frame_flags = 0
    out: list[RawInstance] = []
    count = [0] * n_templates

    def search(e: int, fixed: list[int]):
        if cand[e] is None:
            cand[e] = _candidates(cts[e], cp, int(first[e]), n)
        s = _Search(cts[e], adjs[e], dist, pts, *cand[e], fixed, used, state, mirror_check)
        return s.run(), s

    limits: list = [None] * len(cts)

    def commit(e: int, best: list[int], s: _Search, extra_flags: int,
               fixed: list[int]) -> set[int]:
        nonlocal frame_flags
        t = e % max(n_templates, 1)
        flags = s.flags | extra_flags
        taken = {p for p in best if p >= 0}
        if limits[e] is None:
            limits[e] = _Limits.of(cts[e])
        free = [not used[q] and q not in taken for q in range(n)]
        amb = disambiguate(limits[e], adjs[e], dist, best, fixed, free)
        labels = list(best)
        for m in amb:
            labels[m] = -1
        n_found = s.best_found - len(amb)
        if amb:
            flags |= AMBIGUOUS
        if n_found < cts[t].n_markers:
            flags |= PARTIAL
        frame_flags |= s.flags & (MIRRORED | BUDGET)
        out.append(RawInstance(t, count[t], np.array(labels, dtype=np.int64), s.best_rms,
                               n_found, flags))
        count[t] += 1
        for p in taken:
            used[p] = True
        return taken

    for _, fixed in anchors:
        for p in fixed.tolist():
            if p >= 0:
                used[p] = True
    for t, fixed in anchors:
        fixed_list = fixed.tolist()
        for p in fixed_list:  # its own anchored points stay reserved for it
            if p >= 0:
                used[p] = False
        best, s = search(t, fixed_list)
        for p in fixed_list:
            if p >= 0:
                used[p] = True
        if best is None:  # budget ran out before any leaf: keep the anchors alone
            best, s.best_found = fixed_list, sum(1 for p in fixed_list if p >= 0)
        commit(t, best, s, ANCHORED, fixed_list)

    for first_entry in range(0, len(cts), max(n_templates, 1)):
        cache: list = [None] * n_templates
        dirty = [True] * n_templates
        dead = [False] * n_templates
        extra = RELAXED if first_entry else 0
        while True:
            for t in range(n_templates):
                if count[t] < quotas[t] and not dead[t] and dirty[t]:
                    best, s = search(first_entry + t, [-1] * cts[t].n_markers)
                    frame_flags |= s.flags & (MIRRORED | BUDGET)
                    cache[t], dirty[t] = ((best, s) if best is not None else None), False
                    dead[t] = best is None
            live = [t for t in range(n_templates) if count[t] < quotas[t] and not dead[t]]
            if not live:
                break
            t = min(live, key=lambda t: (cts[t].n_markers - cache[t][1].best_found,
                                         cache[t][1].best_rms, t))
            best, s = cache[t]
            taken = commit(first_entry + t, best, s, extra, [-1] * cts[t].n_markers)
            dirty[t] = True
            for u in live:
                if u != t and any(p in taken for p in cache[u][0]):
                    dirty[u] = True
    return RawFrame(out, frame_flags, state.nodes)
