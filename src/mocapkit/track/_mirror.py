"""Mirrored rigid groups: a group whose markers can exchange places without changing any
distance among them (a head band's four markers: left and right exchanged is the band
turned upside down) is read against the markers around it.

A labeling by link ranges keeps every distance of such a group either way round; the
template's reference pose tells which way is right once the group's neighbours are
aligned with it too: turned upside down, the band carries the neck and shoulders to the
other side of the head. On Qualisys.c3d (bench_label_transfer (c), unlabeled
trajectories), the head band was labeled mirrored for the whole trial: 7.4 % of the
labels wrong.
"""

from __future__ import annotations

from itertools import permutations

import numpy as np

from mocapkit._geometry import pairwise_distances, rigid_align
from mocapkit.track._shape import _runs

MAX_GROUP = 6  # markers: larger groups are asymmetric in practice (and 7! orders)
CONTEXT = 4  # neighbours outside the group that the group is read against
MIN_CONTEXT = 3  # of them labeled in a frame for it to count
SYMMETRY_MM, SYMMETRY_REL = 3.0, 0.03  # distances an exchange keeps, within
MIN_RUN = 5  # frames: a shorter stretch says nothing either way
MOST = 0.8  # of a stretch's frames that must prefer the exchange
CLEAR = 0.5  # the exchanged order fits this much better (RMS), or it is not taken


def symmetries(reference: np.ndarray, mm: float = 1.0) -> list[np.ndarray]:
    """Orders of a group's markers (k, 3), other than their own, that keep every
    distance among them within :data:`SYMMETRY_MM` (times ``mm``, data units per mm)
    + :data:`SYMMETRY_REL`."""
    k = len(reference)
    if not 3 <= k <= MAX_GROUP or not np.isfinite(reference).all():
        return []
    d = pairwise_distances(reference)
    tol = SYMMETRY_MM * mm + SYMMETRY_REL * d
    out = []
    for order in permutations(range(k)):
        p = np.array(order)
        if (p != np.arange(k)).any() and (np.abs(d[p][:, p] - d) <= tol).all():
            out.append(p)
    return out


def candidate_groups(reference: np.ndarray, size: int = 4) -> list[np.ndarray]:
    """Each marker with its ``size - 1`` nearest in the reference pose, once each: the
    sets to look for a symmetry in (:func:`symmetries`; a head band, a pelvis). Rigid
    groups learned from a trial are no guide: a head held still on the trunk is one
    group with it."""
    ok = np.nonzero(np.isfinite(reference).all(axis=1))[0]
    if len(ok) < size + MIN_CONTEXT:
        return []
    d = np.linalg.norm(reference[ok, None] - reference[None, ok], axis=2)
    sets = {tuple(sorted(ok[np.argsort(row)[:size]].tolist())) for row in d}
    return [np.array(s) for s in sorted(sets)]


def _context(reference: np.ndarray, group: np.ndarray) -> np.ndarray:
    """The :data:`CONTEXT` slots nearest the group's centre in the reference pose."""
    centre = reference[group].mean(axis=0)
    d = np.linalg.norm(reference - centre, axis=1)
    d[group] = np.inf
    d[~np.isfinite(d)] = np.inf
    near = np.argsort(d)[:CONTEXT]
    return near[np.isfinite(d[near])]


def _misfit(reference: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(F,) RMS distance of poses (F, k, 3) (NaN: not labeled) from the reference
    (k, 3) after the best rigid fit of each."""
    w = np.isfinite(pose).all(axis=2).astype(float)
    y = np.nan_to_num(pose)
    r, t = rigid_align(np.broadcast_to(reference, y.shape), y, w)
    moved = np.einsum("fij,kj->fki", r, reference) + t[:, None]
    err = ((moved - y) ** 2).sum(axis=2)
    return np.sqrt((err * w).sum(axis=1) / np.maximum(w.sum(axis=1), 1))


def repair_mirrored_groups(
    assigned: np.ndarray,
    points: np.ndarray,
    reference: np.ndarray,
    groups: list[np.ndarray] | None = None,
    mm: float = 1.0,
) -> tuple[np.ndarray, int]:
    """Exchange the labels of symmetric rigid groups over stretches where the exchanged
    order, with the group's neighbours, fits the reference pose clearly better.

    Parameters
    ----------
    assigned : (F, T) ndarray of int64
        Point (row of ``points``) of each slot in each frame, -1 where none.
    points : (N, 3) ndarray
    reference : (T, 3) ndarray
        Reference pose of every slot, NaN where none.
    groups : list of (k,) ndarray of int, optional
        Sets of slots to check (default :func:`candidate_groups`).
    mm : float
        Data units per mm.

    Returns
    -------
    assigned : (F, T) ndarray
        A repaired copy.
    exchanged : int
        Stretches exchanged.
    """
    out = assigned.copy()
    n = 0
    for group in candidate_groups(reference) if groups is None else groups:
        group = np.asarray(group, dtype=np.int64)
        orders = symmetries(reference[group], mm)
        if not orders:
            continue
        near = _context(reference, group)
        if len(near) < MIN_CONTEXT:
            continue
        n += _repair_group(out, points, group, near, orders, reference)
    return out, n


def _repair_group(out, points, group, near, orders, reference) -> int:
    """:func:`repair_mirrored_groups` for one group, its neighbours ``near`` and the
    orders that keep its distances; ``out`` is changed in place."""
    k = len(group)
    idx = out[:, np.concatenate([group, near])]
    pose = np.where((idx >= 0)[..., None], points[np.maximum(idx, 0)], np.nan)
    whole = (idx[:, :k] >= 0).all(axis=1) & ((idx[:, k:] >= 0).sum(axis=1) >= MIN_CONTEXT)
    if whole.sum() < MIN_RUN:
        return 0
    ref = reference[np.concatenate([group, near])]
    now = np.full(len(out), np.inf)
    now[whole] = _misfit(ref, pose[whole])
    alt = np.full((len(orders), len(out)), np.inf)
    for i, p in enumerate(orders):
        turned = pose[whole].copy()
        turned[:, :k] = turned[:, p]
        alt[i, whole] = _misfit(ref, turned)
    n = 0
    # by whole stretches: a labeling turns about where the group was found again
    for f0, f1 in _runs(whole):
        if f1 - f0 < MIN_RUN:
            continue
        share = (alt[:, f0:f1] < CLEAR * now[f0:f1]).mean(axis=1)
        fit = np.median(alt[:, f0:f1], axis=1)
        fit[share < MOST] = np.inf
        best = int(np.argmin(fit))
        if np.isfinite(fit[best]):
            out[f0:f1, group] = out[f0:f1, group[orders[best]]]
            n += 1
    return n
