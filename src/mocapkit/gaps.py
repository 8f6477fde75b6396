"""Runs of missing samples."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Gap(NamedTuple):
    marker: int
    start: int  # first missing frame (0-based row)
    length: int  # number of missing frames


def missing_runs(missing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and length of every run of True in a (F,) bool array."""
    m = np.concatenate([[False], np.asarray(missing, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    starts, stops = edges[::2], edges[1::2]
    return starts, stops - starts


def find_gaps(missing: np.ndarray, interior: bool = True) -> list[Gap]:
    """Gaps of each marker.

    Parameters
    ----------
    missing : (F, M) ndarray of bool
        True where a sample is missing (``Trial.missing``).
    interior : bool
        Only gaps with an observed sample on both sides (the ones a fill can bridge).

    Returns
    -------
    list of Gap
        Sorted by marker, then start.
    """
    missing = np.asarray(missing, dtype=bool)
    n_frames = missing.shape[0]
    gaps = []
    for m in range(missing.shape[1]):
        for s, n in zip(*missing_runs(missing[:, m]), strict=True):
            if interior and (s == 0 or s + n == n_frames):
                continue
            gaps.append(Gap(m, int(s), int(n)))
    return gaps
