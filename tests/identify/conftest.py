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


def rigid_pose(
    n: int, rng: np.random.Generator, size: float = 200.0, min_gap: float = 25.0
) -> np.ndarray:
    """(n, 3) marker positions with pairwise distances at least ``min_gap`` apart from each
    other (so the marker set has no near-symmetry) and from zero."""
    for _ in range(1000):
        x = rng.uniform(-size / 2, size / 2, size=(n, 3))
        d = np.array([np.linalg.norm(x[a] - x[b]) for a, b in combinations(range(n), 2)])
        gaps = np.diff(np.sort(d))
        if d.min() > min_gap and (gaps.size == 0 or gaps.min() > min(4.0, 60.0 / d.size)):
            return x - x.mean(axis=0)
    raise RuntimeError("no generic pose found")


def rigid_template(
    n: int = 6, seed: int = 0, tolerance: float = 2.0, name: str = "Body", all_links: bool = True
) -> Template:
    """A rigid template with a reference pose; links are all pairs, or a ring plus chords."""
    rng = np.random.default_rng(seed)
    ref = rigid_pose(n, rng, size=200.0 if n <= 6 else 320.0)
    names = [f"{name}_{k}" for k in range(n)]
    if all_links:
        pairs = list(combinations(range(n), 2))
    else:
        pairs = sorted({tuple(sorted((k, (k + s) % n))) for k in range(n) for s in (1, 2)})
    links = [
        Link(
            names[a],
            names[b],
            float(np.linalg.norm(ref[a] - ref[b])),
            float(np.linalg.norm(ref[a] - ref[b])),
        )
        for a, b in pairs
    ]
    return Template(
        name,
        [Marker(s) for s in names],
        links,
        tolerance=tolerance,
        rigid_groups=[names],
        reference=ref,
    )


ALL_PAIRS = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]


def two_hands() -> tuple[Template, np.ndarray]:
    """A trunk C0-C3 on the plane x = 0, a hand of three markers on each side (mirror
    images) and a wrist on each side (not mirror images). The hands' links to the trunk
    span a joint (+-10 mm); only the wrists tell left from right."""
    trunk = np.array([[0, 0, 0], [0, 100, 0], [0, 30, 80], [0, -40, 60]], dtype=float)
    left = np.array([[200, 50, 20], [230, 80, 30], [265, 40, 10]], dtype=float)
    right = left * np.array([-1.0, 1.0, 1.0])
    wrists = np.array([[150, 50, 50], [-160, 35, 75]], dtype=float)
    pos = np.concatenate([trunk, left, right, wrists])
    names = ["C0", "C1", "C2", "C3", "L0", "L1", "L2", "R0", "R1", "R2", "LW", "RW"]

    def exact(a, b):
        d = float(np.linalg.norm(pos[a] - pos[b]))
        return Link(names[a], names[b], d, d)

    links = [exact(a, b) for a, b in ALL_PAIRS]
    for hand, wrist in (([4, 5, 6], 10), ([7, 8, 9], 11)):
        links += [exact(a, b) for k, a in enumerate(hand) for b in hand[k + 1 :]]
        for a in hand:
            for c in range(4):
                d = float(np.linalg.norm(pos[a] - pos[c]))
                links.append(Link(names[a], names[c], d - 10.0, d + 10.0))
            links.append(exact(a, wrist))
        links += [exact(wrist, c) for c in range(4)]
    return Template("Two", [Marker(s) for s in names], links, tolerance=2.0), pos


def place(
    template: Template,
    rng: np.random.Generator,
    offset=(0.0, 0.0, 0.0),
    noise: float = 0.2,
    mirror: bool = False,
) -> np.ndarray:
    """The reference pose moved by a random rigid transform (optionally mirrored)."""
    ref = template.reference.copy()
    if mirror:
        ref[:, 0] = -ref[:, 0]
    x = ref @ random_rotation(rng).T + np.asarray(offset)
    return x + rng.normal(scale=noise, size=x.shape)


@pytest.fixture
def rigid():
    return rigid_template
