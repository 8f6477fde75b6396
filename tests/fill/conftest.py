"""Fixtures of the gap-filling tests."""

from __future__ import annotations

import pytest
from fill_testutil import CMU_NAMES


@pytest.fixture
def fill_cmu_like(make_trial):
    """A complete synthetic 5-segment body with CMU marker names, 600 frames at 120 Hz."""
    t = make_trial(n_frames=600, rate=120.0, seed=3)
    t.labels = [f"Sub:{n}" for n in CMU_NAMES]
    return t
