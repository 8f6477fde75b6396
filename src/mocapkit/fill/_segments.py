"""Which markers move together: distance variability, learned segments, template groups.

Markers on one rigid segment keep their mutual distances; the standard deviation of a
pair's distance over the trial (its *spread*) is therefore the natural measure of how well
one marker can stand in for another in pattern and rigid-body fills.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mocapkit.trial import Trial

_MAX_FRAMES = 1500  # frames sampled for the spread: the estimate is stable well before


def distance_spread(
    positions: np.ndarray, max_frames: int = _MAX_FRAMES
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of every pairwise marker distance.

    Parameters
    ----------
    positions : (F, M, 3) ndarray
        NaN where missing; frames are sampled evenly down to ``max_frames``.

    Returns
    -------
    mean, std : (M, M) ndarray
        Over the frames where both markers are observed; NaN for pairs never seen together
        (in at least 3 frames). The diagonal is 0.
    """
    pos = np.asarray(positions, dtype=np.float64)
    n_frames, n_markers = pos.shape[:2]
    if n_frames > max_frames:
        pos = pos[np.linspace(0, n_frames - 1, max_frames).astype(np.int64)]
    mean = np.full((n_markers, n_markers), np.nan)
    std = np.full((n_markers, n_markers), np.nan)
    for i in range(n_markers):
        d = np.linalg.norm(pos[:, i : i + 1] - pos, axis=2)  # (F', M), NaN where either missing
        n = np.isfinite(d).sum(axis=0)
        ok = n >= 3
        with np.errstate(invalid="ignore"):
            mean[i, ok] = np.nanmean(d[:, ok], axis=0)
            std[i, ok] = np.nanstd(d[:, ok], axis=0)
    np.fill_diagonal(mean, 0.0)
    np.fill_diagonal(std, 0.0)
    return mean, std


def learn_segments(
    trial: Trial, threshold: float = 0.04, spread: tuple[np.ndarray, np.ndarray] | None = None
) -> list[list[int]]:
    """Group markers that move as one body, by clustering their distance variability.

    Complete-linkage clustering of the relative spread ``std / mean`` of each pair's
    distance, cut at ``threshold`` (skin markers on one bone typically stay below 3-4 %).

    Returns
    -------
    list of list of int
        Trial columns of each segment, singletons included, largest first.
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    mean, std = distance_spread(trial.positions) if spread is None else spread
    n = mean.shape[0]
    if n < 2:
        return [[k] for k in range(n)]
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = std / mean
    rel = np.where(np.isfinite(rel), rel, 1.0)  # never seen together: unrelated
    rel = 0.5 * (rel + rel.T)
    np.fill_diagonal(rel, 0.0)
    labels = fcluster(
        linkage(squareform(rel, checks=False), method="complete"),
        t=threshold,
        criterion="distance",
    )
    groups = [np.flatnonzero(labels == c).tolist() for c in np.unique(labels)]
    return sorted(groups, key=len, reverse=True)


def segments_from_template(trial: Trial, templates: Sequence) -> list[list[int]]:
    """Trial columns of each template rigid group (or, without groups, each chain).

    Markers are matched by full or stripped label; template markers absent from the trial
    are skipped, and groups left with fewer than 2 markers are dropped (possibly all).
    """
    stripped = trial.stripped_labels
    column = {name: k for k, name in enumerate(stripped)}
    column.update({name: k for k, name in enumerate(trial.labels)})
    groups = []
    for tpl in templates:
        for group in tpl.rigid_groups or tpl.chains:
            cols = [column[n] for n in group if n in column]
            if len(cols) >= 2:
                groups.append(cols)
    return groups


def template_links(trial: Trial, templates: Sequence) -> list[tuple[int, int, float, float]]:
    """Template links between trial markers: ``(a, b, lo, hi)`` with tolerance applied."""
    column = {name: k for k, name in enumerate(trial.stripped_labels)}
    column.update({name: k for k, name in enumerate(trial.labels)})
    out = []
    for tpl in templates:
        lo, hi = tpl.link_bounds()
        for link, l, h in zip(tpl.links, lo, hi, strict=True):
            if link.a in column and link.b in column:
                out.append((column[link.a], column[link.b], float(l), float(h)))
    return out
