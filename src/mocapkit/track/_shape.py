"""Swaps that motion cannot see: two close markers (toe and fifth metatarsal, two wrist
markers) whose labels were exchanged at an occlusion, each then tracked smoothly.

The template's link ranges are too wide to tell them apart, but the trial's own link
lengths are not: over the frames of one labeled run, a link of a foot or a hand keeps its
length to within a few millimetres. Each run in which two linked markers are both labeled is
scored with its labels as they are and exchanged, against the median
length of every link in the trial, and exchanged when that fits clearly better. (Giving
the run of a marker whose partner is unlabeled to the partner instead made wrong labels
on clean trials.)
"""

from __future__ import annotations

import warnings

import numpy as np

CLIP = 25.0  # largest squared z-score one link adds per frame (an outlier is one link)
RIGID_SPREAD = 0.05  # handedness is trusted on four markers whose lengths vary this little


def link_statistics(
    pos: np.ndarray, link: np.ndarray, floor: float
) -> tuple[np.ndarray, np.ndarray]:
    """Median and robust spread (at least ``floor``) of each link's length (L,)."""
    d = np.linalg.norm(pos[:, link[:, 0]] - pos[:, link[:, 1]], axis=2)
    with warnings.catch_warnings():  # all-NaN links: never measured
        warnings.simplefilter("ignore", RuntimeWarning)
        mu = np.nanmedian(d, axis=0)
        mad = np.nanmedian(np.abs(d - mu), axis=0)
    sd = np.where(np.isnan(mad), np.inf, np.maximum(1.4826 * mad, floor))
    return np.nan_to_num(mu), sd


def _fit(
    pos: np.ndarray,
    at: np.ndarray,
    slot: int,
    skip: int,
    link: np.ndarray,
    mu: np.ndarray,
    sd: np.ndarray,
) -> np.ndarray:
    """(F,) squared z-scores of the links of ``slot`` (but the one to ``skip``) with the
    slot placed at ``at`` (F, 3); NaN where no such link has both ends."""
    rows = np.flatnonzero(((link == slot).any(axis=1)) & ~((link == skip).any(axis=1)))
    if rows.size == 0:
        return np.full(len(pos), np.nan)
    other = np.where(link[rows, 0] == slot, link[rows, 1], link[rows, 0])
    d = np.linalg.norm(pos[:, other] - at[:, None], axis=2)
    z2 = np.minimum(((d - mu[rows]) / sd[rows]) ** 2, CLIP)
    have = ~np.isnan(z2)
    out = np.where(have, z2, 0.0).sum(axis=1)
    out[~have.any(axis=1)] = np.nan
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def repair_by_shape(
    assigned: np.ndarray,
    points: np.ndarray,
    link: np.ndarray,
    *,
    floor: float,
    reference: np.ndarray | None = None,
    min_run: int = 3,
    min_part: int = 12,
    ratio: float = 0.25,
) -> tuple[np.ndarray, int]:
    """Exchange the labels of linked markers over runs in which both are labeled and the
    trial's link lengths say they are exchanged.

    Parameters
    ----------
    assigned : (F, T) ndarray of int
        Point of each slot in each frame, -1 for none.
    points : (N, 3) ndarray
    link : (L, 2) ndarray of int
        Slot pairs whose length is checked (one instance's links never join another's).
    floor : float
        Smallest spread of a link's length (data units): reconstruction noise.
    reference : (T, 3) ndarray, optional
        Reference pose of every slot (NaN where unknown): two markers that their
        neighbours cannot tell apart by distance (toe and fifth metatarsal, equally far
        from heel and ankle) are told apart by handedness, the sign of the volume they
        span with two common neighbours, where the reference has a clear one.
    min_run : int
        Frames a run needs to be judged.
    min_part : int
        Frames a part of a run needs to be exchanged alone.
    ratio : float
        Exchanged when the run's summed squared z-scores drop below this fraction.

    Returns
    -------
    assigned : (F, T) ndarray of int
        A repaired copy.
    n : int
        Runs exchanged.
    """
    out = np.array(assigned, dtype=np.int64, copy=True)
    pos = np.full(out.shape + (3,), np.nan)
    ok = out >= 0
    pos[ok] = points[out[ok]]
    mu, sd = link_statistics(pos, link, floor)
    quads = None if reference is None else _quads(link, np.asarray(reference, float))
    n = 0
    for a, b in sorted({(min(p), max(p)) for p in link.tolist()}):
        both = (out[:, a] >= 0) & (out[:, b] >= 0)
        for f0, f1 in _runs(both):
            if f1 - f0 < min_run:
                continue
            now, alt = _scores(pos, a, b, f0, f1, link, mu, sd)
            if _exchanged(now, alt, ratio):
                _exchange(out, pos, points, a, b, f0, f1)
                n += 1
                continue
            # the exchange may cover part of the run only (a gap the backward pass
            # filled): the stretches where nearly every frame fits better exchanged
            better = _close(alt < ratio * now, 2)
            for g0, g1 in _runs(better):
                if g1 - g0 >= min_part and _exchanged(now[g0:g1], alt[g0:g1], ratio):
                    _exchange(out, pos, points, a, b, f0 + g0, f0 + g1)
                    n += 1
        if quads is not None:
            n += _repair_handedness(
                out, pos, points, a, b, quads.get((a, b), []), min_part, now_alt=(link, mu, sd)
            )
    return out, n


def _close(mask: np.ndarray, gap: int) -> np.ndarray:
    """``mask`` with holes of at most ``gap`` frames between two true runs filled."""
    out = mask.copy()
    runs = _runs(mask)
    for (_, e0), (s1, _) in zip(runs[:-1], runs[1:], strict=True):
        if s1 - e0 <= gap:
            out[e0:s1] = True
    return out


def _scores(
    pos: np.ndarray,
    a: int,
    b: int,
    f0: int,
    f1: int,
    link: np.ndarray,
    mu: np.ndarray,
    sd: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(F,) summed squared z-scores of the links of ``a`` and ``b`` over frames
    ``f0:f1``, with their labels as they are and exchanged."""
    p = pos[f0:f1]
    now = _fit(p, p[:, a], a, b, link, mu, sd) + _fit(p, p[:, b], b, a, link, mu, sd)
    alt = _fit(p, p[:, a], b, a, link, mu, sd) + _fit(p, p[:, b], a, b, link, mu, sd)
    return now, alt


def _exchanged(now: np.ndarray, alt: np.ndarray, ratio: float) -> bool:
    """Whether exchanged labels fit clearly better: in sum, and in 80% of the frames."""
    have = ~(np.isnan(now) | np.isnan(alt))
    if np.count_nonzero(have) < max(3, 0.5 * now.size):
        return False
    return bool(
        alt[have].sum() < ratio * now[have].sum() and np.mean(alt[have] < now[have]) >= 0.8
    )


def _exchange(
    out: np.ndarray, pos: np.ndarray, points: np.ndarray, a: int, b: int, f0: int, f1: int
) -> None:
    rows = slice(f0, f1)
    out[rows, a], out[rows, b] = out[rows, b].copy(), out[rows, a].copy()
    for s in (a, b):
        col = out[rows, s]
        pos[rows, s] = np.where((col >= 0)[:, None], points[np.maximum(col, 0)], np.nan)


def _volume(pos: np.ndarray, a: int, b: int, c: int, d: int) -> np.ndarray:
    """Signed volume spanned by b, c, d seen from a (frames first): it changes sign
    when a and b are exchanged."""
    u, v, w = (pos[..., x, :] - pos[..., a, :] for x in (b, c, d))
    return np.einsum("...i,...i->...", u, np.cross(v, w))  # u . (v x w)


def _quads(link: np.ndarray, ref: np.ndarray) -> dict[tuple[int, int], list]:
    """For each linked pair (a, b), common linked neighbours (c, d), linked to each
    other, with which the reference spans a clear volume: ((c, d), its sign)."""
    pairs = {(min(p), max(p)) for p in link.tolist()}
    nb: dict[int, set[int]] = {}
    for x, y in pairs:
        nb.setdefault(x, set()).add(y)
        nb.setdefault(y, set()).add(x)
    out: dict[tuple[int, int], list] = {}
    for a, b in pairs:
        common = sorted((nb[a] & nb[b]) - {a, b})
        for i, c in enumerate(common):
            for d in common[i + 1 :]:
                if (min(c, d), max(c, d)) not in pairs or not np.isfinite(ref[[a, b, c, d]]).all():
                    continue
                v = float(_volume(ref, a, b, c, d))
                edges = [np.linalg.norm(ref[x] - ref[a]) for x in (b, c, d)]
                # clearly off the plane: a sixth of the box its edges span
                if abs(v) > np.prod(edges) / 6.0:
                    out.setdefault((a, b), []).append(((c, d), np.sign(v)))
    return out


def _repair_handedness(
    out: np.ndarray,
    pos: np.ndarray,
    points: np.ndarray,
    a: int,
    b: int,
    quads: list,
    min_part: int,
    now_alt: tuple,
) -> int:
    """Exchange a and b over stretches where every clear volume they span with common
    neighbours of one rigid cluster (a foot: heel, ankle, toe, fifth metatarsal) has the
    reference's opposite sign, and distances do not object."""
    link, mu, sd = now_alt
    row = {(min(p), max(p)): k for k, p in enumerate(link.tolist())}

    def rigid(*m: int) -> bool:  # every pair linked, each length steady within 5%
        ks = [row.get((min(x, y), max(x, y))) for i, x in enumerate(m) for y in m[i + 1 :]]
        return all(k is not None and sd[k] <= RIGID_SPREAD * mu[k] for k in ks)

    quads = [q for q in quads if rigid(a, b, *q[0])]
    if not quads:
        return 0
    n = 0
    both = (out[:, a] >= 0) & (out[:, b] >= 0)
    for f0, f1 in _runs(both):
        if f1 - f0 < min_part:
            continue
        p = pos[f0:f1]
        votes = np.zeros(f1 - f0)
        count = np.zeros(f1 - f0)
        for (c, d), sign in quads:
            v = _volume(p, a, b, c, d)
            have = ~np.isnan(v)
            votes[have] += np.sign(v[have]) * sign
            count[have] += 1
        known = count > 0
        agree = known & (votes == count)
        # stretches without an agreeing frame (frames with a neighbour hidden are not
        # evidence either way), judged by the frames that are known
        for g0, g1 in _runs(~agree):
            flipped = known[g0:g1] & (votes[g0:g1] == -count[g0:g1])
            if np.count_nonzero(flipped) < min_part or np.count_nonzero(
                flipped
            ) < 0.9 * np.count_nonzero(known[g0:g1]):
                continue
            now, alt = _scores(pos, a, b, f0 + g0, f0 + g1, *now_alt)
            have = ~(np.isnan(now) | np.isnan(alt))
            if have.any() and alt[have].sum() > 1.25 * now[have].sum() + have.sum():
                continue  # the distances say they are not exchanged
            _exchange(out, pos, points, a, b, f0 + g0, f0 + g1)
            n += 1
    return n
