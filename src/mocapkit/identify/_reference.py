"""Pure Python reference of the single-frame search; the C++ core mirrors it line by line.

Per template (seed paper, Algorithm 1):

1. all point pairs sorted by length, candidate edges per link by binary search
   (:func:`mocapkit.pairs.candidate_pairs_reference`);
2. candidate points per marker: points with a candidate edge for ``need[m]`` of its links
   (the seed's intersection over all links when no marker may be missing), narrowed at
   each level of the deepening below to the points with a candidate edge for all but
   ``limit`` links (a found marker loses at most the links to the missing markers);
3. depth-first search, most constrained marker first: at each depth the undecided marker
   with the fewest free candidates consistent with its placed neighbours (ties: more
   links to placed markers, then lower index; the template order starts each connected
   part). Each marker keeps a domain: its free candidates whose links to the placed
   markers are all in range (the seed's edge refinement, done incrementally: placing a
   marker narrows the domains of its neighbours; a first narrowing lists the points by
   distance from the neighbour's point); a marker may also be declared missing.

Beyond the seed:

* best, not first: most markers found, then the smallest RMS length residual; ties keep
  the first in search order, so the result is deterministic;
* iterative deepening on the number of missing markers (0, 1, ... ``max_missing``), with
  forward checking (a marker left without a consistent candidate is "dead" and counts as
  missing in the bound) and a residual bound within a level; declaring a marker
  missing although a point fits it ("chosen") is capped, the cap growing only while
  nothing is found, which keeps frames with ghosts and occlusions polynomial;
* every found marker needs ``support[m]`` consistent links to other found markers (a
  marker that can no longer reach it is missing at once);
* a leaf whose signed quadruple volumes mostly disagree with the reference pose is a
  mirror image and is rejected;
* a node budget per frame (each point tried and each "missing" is a node);
* ambiguity: when a committed match has an alternative nearly as good (two found markers
  swapped, a marker moved onto a free point or read as a marker not found; on a non-rigid
  template also two pairs swapped together, two or three points relabeled among their
  markers and markers not found, or a group of 4-6 points relabeled together, such as a
  hand traded with the other hand when the wrists are hidden), those markers are left
  unlabeled and the instance is flagged, since a wrong label is worse than a missing one
  (:func:`mocapkit.identify._ambiguity.disambiguate`).

Templates and instances are assigned jointly, best first: each template's best match on
the free points is computed, the overall best (fewest missing markers, then residual,
then template order) is committed, and only the matches that lost a point are searched
again. A board therefore cannot take another board's points just by being listed first.
A second, more tolerant pass then looks for the instances still missing among the points
the first pass left, so a slightly deformed board is found without letting loose
tolerances pull points away from well-fitting ones.
"""

from __future__ import annotations

import bisect
import math
import sys
from dataclasses import dataclass

import numpy as np

from mocapkit.identify._ambiguity import Limits, disambiguate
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
    residual: float  # RMS of distance - expected length over links between found markers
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

    def __init__(self, ct, adj, dist, rows, points, cand, fixed, used, budget, mirror_check):
        m = ct.n_markers
        self.ct, self.adj, self.dist, self.points = ct, adj, dist, points
        self.rows = rows  # per point: (other points, their distances), by distance
        self.lo, self.hi, self.center = ct.lo.tolist(), ct.hi.tolist(), ct.center.tolist()
        self.weight = ct.weight.tolist()
        self.req = ct.support.tolist()
        self.fixed = fixed
        self.n_fixed = sum(1 for p in fixed if p >= 0)
        # anchored markers first, then the template order
        order = ct.order.tolist()
        self.order = [k for k in order if fixed[k] >= 0] + [k for k in order if fixed[k] < 0]
        self.base_cand, self.edges = cand  # candidates, links with a candidate edge
        self.used = used
        self.degree = [len(a) for a in adj]
        self.mult = [max([sum(1 for _, o2 in a if o2 == o) for _, o in a], default=1) for a in adj]
        self.cand: list[list[int]] = []
        self.is_cand: list[set[int]] = []
        # Domains, kept incrementally: the free candidates of a marker consistent with its
        # placed neighbours (filtered from cand when a neighbour is placed, restored on
        # backtrack), their count not yet taken, and its links to placed markers.
        self.dom: list[list[int]] = []
        self.count = [0] * m
        self.linked = [0] * m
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
        self.dead = [False] * m
        self.n_dead = 0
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
                self._level(limit)
                self._visit(0, 0, 0, 0.0, 0)
                if self.best is not None or self.budget.exhausted:
                    break
            if self.best is not None or self.budget.exhausted:
                break
        if self.budget.exhausted:
            self.flags |= BUDGET
        return self.best

    def _level(self, limit: int) -> None:
        """Candidates at one level of the deepening: with at most ``limit`` markers missing,
        a found marker keeps all but ``limit`` of its neighbours, so its point has a
        candidate edge for that many of its links; markers left with none are dead from
        the start."""
        need = self.ct.need.tolist()
        self.cand = []
        for k, c in enumerate(self.base_cand):
            least = max(need[k], self.degree[k] - limit * self.mult[k])
            row = self.edges[k]
            self.cand.append([p for p in c if not self.used[p] and row[p] >= least])
        self.is_cand = [set(c) for c in self.cand]
        self.dom = list(self.cand)
        self.dead = [self.fixed[k] < 0 and not self.cand[k] for k in range(self.ct.n_markers)]
        self.n_dead = sum(self.dead)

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
            for p in list(self.dom[m]):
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
        with its placed neighbours (a dead one has none; ties: more links to placed
        markers, then lower index); when none has a placed neighbour, the first undecided
        one in the template order. The count is the domain's size at its last narrowing
        (:meth:`_narrow`; points taken since by other markers are skipped when tried)."""
        if k < self.n_fixed:
            return self.order[k]
        pick, fewest, most = -1, 0, 0
        for m in range(self.ct.n_markers):
            if self.assign[m] >= 0 or self.missing[m]:
                continue
            if self.dead[m]:
                return m  # nothing fits: the lowest index with no candidate
            linked = self.linked[m]
            if not linked:
                continue
            count = self.count[m]
            if pick < 0 or count < fewest or (count == fewest and linked > most):
                pick, fewest, most = m, count, linked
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

    def _potential(self, m: int) -> int:
        """Links of ``m`` that may still be consistent: to markers not missing nor dead."""
        return sum(1 for _, n in self.adj[m] if not self.missing[n] and not self.dead[n])

    def _doomed(self, markers) -> bool:
        """Whether a placed neighbour of ``markers`` can no longer reach its support."""
        for m in markers:
            for _, n in self.adj[m]:
                if self.assign[n] >= 0 and self.fixed[n] < 0 and self._potential(n) < self.req[n]:
                    return True
        return False

    def _narrow(self, m: int, p: int):
        """Domains after placing ``m`` at ``p``: each neighbour keeps the free points whose
        link to ``p`` is in range (a first narrowing takes them from ``p``'s points by
        distance). Returns the undo trail and the markers left without a candidate (dead:
        they count as missing in the bound)."""
        trail, newly = [], []
        row = self.dist[p]
        for l, n in self.adj[m]:
            first = not self.linked[n]
            self.linked[n] += 1
            if self.assign[n] >= 0 or self.missing[n] or self.dead[n] or self.fixed[n] >= 0:
                continue
            lo, hi = self.lo[l], self.hi[l]
            trail.append((n, self.dom[n], self.count[n]))
            if first:
                pts, ds = self.rows[p]
                start = bisect.bisect_left(ds, lo)
                stop = bisect.bisect_right(ds, hi, lo=start)
                is_cand = self.is_cand[n]
                dom = [q for q in pts[start:stop] if q in is_cand and q not in self.taken]
            else:
                dom = [q for q in self.dom[n] if q not in self.taken and lo <= row[q] <= hi]
            self.dom[n], self.count[n] = dom, len(dom)
            if not dom:
                self.dead[n] = True
                newly.append(n)
        self.n_dead += len(newly)
        return trail, newly

    def _place(self, k, m, p, misses, chosen, sse, nl) -> None:
        self.assign[m] = p
        for _, n in self.adj[m]:
            if self.assign[n] >= 0 and n != m:
                self.support[m] += 1
                self.support[n] += 1
        self.taken.add(p)
        trail, newly = self._narrow(m, p)
        if not self._doomed(newly):
            self._visit(k + 1, misses, chosen, sse, nl)
        self.taken.discard(p)
        for n in newly:
            self.dead[n] = False
        self.n_dead -= len(newly)
        for n, dom, count in reversed(trail):
            self.dom[n], self.count[n] = dom, count
        for _, n in self.adj[m]:
            self.linked[n] -= 1
        for _, n in self.adj[m]:
            if self.assign[n] >= 0 and n != m:
                self.support[m] -= 1
                self.support[n] -= 1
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
            n_found > self.best_found or (n_found == self.best_found and rms < self.best_rms)
        ):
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


def length_rms(ct: CompiledTemplate, dist, indices: list[int]) -> float:
    """RMS of ``distance - expected length`` over the links between found markers."""
    sse, count = 0.0, 0
    for a, b, c in zip(ct.link_a.tolist(), ct.link_b.tolist(), ct.center.tolist(), strict=True):
        pa, pb = indices[a], indices[b]
        if pa < 0 or pb < 0:
            continue
        r = dist[pa][pb] - c
        sse += r * r
        count += 1
    return math.sqrt(sse / count) if count else 0.0


def _rows(pairs, n: int) -> list[tuple[list[int], list[float]]]:
    """Per point, the other points of the sorted pairs and their distances, by distance."""
    pts: list[list[int]] = [[] for _ in range(n)]
    ds: list[list[float]] = [[] for _ in range(n)]
    for i, j, d in zip(pairs.i.tolist(), pairs.j.tolist(), pairs.dist.tolist(), strict=True):
        pts[i].append(j)
        ds[i].append(d)
        pts[j].append(i)
        ds[j].append(d)
    return list(zip(pts, ds, strict=True))


def _candidates(ct: CompiledTemplate, cp, first_link: int, n: int):
    """Per marker, the points with a candidate edge for at least ``need[m]`` of its links,
    in increasing order, and per marker and point the number of such links."""
    count = np.zeros((ct.n_markers, n), dtype=np.int64)
    for l in range(ct.link_a.size):
        rows = cp.of(first_link + l)
        ends = np.unique(np.concatenate([cp.pairs.i[rows], cp.pairs.j[rows]]))
        count[ct.link_a[l], ends] += 1
        count[ct.link_b[l], ends] += 1
    return (
        [np.flatnonzero(count[m] >= ct.need[m]).tolist() for m in range(ct.n_markers)],
        count.tolist(),
    )


def identify_frame_reference(
    cts: list[CompiledTemplate],
    quotas: list[int],
    points: np.ndarray,
    usable: np.ndarray,
    anchors: list[tuple[int, np.ndarray]],
    budget: int,
    mirror_check: bool,
) -> RawFrame:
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
    rows = _rows(cp.pairs, n)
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
        s = _Search(cts[e], adjs[e], dist, rows, pts, cand[e], fixed, used, state, mirror_check)
        return s.run(), s

    limits: list = [None] * len(cts)

    def commit(
        e: int, best: list[int], s: _Search, extra_flags: int, fixed: list[int]
    ) -> set[int]:
        nonlocal frame_flags
        t = e % max(n_templates, 1)
        flags = s.flags | extra_flags
        taken = {p for p in best if p >= 0}
        if limits[e] is None:
            limits[e] = Limits.of(cts[e])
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
        out.append(
            RawInstance(
                t,
                count[t],
                np.array(labels, dtype=np.int64),
                length_rms(cts[e], dist, labels),
                n_found,
                flags,
            )
        )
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
            t = min(
                live,
                key=lambda t: (cts[t].n_markers - cache[t][1].best_found, cache[t][1].best_rms, t),
            )
            best, s = cache[t]
            taken = commit(first_entry + t, best, s, extra, [-1] * cts[t].n_markers)
            dirty[t] = True
            for u in live:
                if u != t and any(p in taken for p in cache[u][0]):
                    dirty[u] = True
    return RawFrame(out, frame_flags, state.nodes)
