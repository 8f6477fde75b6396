"""Synthetic rigid marker sets for the identification tests."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from mocapkit.template import Link, Marker, Template


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (QR of a Gaussian matrix, det fixed to +1)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def rigid_pose(n: int, rng: np.random.Generator, size: float = 200.0,
               min_gap: float = 25.0) -> np.ndarray:
    """(n, 3) marker positions with pairwise distances at least ``min_gap`` apart from each
    other (so the marker set has no near-symmetry) and from zero."""
    for _ in range(1000):
        x = rng.uniform(-size / 2, size / 2, size=(n, 3))
        d = np.array([np.linalg.norm(x[a] - x[b]) for a, b in combinations(range(n), 2)])
        gaps = np.diff(np.sort(d))
        if d.min() > min_gap and (gaps.size == 0 or gaps.min() > min(4.0, 60.0 / d.size)):
            return x - x.mean(axis=0)
    raise RuntimeError("no generic pose found")


def rigid_template(n: int = 6, seed: int = 0, tolerance: float = 2.0, name: str = "Body",
                   all_links: bool = True) -> Template:
    """A rigid template with a reference pose; links are all pairs, or a ring plus chords."""
    rng = np.random.default_rng(seed)
    ref = rigid_pose(n, rng, size=200.0 if n <= 6 else 320.0)
    names = [f"{name}_{k}" for k in range(n)]
    if all_links:
        pairs = list(combinations(range(n), 2))
    else:
        pairs = sorted({tuple(sorted((k, (k + s) % n))) for k in range(n) for s in (1, 2)})
    links = [Link(names[a], names[b], float(np.linalg.norm(ref[a] - ref[b])),
                  float(np.linalg.norm(ref[a] - ref[b]))) for a, b in pairs]
    return Template(name, [Marker(s) for s in names], links, tolerance=tolerance,
                    rigid_groups=[names], reference=ref)


def place(template: Template, rng: np.random.Generator, offset=(0.0, 0.0, 0.0),
          noise: float = 0.2, mirror: bool = False) -> np.ndarray:
    """The reference pose moved by a random rigid transform (optionally mirrored)."""
    ref = template.reference.copy()
    if mirror:
        ref[:, 0] = -ref[:, 0]
    x = ref @ random_rotation(rng).T + np.asarray(offset)
    return x + rng.normal(scale=noise, size=x.shape)


@pytest.fixture
def rigid():
    return rigid_template
