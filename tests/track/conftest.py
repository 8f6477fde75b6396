"""Fixtures for the tracking tests."""

from __future__ import annotations

import pytest
from track_helpers import TruthIdentify


@pytest.fixture
def truth_identify(monkeypatch):
    """Install a ground-truth identify for given (trial, template, instance) truths."""

    def install(truths):
        stand_in = TruthIdentify(truths)
        monkeypatch.setattr("mocapkit.track._recover._identify", stand_in)
        return stand_in

    return install
