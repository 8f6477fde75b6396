"""Using the trajectory fragments of the input: capture software joins points over frames
into unlabeled trajectories (``*12``); a fragment is one marker until it is wrongly joined.

A fragment takes the label most of its frames got; where the labels show two long runs of
different markers, the fragment was wrongly joined and is split between them.
"""

from __future__ import annotations

import numpy as np


def fragment_ids(channel: np.ndarray, frame_of: np.ndarray) -> np.ndarray:
    """(N,) fragment of every point: a run of consecutive frames of one input channel.

    Parameters
    ----------
    channel : (N,) ndarray of int
        Input trajectory of each point (``PointCloudSequence.source["channel"]``).
    frame_of : (N,) ndarray of int
        Frame of each point.
    """
    channel = np.asarray(channel, dtype=np.int64)
    frame_of = np.asarray(frame_of, dtype=np.int64)
    order = np.lexsort((frame_of, channel))
    c, f = channel[order], frame_of[order]
    new = np.ones(order.size, dtype=bool)
    new[1:] = (c[1:] != c[:-1]) | (f[1:] != f[:-1] + 1)
    ids = np.empty(order.size, dtype=np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids


def _runs(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and length of every run of equal values."""
    if values.size == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    edge = np.flatnonzero(np.diff(values)) + 1
    starts = np.concatenate([[0], edge])
    return starts, np.diff(np.concatenate([starts, [values.size]]))


def _vote_one(lab: np.ndarray, min_run: int) -> tuple[np.ndarray, int]:
    """Labels of one fragment (in frame order) after voting, and the number of splits."""
    known = np.flatnonzero(lab >= 0)
    if known.size == 0:
        return lab, 0
    # drop the shortest runs of other labels (tracker noise) until every run left is long
    while True:
        starts, lengths = _runs(lab[known])
        weak = lengths < min_run
        if not weak.any() or weak.all():
            break
        cut = np.repeat(weak & (lengths == lengths[weak].min()), lengths)
        known = known[~cut]
    if weak.all():
        values = np.unique(lab[known])
        if values.size == 1:  # a short fragment labeled the same wherever it was labeled
            return np.full_like(lab, values[0]), 0
        return lab, 0
    strong = ~weak
    # strong runs, in frame positions of the fragment, merged when they name one marker
    segs: list[list[int]] = []  # [label, first, last]
    for s, n in zip(starts[strong], lengths[strong], strict=True):
        label, first, last = int(lab[known[s]]), int(known[s]), int(known[s + n - 1])
        if segs and segs[-1][0] == label:
            segs[-1][2] = last
        else:
            segs.append([label, first, last])
    out = np.full_like(lab, -1)
    for k, (label, first, last) in enumerate(segs):
        lo = 0 if k == 0 else first
        hi = lab.size - 1 if k == len(segs) - 1 else last
        out[lo : hi + 1] = label
    # between two segments of different markers the join happened somewhere: keep only
    # the tracker's own labels that agree with one side
    for (la, _, ea), (lb, sb, _) in zip(segs[:-1], segs[1:], strict=True):
        between = np.arange(ea + 1, sb)
        agree = (lab[between] == la) | (lab[between] == lb)
        out[between] = np.where(agree, lab[between], -1)
    return out, len(segs) - 1


def vote_fragments(
    labels: np.ndarray, fragments: np.ndarray, frame_of: np.ndarray, min_run: int = 5
) -> tuple[np.ndarray, int]:
    """Label whole fragments by majority, splitting wrongly joined ones.

    Parameters
    ----------
    labels : (N,) ndarray of int
        Slot of each point after tracking, -1 unlabeled.
    fragments : (N,) ndarray of int
        Fragment of each point (:func:`fragment_ids`).
    frame_of : (N,) ndarray of int
    min_run : int
        Frames a run of one label needs to count as evidence (shorter runs are noise).

    Returns
    -------
    labels : (N,) ndarray of int
        A slot is never given to two points of one frame: where voting would, the point
        the tracker had given it keeps it.
    splits : int
        Fragments cut where they were wrongly joined.
    """
    labels = np.asarray(labels, dtype=np.int64)
    order = np.lexsort((frame_of, fragments))
    frag = np.asarray(fragments)[order]
    bounds = np.flatnonzero(np.diff(frag)) + 1
    out = labels.copy()
    splits = 0
    for seg in np.split(order, bounds):
        voted, n = _vote_one(labels[seg], min_run)
        out[seg] = voted
        splits += n
    return _resolve(out, labels, np.asarray(frame_of)), splits


def _resolve(voted: np.ndarray, tracked: np.ndarray, frame_of: np.ndarray) -> np.ndarray:
    """Where two points of a frame hold one slot, keep it on the one the tracker chose."""
    has = np.flatnonzero(voted >= 0)
    key = frame_of[has] * (voted.max() + 1) + voted[has]
    values, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    clash = counts[inverse] > 1
    out = voted.copy()
    drop = has[clash & (voted[has] != tracked[has])]
    out[drop] = -1
    # still two (neither was the tracker's choice): a missing label beats a wrong one
    has = np.flatnonzero(out >= 0)
    key = frame_of[has] * (voted.max() + 1) + out[has]
    values, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    out[has[counts[inverse] > 1]] = -1
    return out
