"""Label exchanges between markers of one instance: detection and repair.

A swap shows as two markers that each jump onto where the other just was (an acceleration
spike on both, with small cross displacements), often with link lengths out of range. The
tracker then follows the exchanged points, so one side of the jump is wrong up to where
either marker is unlabeled or the pair swaps back; the repair exchanges the labels on the
shorter side.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Swap(NamedTuple):
    frame: int  # first frame with exchanged labels
    a: int  # slots
    b: int
    end: int  # first frame after the exchanged run


def _positions(assigned: np.ndarray, points: np.ndarray) -> np.ndarray:
    pos = np.full(assigned.shape + (3,), np.nan)
    ok = assigned >= 0
    pos[ok] = points[assigned[ok]]
    return pos


def _predicted(pos: np.ndarray) -> np.ndarray:
    """(F, T, 3) constant-velocity prediction of each frame from the two before it
    (``2 x[t-1] - x[t-2]``, or ``x[t-1]`` where only that is known)."""
    pred = np.full_like(pos, np.nan)
    pred[1:] = pos[:-1]
    cv = 2.0 * pos[1:-1] - pos[:-2]
    ok = ~np.isnan(cv).any(axis=2)
    pred[2:][ok] = cv[ok]
    return pred


def detect_swaps(
    assigned: np.ndarray, points: np.ndarray, groups: list[np.ndarray], *, jump: float
) -> list[Swap]:
    """Find label exchanges.

    Parameters
    ----------
    assigned : (F, T) ndarray of int
        Point (row of ``points``) labeled with each slot in each frame, -1 for none.
    points : (N, 3) ndarray
    groups : list of (M,) ndarray of int
        Slots of each instance; swaps are looked for within one instance.
    jump : float
        Distance from its constant-velocity prediction (data units) beyond which a
        marker's move is suspect: reachable acceleration / rate^2.

    Returns
    -------
    list of Swap
        In frame order; ``end`` is where the exchanged run stops.
    """
    pos = _positions(assigned, points)
    pred = _predicted(pos)
    dev = np.linalg.norm(pos - pred, axis=2)  # (F, T), NaN where unknown
    with np.errstate(invalid="ignore"):
        suspect = dev > jump
    swaps = []
    for t in np.flatnonzero(suspect.sum(axis=1) >= 2):
        for g in groups:
            cand = g[suspect[t, g]]
            for i, a in enumerate(cand):
                for b in cand[i + 1 :]:
                    cross = np.linalg.norm(pos[t, a] - pred[t, b]) + np.linalg.norm(
                        pos[t, b] - pred[t, a]
                    )
                    # each landed where the other was going
                    if cross < 0.25 * (dev[t, a] + dev[t, b]):
                        swaps.append(Swap(int(t), int(a), int(b), 0))
    return [s._replace(end=_run_end(assigned, s, swaps)) for s in swaps]


def _run_end(assigned: np.ndarray, swap: Swap, swaps: list[Swap]) -> int:
    """The exchange lasts until either slot is unlabeled or the pair swaps back."""
    F = assigned.shape[0]
    later = [s.frame for s in swaps if s.frame > swap.frame and {s.a, s.b} & {swap.a, swap.b}]
    stop = min(later, default=F)
    lost = np.flatnonzero((assigned[swap.frame : stop][:, [swap.a, swap.b]] < 0).any(axis=1))
    return int(swap.frame + lost[0]) if lost.size else stop


def _swaps_back(swap: Swap, swaps: list[Swap]) -> bool:
    """Whether the same pair exchanges again where this run ends."""
    return any(s.frame == swap.end and {s.a, s.b} == {swap.a, swap.b} for s in swaps)


def _run_begin(assigned: np.ndarray, swap: Swap, done: list[Swap]) -> int:
    """First frame of the run before the swap: after the last frame where either slot was
    unlabeled, or the last repair touching the pair."""
    earlier = [s.frame for s in done if {s.a, s.b} & {swap.a, swap.b}]
    start = max(earlier, default=0)
    lost = np.flatnonzero((assigned[start : swap.frame][:, [swap.a, swap.b]] < 0).any(axis=1))
    return int(start + lost[-1] + 1) if lost.size else start


def repair_swaps(
    assigned: np.ndarray,
    points: np.ndarray,
    groups: list[np.ndarray],
    *,
    jump: float,
    max_rounds: int = 1000,
) -> tuple[np.ndarray, list[Swap]]:
    """Detect and undo label exchanges, earliest first (each repair can remove later
    detections: a pair that swapped back is then continuous).

    Returns
    -------
    assigned : (F, T) ndarray of int
        A repaired copy.
    swaps : list of Swap
        The exchanges undone.
    """
    out = np.array(assigned, dtype=np.int64, copy=True)
    done: list[Swap] = []
    for _ in range(max_rounds):
        found = [
            s
            for s in detect_swaps(out, points, groups, jump=jump)
            if not done or s.frame >= done[-1].frame
        ]
        if not found:
            break
        s = found[0]
        # A run between a swap and its swap-back is the exchanged one; otherwise the
        # labels on the shorter side of the jump are.
        begin = _run_begin(out, s, done)
        if _swaps_back(s, found) or s.end - s.frame <= s.frame - begin:
            rows = slice(s.frame, s.end)
        else:
            rows = slice(begin, s.frame)
        out[rows, s.a], out[rows, s.b] = out[rows, s.b].copy(), out[rows, s.a].copy()
        done.append(s)
    return out, done


def drop_spikes(
    assigned: np.ndarray, points: np.ndarray, *, jump: float
) -> tuple[np.ndarray, int]:
    """Unlabel single-frame excursions (a ghost taken for one frame): the marker leaves
    its path and comes straight back to it.

    Returns
    -------
    assigned : (F, T) ndarray of int
        A copy.
    dropped : int
    """
    pos = _positions(assigned, points)
    out = np.array(assigned, dtype=np.int64, copy=True)
    if len(pos) < 3:
        return out, 0
    here = np.linalg.norm(pos[1:-1] - pos[:-2], axis=2) + np.linalg.norm(
        pos[2:] - pos[1:-1], axis=2
    )
    across = np.linalg.norm(pos[2:] - pos[:-2], axis=2)
    with np.errstate(invalid="ignore"):
        spike = (here - across > 2.0 * jump) & (here > 4.0 * across)
    f, t = np.nonzero(spike)
    out[f + 1, t] = -1
    return out, int(f.size)
