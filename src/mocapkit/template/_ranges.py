"""Link ranges no wider than needed.

A template must accept a fraction ``target`` of the trial's fully visible frames, so it may
let ``B = floor((1 - target) N)`` of those ``N`` frames go. The frames let go are chosen
greedily: each time, the frame whose removal narrows the ranges the most (a mislabel or a
glitch sits at the extreme of the links it touches). Each link's range then spans the kept
fully visible frames, and the robust order statistics ``[q_p, q_(1-p)]`` of its samples in
the other frames, where only some markers are seen.
"""

from __future__ import annotations

import math

import numpy as np

from mocapkit.template._lengths import robust_range


def frames_to_let_go(d: np.ndarray, budget: int) -> np.ndarray:
    """Rows of ``d`` : (N, K) fully observed lengths to leave out, at most ``budget``.

    Greedy: the row whose removal shrinks the sum of the column extents the most, as long as
    that shrinks them at all.
    """
    n, k = d.shape
    if budget <= 0 or n < 2 or k == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(d, axis=0, kind="stable")  # (N, K) rows by length, per link
    lo_at = np.zeros(k, dtype=np.int64)  # position in `order` of each link's current min
    hi_at = np.full(k, n - 1, dtype=np.int64)
    gone = np.zeros(n, dtype=bool)
    cols = np.arange(k)
    out = []
    for _ in range(min(budget, n - 1)):
        lo_row, hi_row = order[lo_at, cols], order[hi_at, cols]
        # value once the current extreme is gone: the next row not yet let go
        next_lo, next_hi = lo_at + 1, hi_at - 1
        while (bump := gone[order[np.minimum(next_lo, n - 1), cols]] & (next_lo < n - 1)).any():
            next_lo += bump
        while (bump := gone[order[np.maximum(next_hi, 0), cols]] & (next_hi > 0)).any():
            next_hi -= bump
        gain_lo = d[order[np.minimum(next_lo, n - 1), cols], cols] - d[lo_row, cols]
        gain_hi = d[hi_row, cols] - d[order[np.maximum(next_hi, 0), cols], cols]
        gain = np.zeros(n)
        np.add.at(gain, lo_row, gain_lo)
        np.add.at(gain, hi_row, gain_hi)
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        gone[best] = True
        out.append(best)
        lo_at = np.where(lo_row == best, next_lo, lo_at)
        hi_at = np.where(hi_row == best, next_hi, hi_at)
    return np.array(out, dtype=np.int64)


def fit_ranges(
    d: np.ndarray, full: np.ndarray, target: float, fraction: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K,) min and max of each link, and the fully visible frames let go.

    d : (F, K) lengths (NaN where an end is missing); full : (F,) bool, the fully visible
    frames; ``fraction`` is the share of samples trimmed from each end outside them.
    """
    rows = np.flatnonzero(full)
    budget = math.floor((1.0 - target) * len(rows) + 1e-9)
    gone = rows[frames_to_let_go(d[rows], budget)]
    kept = d[np.setdiff1d(rows, gone)]
    lo, hi, _ = robust_range(d[~full], fraction)
    if len(kept):
        lo = np.fmin(lo, kept.min(axis=0))
        hi = np.fmax(hi, kept.max(axis=0))
    return lo, hi, gone
