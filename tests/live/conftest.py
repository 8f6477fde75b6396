"""Fixtures for the live tests: a synthetic capture with ghosts and its template."""

from __future__ import annotations

import pytest

from mocapkit.evaluate.labeling import corrupt
from mocapkit.template import build_template


@pytest.fixture
def synthetic(make_trial):
    """A 20-marker body, 200 frames at 100 Hz, cut into fragments with 2 ghosts and 2
    occluded markers a frame; the template learned from the clean trial."""
    clean = make_trial(200, 100.0, seed=1)
    templates = build_template(clean)
    case = corrupt(clean, templates, ghosts=2, drop=2, mode="fragment", seed=3)
    return case.data, templates
