"""Helpers of the gap-filling tests."""

from __future__ import annotations

import numpy as np

# 5 segments x 4 markers renamed so that the seed and Kucherenko protocols find theirs
CMU_NAMES = [
    "LFWT",
    "RFWT",
    "LBWT",
    "RBWT",  # segment 0: pelvis
    "LSHO",
    "LELB",
    "LWRA",
    "LWRB",  # segment 1
    "RSHO",
    "RELB",
    "RWRA",
    "RWRB",  # segment 2
    "LKNE",
    "LSHN",
    "LANK",
    "LHEE",  # segment 3
    "RKNE",
    "RSHN",
    "RANK",
    "RHEE",
]  # segment 4


def with_gaps(trial, gaps):
    """A copy with ``(marker, start, length)`` gaps, and the (F, M) mask of them."""
    out = trial.copy()
    mask = np.zeros(trial.missing.shape, dtype=bool)
    for m, s, n in gaps:
        mask[s : s + n, m] = True
    out.positions[mask] = np.nan
    return out, mask
