"""Near-symmetries of a template: relabelings that the link lengths cannot tell apart.

A matcher checks only the template's links. Relabeling the markers by a permutation ``p``
puts the physical pair ``(p(a), p(b))`` where the link ``(a, b)`` is expected, so ``p`` is
accepted whenever every link maps onto a link whose length range lies within the first
link's range widened by the tolerance. Such a ``p`` is an automorphism of the link graph
with compatible lengths; labels may flip between its images from frame to frame. Each is
reported with a link (or a marker) that would break it.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass

import numpy as np

from mocapkit._geometry import kabsch_svd
from mocapkit.template.model import Template

MAX_NODES = 200_000  # search steps; templates of a few hundred links finish far below
MAX_FOUND = 256
MAX_BREAK_TRIES = 8  # moved markers tried as one end of a breaking link


@dataclass
class Symmetry:
    """One near-symmetry.

    Attributes
    ----------
    template : str
    mapping : dict of str to str
        The moved markers: each label could be taken by the marker it maps to.
    mismatch : float
        Largest difference of min or max length between a link and its image (units of
        the template).
    break_link : tuple of str, optional
        A pair, not yet linked, whose link would rule the relabeling out.
    break_lengths : tuple of float, optional
        The reference-pose lengths of ``break_link`` and of its image, when known.
    break_marker : str
        A moved marker next to which an extra marker, off the symmetry, would break it.
    motion : {"rotation", "mirror", "neither", "unknown"}
        With a reference pose: whether a proper rigid motion (then a rigid fit cannot tell
        the labelings apart either) or only a reflection (then a mirror check against the
        reference pose can) carries the pose onto its relabeling; ``"unknown"`` without a
        reference pose.
    """

    template: str
    mapping: dict[str, str]
    mismatch: float
    break_link: tuple[str, str] | None
    break_lengths: tuple[float, float] | None
    break_marker: str
    motion: str = "unknown"

    @property
    def moved(self) -> list[str]:
        return list(self.mapping)

    def cycles(self) -> list[list[str]]:
        """The permutation as cycles, e.g. ``[["a", "b"], ["c", "d"]]`` for two swaps."""
        seen, out = set(), []
        for start in self.mapping:
            if start in seen:
                continue
            cycle, node = [], start
            while node not in seen:
                seen.add(node)
                cycle.append(node)
                node = self.mapping[node]
            out.append(cycle)
        return out

    def describe(self) -> str:
        swaps = ", ".join(
            " <-> ".join(c) if len(c) == 2 else " -> ".join(c + c[:1]) for c in self.cycles()
        )
        text = f"{swaps} (link lengths differ by at most {self.mismatch:.3g}); break it with "
        if self.break_link:
            a, b = self.break_link
            pa, pb = self.mapping.get(a, a), self.mapping.get(b, b)
            text += f"a link {a}-{b}"
            if self.break_lengths:
                text += (
                    f" ({self.break_lengths[0]:.1f}, against {pa}-{pb} "
                    f"{self.break_lengths[1]:.1f})"
                )
            else:
                text += f" (its length must differ from {pa}-{pb} by more than the tolerance)"
            text += " or "
        text += f"an extra marker near {self.break_marker}, off the symmetry"
        if self.motion == "mirror":
            text += "; the reference pose tells the mirror images apart (a mirror check)"
        elif self.motion == "rotation":
            text += "; a rigid fit to the reference pose cannot tell them apart either"
        return text

    def to_dict(self) -> dict:
        return {
            "template": self.template,
            "mapping": self.mapping,
            "cycles": self.cycles(),
            "mismatch": self.mismatch,
            "break_link": self.break_link,
            "break_lengths": self.break_lengths,
            "break_marker": self.break_marker,
            "motion": self.motion,
        }


def _search(template: Template) -> tuple[list[tuple[int, ...]], bool]:
    """All non-identity permutations compatible with the links (up to the caps)."""
    m = template.n_markers
    idx = template.link_index
    lo, hi = template.link_bounds()
    link_of = -np.ones((m, m), dtype=np.int64)
    link_of[idx[:, 0], idx[:, 1]] = link_of[idx[:, 1], idx[:, 0]] = np.arange(len(idx))
    mins = np.array([l.min for l in template.links])
    maxs = np.array([l.max for l in template.links])
    degree = (link_of >= 0).sum(axis=1)
    nbrs = [np.flatnonzero(row >= 0) for row in link_of]
    order = _order(link_of, degree)
    perm = -np.ones(m, dtype=np.int64)
    used = np.zeros(m, dtype=bool)
    found: list[tuple[int, ...]] = []
    nodes = 0

    def ok(i: int, j: int) -> bool:
        # every placed neighbour k of i must map to a neighbour of j through a link v whose
        # lengths lie within link u = (i, k)'s accepted range; equal counts then rule out a
        # placed neighbour of j whose preimage is not linked to i
        ks = nbrs[i][perm[nbrs[i]] >= 0]
        u, v = link_of[i, ks], link_of[j, perm[ks]]
        if (v < 0).any() or not ((mins[v] >= lo[u]) & (maxs[v] <= hi[u])).all():
            return False
        return len(ks) == int(used[nbrs[j]].sum())

    def extend(depth: int) -> bool:
        nonlocal nodes
        if depth == m:
            if (perm != np.arange(m)).any():
                found.append(tuple(int(p) for p in perm))
            return len(found) < MAX_FOUND
        i = order[depth]
        # an unlinked marker is tested by no link: moving it would be a vacuous symmetry
        placed = nbrs[i][perm[nbrs[i]] >= 0]
        if not degree[i]:
            cands = [i]
        elif len(placed):  # i must go next to the image of a placed neighbour
            cands = nbrs[perm[placed[0]]]
            cands = cands[~used[cands] & (degree[cands] == degree[i])]
        else:
            cands = np.flatnonzero(~used & (degree == degree[i]))
        for j in cands:
            nodes += 1
            if nodes > MAX_NODES:
                return False
            if ok(i, j):
                perm[i], used[j] = j, True
                going = extend(depth + 1)
                perm[i], used[j] = -1, False
                if not going:
                    return False
        return True

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, m + 200))  # extend() recurses once per marker
    try:
        complete = extend(0)
    finally:
        sys.setrecursionlimit(limit)
    return found, complete


def _order(link_of: np.ndarray, degree: np.ndarray) -> list[int]:
    """Markers breadth-first from the best-linked one, so constraints bite early."""
    rank = np.argsort(-degree, kind="stable")
    placed = np.zeros(len(degree), dtype=bool)
    order: list[int] = []
    for start in rank:
        if placed[start]:
            continue
        placed[start] = True
        order.append(int(start))
        head = len(order) - 1
        while head < len(order):  # breadth-first: the order list is the queue
            n = order[head]
            head += 1
            for nb in rank[(link_of[n, rank] >= 0) & ~placed[rank]]:
                placed[nb] = True
                order.append(int(nb))
    return order


def _adjacency(template: Template) -> list[list[int]]:
    adj: list[list[int]] = [[] for _ in range(template.n_markers)]
    for a, b in template.link_index.tolist():
        adj[a].append(b)
        adj[b].append(a)
    return adj


def _hops(adj: list[list[int]], start: int) -> np.ndarray:
    """(M,) links between ``start`` and every marker (-1 where unreachable)."""
    m = len(adj)
    hops = -np.ones(m, dtype=np.int64)
    hops[start] = 0
    frontier = [start]
    while frontier:
        nxt = []
        for n in frontier:
            for nb in adj[n]:
                if hops[nb] < 0:
                    hops[nb] = hops[n] + 1
                    nxt.append(nb)
        frontier = nxt
    return hops


def _breaker(
    template: Template, perm: tuple[int, ...]
) -> tuple[tuple[str, str] | None, tuple[float, float] | None]:
    """A pair, not linked, in the moved markers' part of the graph, whose image under
    ``perm`` is another pair: with the reference pose, the one whose two lengths differ
    most; without, the nearest in the graph, to a marker that stays put if possible."""
    m = template.n_markers
    names = template.marker_names
    linked = {frozenset(p) for p in template.link_index.tolist()}
    adj = _adjacency(template)
    cands = []
    for a in [k for k in range(m) if perm[k] != k][:MAX_BREAK_TRIES]:  # bounded work
        hops = _hops(adj, a)
        cands += [
            (int(hops[b]), perm[b] != b, a, b)
            for b in range(m)
            if hops[b] > 1
            and frozenset((a, b)) not in linked
            and frozenset((perm[a], perm[b])) != frozenset((a, b))
        ]
    if not cands:
        return None, None
    ref = template.reference
    if ref is not None:

        def lengths(a, b):
            return (
                float(np.linalg.norm(ref[a] - ref[b])),
                float(np.linalg.norm(ref[perm[a]] - ref[perm[b]])),
            )

        scored = [(abs(np.subtract(*lengths(a, b))), a, b) for _, _, a, b in cands]
        scored = [s for s in scored if np.isfinite(s[0])]
        if scored:
            _, a, b = max(scored)
            return (names[a], names[b]), lengths(a, b)
    _, _, a, b = min(cands)  # fewest hops, then a partner that stays put
    return (names[a], names[b]), None


def rigid_motion(template: Template, perm: tuple[int, ...]) -> str:
    """Which rigid motion maps the reference pose onto its relabeling ``ref[perm]``.

    The best rotation (Kabsch) and the best reflection are fitted to the markers seen in
    the reference pose; one fits when its RMS error is within the template's tolerance
    (relative tolerances apply to the pose's size).
    """
    ref = template.reference
    if ref is None:
        return "unknown"
    p = np.asarray(perm)
    seen = np.isfinite(ref).all(axis=1) & np.isfinite(ref[p]).all(axis=1)
    if seen.sum() < 3:
        return "unknown"
    a = ref[seen] - ref[seen].mean(axis=0)
    b = ref[p][seen] - ref[p][seen].mean(axis=0)
    size = float(np.sqrt((a**2).sum(axis=1).mean()))
    tol = template.tolerance * (size if template.tolerance_mode != "absolute" else 1.0)
    rms = {}
    for sign in (1.0, -1.0):
        # the best orthogonal R with det R = +1 (rotation) or -1 (reflection): R a_i ~ b_i
        r = kabsch_svd(a.T @ b, sign)
        rms[sign] = float(np.sqrt(((a @ r.T - b) ** 2).sum(axis=1).mean()))
    if rms[1.0] <= max(tol, 1e-9 * size):
        return "rotation"
    if rms[-1.0] <= max(tol, 1e-9 * size):
        return "mirror"
    return "neither"


def find_symmetries(template: Template) -> list[Symmetry]:
    """Near-symmetries of a template: the smallest relabelings its links cannot rule out.

    A relabeling composed of two independent ones is not listed again. Returns ``[]`` for a
    template without links (every relabeling would pass; there is nothing to test).
    """
    if not template.links or template.n_markers < 2:
        return []
    found, complete = _search(template)
    if not complete and len(found) < MAX_FOUND:
        warnings.warn(
            f"template {template.name!r}: the symmetry search stopped after "
            f"{MAX_NODES} steps; the list may be incomplete",
            RuntimeWarning,
            stacklevel=2,
        )
    supports = [({k for k, p in enumerate(perm) if p != k}, perm) for perm in found]
    supports.sort(key=lambda s: len(s[0]))
    kept: list[tuple[set[int], tuple[int, ...]]] = []
    for support, perm in supports:
        if not any(s <= support for s, _ in kept):
            kept.append((support, perm))
    names = template.marker_names
    mins = np.array([l.min for l in template.links])
    maxs = np.array([l.max for l in template.links])
    link_of = {frozenset(p): k for k, p in enumerate(template.link_index.tolist())}
    out = []
    for support, perm in kept:
        image = [link_of[frozenset((perm[a], perm[b]))] for a, b in template.link_index]
        mismatch = float(
            np.max(np.maximum(np.abs(mins - mins[image]), np.abs(maxs - maxs[image])))
        )
        link, lengths = _breaker(template, perm)
        out.append(
            Symmetry(
                template.name,
                {names[k]: names[perm[k]] for k in sorted(support)},
                mismatch,
                link,
                lengths,
                names[min(support)],
                rigid_motion(template, perm),
            )
        )
    return out
