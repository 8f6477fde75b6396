"""Templates turned into the flat arrays that both search implementations read.

Everything that does not depend on the frame is decided here, once, so the C++ core and
the Python reference cannot disagree on it: the constraint links (template links plus,
for rigid groups with a reference pose, every pair of the group), their accepted ranges,
the depth-first marker order, the support each marker needs and the quadruples of the
mirror check.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template.model import ABSOLUTE, Template

MIN_SUPPORT = 2  # a marker is never labeled from a single link
# An alternative assignment that keeps its links in range and raises the weighted squared
# residual of the links it changes by at most this much per link is as good as the best,
# within noise: its markers are left unlabeled (see _ambiguity.disambiguate; kAmbiguityMargin
# in the core). Weighted residuals lie in [-1, 1] inside the accepted range.
AMBIGUITY_MARGIN = 0.5
MAX_QUADS = 96
# |V| of a quadruple relative to a regular tetrahedron of the same mean edge; flatter ones
# flip sign under noise and would make the mirror vote random.
MIN_QUAD_SHAPE = 0.25


@dataclass(frozen=True)
class CompiledTemplate:
    """One template as the search sees it. Marker indices are template positions."""

    n_markers: int
    link_a: np.ndarray  # (L,) int32
    link_b: np.ndarray  # (L,) int32
    lo: np.ndarray  # (L,) float64 accepted length, tolerance applied
    hi: np.ndarray  # (L,) float64
    center: np.ndarray  # (L,) float64 expected length
    weight: np.ndarray  # (L,) float64; the search ranks by RMS of (d - center) * weight
    order: np.ndarray  # (M,) int32 depth-first order of the markers
    need: np.ndarray  # (M,) int32 links a candidate point must have a candidate edge for
    support: np.ndarray  # (M,) int32 consistent links a found marker needs
    max_missing: int
    quads: np.ndarray  # (Q, 4) int32 marker quadruples of the mirror check
    quad_sign: np.ndarray  # (Q,) int32 sign of their signed volume in the reference
    # Rigid template: a leaf with no complete quadruple is rejected too (its chirality is
    # unknown). Bodies vote over quadruples of the whole reference pose, which articulation
    # flips now and then, so there only a majority of flips rejects.
    mirror_strict: bool = False
    # Margin of the ambiguity check (see _reference.disambiguate); negative disables it.
    ambiguity: float = AMBIGUITY_MARGIN


def default_max_missing(n_markers: int) -> int:
    """One marker for small rigid objects, about a fifth of a body."""
    if n_markers <= 3:
        return 0
    if n_markers <= 5:
        return 1
    return max(1, round(0.2 * n_markers))


def _bounds(template: Template, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tol = template.tolerance
    if template.tolerance_mode == ABSOLUTE:
        return np.maximum(length - tol, 0.0), length + tol
    return length * (1.0 - tol), length * (1.0 + tol)


def _links(template: Template):
    """Template links, then reference-pose pairs of each rigid group not already linked."""
    idx = template.link_index
    lo, hi = template.link_bounds()
    center = np.array([(l.min + l.max) / 2 for l in template.links], dtype=np.float64)
    pairs = [tuple(sorted(map(int, ab))) for ab in idx]
    seen = set(pairs)
    if template.reference is not None:
        ref = template.reference
        extra = []
        for group in template.rigid_groups:
            members = sorted(template.index(name) for name in group)
            for a, b in combinations(members, 2):
                if (a, b) in seen or not np.isfinite(ref[[a, b]]).all():
                    continue
                seen.add((a, b))
                extra.append((a, b))
        if extra:
            e = np.array(extra, dtype=np.int64)
            # Same summation order as the search, so a noiseless frame has zero residual.
            diff = ref[e[:, 0]] - ref[e[:, 1]]
            length = np.sqrt(
                diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1] + diff[:, 2] * diff[:, 2]
            )
            elo, ehi = _bounds(template, length)
            pairs += extra
            lo, hi = np.concatenate([lo, elo]), np.concatenate([hi, ehi])
            center = np.concatenate([center, length])
    pairs = np.array(pairs, dtype=np.int32).reshape(-1, 2)
    return pairs, lo, hi, center


def _weights(lo: np.ndarray, hi: np.ndarray, center: np.ndarray) -> np.ndarray:
    """1 / half the accepted width: a link that spans a joint (wide range) says less about
    which point is which than a rigid one, so its deviation from the middle counts less."""
    width = np.maximum(hi - lo, 1e-9 * np.maximum(center, 1.0))
    return np.ascontiguousarray(2.0 / width, np.float64)


def _order(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Most connected marker first, then always the one with most links to those placed
    (ties: higher degree, lower index), so every step is checked against placed markers."""
    adj = np.zeros((n, n), dtype=np.int64)
    np.add.at(adj, (a, b), 1)
    np.add.at(adj, (b, a), 1)
    degree = adj.sum(axis=1)
    placed: list[int] = []
    free = list(range(n))
    while free:
        to_placed = adj[:, placed].sum(axis=1) if placed else np.zeros(n, dtype=np.int64)
        best = max(free, key=lambda m: (to_placed[m], degree[m], -m))
        placed.append(best)
        free.remove(best)
    return np.array(placed, dtype=np.int32)


def _signed_volume(a, b, c, d) -> float:
    u, v, w = b - a, c - a, d - a
    return float(
        u[0] * (v[1] * w[2] - v[2] * w[1])
        - u[1] * (v[0] * w[2] - v[2] * w[0])
        + u[2] * (v[0] * w[1] - v[1] * w[0])
    )


def is_rigid(template: Template) -> bool:
    """Whether one rigid group holds every marker."""
    names = set(template.marker_names)
    return any(names <= set(g) for g in template.rigid_groups)


def _quads(template: Template) -> tuple[np.ndarray, np.ndarray]:
    """Well-shaped quadruples of the reference pose (of all markers: on a body the rigid
    groups are often too small or flat to vote)."""
    ref = template.reference
    empty = np.empty((0, 4), np.int32), np.empty(0, np.int32)
    if ref is None:
        return empty
    groups = [list(range(template.n_markers))]
    scored = []
    for group in groups:
        members = [m for m in group if np.isfinite(ref[m]).all()]
        combos = list(combinations(members, 4)) if len(members) <= 14 else None
        if combos is None:  # too many: a fixed pseudo-random sample keeps it deterministic
            rng = np.random.default_rng(0)
            combos = {tuple(sorted(rng.choice(members, 4, replace=False))) for _ in range(2000)}
            combos = sorted(combos)
        for q in combos:
            p = ref[list(q)]
            edges = [np.linalg.norm(p[i] - p[j]) for i, j in combinations(range(4), 2)]
            scale = np.mean(edges) ** 3 / (6 * np.sqrt(2))
            vol = _signed_volume(*p)
            shape = abs(vol) / scale if scale > 0 else 0.0
            if shape >= MIN_QUAD_SHAPE:
                scored.append((-shape, q, 1 if vol > 0 else -1))
    scored.sort()
    scored = scored[:MAX_QUADS]
    if not scored:
        return empty
    return (
        np.array([q for _, q, _ in scored], dtype=np.int32),
        np.array([s for _, _, s in scored], dtype=np.int32),
    )


def compile_template(
    template: Template, max_missing: int | None = None, min_support: int = MIN_SUPPORT
) -> CompiledTemplate:
    """Flatten one template for the search; see the module docstring."""
    n = template.n_markers
    if n == 0:
        raise MocapkitError(f"template {template.name!r} has no markers")
    pairs, lo, hi, center = _links(template)
    a, b = pairs[:, 0], pairs[:, 1]
    if (a == b).any():
        raise MocapkitError(f"template {template.name!r} links a marker to itself")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or (lo > hi).any():
        raise MocapkitError(f"template {template.name!r} has a link with an invalid range")
    k = default_max_missing(n) if max_missing is None else int(max_missing)
    if k < 0:
        raise MocapkitError(f"max_missing must be >= 0, got {max_missing}")
    k = min(k, n - 1)
    degree = np.bincount(np.concatenate([a, b]), minlength=n).astype(np.int32)
    # Markers with fewer links than min_support can never be labeled (seed tables leave
    # some board markers with one link; a learned reference pose gives them more).
    support = np.full(n, min_support, dtype=np.int32)
    # With at most k markers missing, a true point keeps edges for deg - k of its links
    # (the seed's intersection over all links is the case k = 0).
    need = np.maximum(support, degree - k).astype(np.int32)
    need[degree == 0] = 1  # a marker without links has no candidate edge: never labeled
    quads, quad_sign = _quads(template)
    return CompiledTemplate(
        n,
        a.astype(np.int32),
        b.astype(np.int32),
        np.ascontiguousarray(lo, np.float64),
        np.ascontiguousarray(hi, np.float64),
        np.ascontiguousarray(center, np.float64),
        _weights(lo, hi, center),
        _order(n, a, b),
        need,
        support,
        k,
        quads,
        quad_sign,
        is_rigid(template),
    )
