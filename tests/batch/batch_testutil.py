"""Helpers of the batch tests: synthetic trials with gaps, comparing output files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

import mocapkit.io as mio

_spec = importlib.util.spec_from_file_location(
    "_mocapkit_tests_conftest", Path(__file__).resolve().parents[1] / "conftest.py"
)
_top = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_top)
data_file = _top.data_file


def gappy_trial(n_frames: int, seed: int, gaps: bool = True):
    """A synthetic body (tests/conftest.py) with two gaps, one short and one long."""
    trial = _top.make_body_trial(n_frames=n_frames, seed=0)
    rng = np.random.default_rng(seed)
    for marker, length in ((3, 8), (7, 30)) if gaps else ():
        start = int(rng.integers(20, n_frames - length - 20))
        trial.positions[start : start + length, marker] = np.nan
    return trial


def read_pair(path: Path):
    t = mio.read(path)
    return t.labels, t.positions


def assert_same_file(a: Path, b: Path) -> None:
    """Same labels and the same positions (as read back) in both files."""
    la, pa = read_pair(a)
    lb, pb = read_pair(b)
    assert la == lb
    np.testing.assert_array_equal(pa, pb)
