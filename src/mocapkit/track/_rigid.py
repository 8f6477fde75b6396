"""Rigid templates: learning their reference pose from the data, and the extra links a
reference gives the tracker.

A seed link table may list a single link for some marker of a rigid board; identification
then cannot place that marker reliably (one distance fixes it only on a sphere). A rigid
object's reference pose gives every pairwise distance, which identification uses when the
template has rigid groups, and which the tracker uses as extra links.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template.model import ABSOLUTE, Template
from mocapkit.trial import PointCloudSequence

RIGID_SPREAD = 0.01  # links varying less than 1 % of their length: a rigid object


def is_rigid(template: Template) -> bool:
    """Whether a template describes one rigid object: a rigid group holds all its markers,
    or every link's length range is within 1 % of its length (a seed table lists exact
    lengths). A body template with rigid groups for some segments is not one."""
    if any(set(g) >= set(template.marker_names) for g in template.rigid_groups):
        return True
    if not template.links:
        return False
    lo = np.array([link.min for link in template.links])
    hi = np.array([link.max for link in template.links])
    return bool(np.all(hi - lo <= RIGID_SPREAD * np.maximum(hi, 1e-12)))


def learn_references(
    seq: PointCloudSequence, templates: Sequence[Template], *, n_frames: int = 300
) -> tuple[list[Template], dict[str, int]]:
    """Give every rigid template without a reference pose one learned from the data.

    The poses come from :func:`mocapkit.identify.estimate_reference` (complete instances
    identified in the first ``n_frames`` frames, rigidly aligned, median), all such
    templates at once so that they do not take each other's points. A template with too
    few complete instances is retried alone and kept as it is if that fails too.

    Parameters
    ----------
    seq : PointCloudSequence
    templates : list of Template
    n_frames : int

    Returns
    -------
    templates : list of Template
        The templates, learned ones replaced by copies with ``reference`` and
        ``rigid_groups`` set.
    learned : dict
        Name of each learned template -> number of complete instances used.
    """
    from mocapkit.identify import estimate_reference

    out = list(templates)
    todo = [k for k, t in enumerate(out) if t.reference is None and is_rigid(t)]
    if not todo:
        return out, {}
    try:
        new = estimate_reference(seq, [out[k] for k in todo], n_frames=n_frames)
        for k, t in zip(todo, new, strict=True):
            out[k] = t
    except MocapkitError:
        for k in todo:
            try:
                out[k] = estimate_reference(seq, out[k], n_frames=n_frames)
            except MocapkitError:
                continue
    learned = {
        out[k].name: int(out[k].extra.get("reference_frames", 0))
        for k in todo
        if out[k].reference is not None
    }
    return out, learned


def tracking_links(template: Template) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Links the tracker checks: the template's, plus, for a rigid template
    (:func:`is_rigid`) with a reference pose, every other pair of markers within one rigid
    group, with the reference length and the template's tolerance.

    Returns
    -------
    index : (K, 2) ndarray of int
        Marker pairs.
    lo, hi : (K,) ndarray
        Accepted lengths.
    """
    index = np.asarray(template.link_index, dtype=np.int64).reshape(-1, 2)
    lo, hi = template.link_bounds()
    ref = template.reference
    if ref is None or not template.rigid_groups or not is_rigid(template):
        return index, lo, hi
    ref = np.asarray(ref, dtype=np.float64)
    have = {(min(a, b), max(a, b)) for a, b in index.tolist()}
    extra = []
    for group in template.rigid_groups:
        members = sorted(template.index(m) for m in group)
        extra += [
            (a, b)
            for i, a in enumerate(members)
            for b in members[i + 1 :]
            if (a, b) not in have and np.isfinite(ref[[a, b]]).all()
        ]
    if not extra:
        return index, lo, hi
    pairs = np.array(extra, dtype=np.int64)
    d = np.linalg.norm(ref[pairs[:, 0]] - ref[pairs[:, 1]], axis=1)
    tol = float(template.tolerance)
    if template.tolerance_mode == ABSOLUTE:
        elo, ehi = np.maximum(d - tol, 0.0), d + tol
    else:
        elo, ehi = d * (1.0 - tol), d * (1.0 + tol)
    return (np.concatenate([index, pairs]), np.concatenate([lo, elo]), np.concatenate([hi, ehi]))
