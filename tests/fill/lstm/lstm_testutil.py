"""Helpers of the LSTM tests (a module name of its own: every tests folder has a
``conftest``, so ``from conftest import ...`` would be ambiguous)."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def body_chains(n_segments: int = 3, per_segment: int = 3) -> list[list[str]]:
    """Chains of ``make_body_trial``: along each segment, and segment to segment."""
    chains = [[f"S{s}M{k}" for k in range(per_segment)] for s in range(n_segments)]
    chains += [[f"S{s}M0", f"S{s + 1}M0"] for s in range(n_segments - 1)]
    return chains


def _top_conftest():
    """The tests tree's own conftest (its name is shadowed by this file's)."""
    path = Path(__file__).resolve().parents[2] / "conftest.py"
    spec = importlib.util.spec_from_file_location("_mocapkit_top_conftest", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_body_trial = _top_conftest().make_body_trial

TINY = dict(
    width=16,
    depth=1,
    rate=50.0,
    chunk=48,
    window=64,
    batch=4,
    max_steps=6,
    eval_every=3,
    max_minutes=1.0,
    threads=1,
)
