"""Shared fixtures: the real-data folder and synthetic trials the tests generate."""

from __future__ import annotations

import numpy as np
import pytest

# the real captures: one folder, one registry with their sha256 (tests/_data.py); this
# folder is on sys.path (pytest puts it there for this file), so every copy of this
# conftest shares one module and one cache of hashes
from _data import DATA, data_file  # noqa: F401  (re-exported for the helpers)
from mocapkit.trial import Trial


@pytest.fixture
def data():
    """``data("btkdata/...c3d")`` returns the path, checked against its sha256 in
    tests/data_registry.sha256, or skips saying that it is missing."""
    return data_file


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations about a unit axis (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def make_body_trial(
    n_frames: int = 300,
    rate: float = 100.0,
    seed: int = 0,
    n_segments: int = 5,
    markers_per_segment: int = 4,
) -> Trial:
    """A synthetic articulated body: a chain of rigid segments, each rotating about its
    parent's end, the whole translating and turning smoothly. Units mm, no missing data."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / rate
    root = np.stack([400 * np.sin(0.5 * t), 300 * t, 900 + 20 * np.sin(3 * t)], axis=1)
    heading = _rotation(np.array([0.0, 0.0, 1.0]), 0.4 * np.sin(0.7 * t))
    labels, columns = [], []
    joint = np.zeros((n_frames, 3))
    frame_rot = heading
    for s in range(n_segments):
        axis = rng.normal(size=3)
        angle = 0.6 * np.sin(2 * np.pi * rng.uniform(0.3, 1.2) * t + rng.uniform(0, 6))
        frame_rot = frame_rot @ _rotation(axis, angle)
        local = rng.uniform(-120, 120, size=(markers_per_segment, 3))
        local[:, 2] -= 150.0  # markers hang below the joint along the segment
        for k, p in enumerate(local):
            labels.append(f"S{s}M{k}")
            columns.append(root + joint + np.einsum("fij,j->fi", frame_rot, p))
        joint = joint + np.einsum("fij,j->fi", frame_rot, np.array([0.0, 0.0, -300.0]))
    positions = np.stack(columns, axis=1)
    return Trial(positions, labels, rate=rate, units="mm", first_frame=1)


@pytest.fixture
def body_trial() -> Trial:
    return make_body_trial()


@pytest.fixture
def make_trial():
    return make_body_trial
