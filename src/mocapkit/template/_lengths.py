"""Marker-pair lengths of a trial: which trial columns a template's markers are, the lengths
of its links frame by frame, robust ranges, and how many frames a template accepts."""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template
from mocapkit.trial import Trial, split_subject
from mocapkit.units import mm_per_unit

_JOINT_CENTRE = re.compile(
    r"(JC|JointCent(re|er)|CentreOfMass|CenterOfMass)"
    r"(Floor)?$"
)


def mm_to_units(units: str) -> float:
    """How many trial units make one millimetre."""
    return 1.0 / mm_per_unit(units)


_AXES = (("O", "A", "L", "P"), ("_X", "_Y", "_Z"))  # segment points of Vicon models


def virtual_points(labels: list[str]) -> set[str]:
    """Labels of points that a model computed rather than a camera saw, by name.

    Plug-in Gait and BodyBuilder write each segment as four points ``XXXO``, ``XXXA``,
    ``XXXL``, ``XXXP`` (origin, anterior, lateral, proximal) or as axis points ``XXX_X``,
    ``XXX_Y``, ``XXX_Z``; models also write joint centres (``LHJC``, ``LKneeJC``) and the
    centre of mass.
    """
    stripped = {split_subject(s)[1] for s in labels}
    out = set()
    for label in labels:
        name = split_subject(label)[1]
        for axes in _AXES:
            end = next((a for a in axes if name.endswith(a)), None)
            if (
                end
                and len(name) > len(end)
                and all(name[: -len(end)] + a in stripped for a in axes)
            ):
                out.add(label)
        if _JOINT_CENTRE.search(name):
            out.add(label)
    return out


def observed_positions(trial: Trial, cols) -> np.ndarray:
    """(F, M, 3) positions of some columns as observed: samples that mocapkit filled, and
    exact ``(0, 0, 0)`` samples (several exporters write a missing marker at the origin),
    are missing."""
    x = trial.positions[:, cols].copy()
    x[(x == 0).all(axis=2) | trial.filled[:, cols]] = np.nan
    return x


def _computed(x: np.ndarray) -> np.ndarray:
    """(M,) bool for columns of ``x`` : (F, M, 3) that no camera saw: a coordinate that never
    changes (scalars stored as points, force-plate corners), or an exact copy of an earlier
    column (models write some points twice)."""
    with np.errstate(invalid="ignore"):
        n = np.sum(~np.isnan(x[..., 0]), axis=0)
        still = ((np.nanmax(x, axis=0) - np.nanmin(x, axis=0)) == 0).any(axis=1) & (n >= 10)
    out = still.copy()
    m = x.shape[1]
    for j in range(m):
        for i in range(j):
            if out[i] or n[i] < 10:
                continue
            both = ~np.isnan(x[:, i, 0]) & ~np.isnan(x[:, j, 0])
            if both.sum() >= 10 and np.array_equal(x[both, i], x[both, j]):
                out[j] = True
                break
    return out


def computed_columns(trial: Trial, keep: Iterable[str] = ()) -> list[int]:
    """Trial columns that a model computed rather than a camera saw: a C3D's model
    outputs (POINT:ANGLES, FORCES, MOMENTS, POWERS, SCALARS) and, by name, the segment
    and joint-centre points models write (:func:`virtual_points`); less those whose
    marker name (``Subject:`` prefix dropped) is in ``keep`` (a template's markers)."""
    skip = set(trial.source.get("model_outputs", [])) | virtual_points(trial.labels)
    keep = set(keep)
    return [
        k
        for k, label in enumerate(trial.labels)
        if (label in skip or split_subject(label)[1] in skip)
        and split_subject(label)[1] not in keep
    ]


def raw_marker_columns(trial: Trial) -> list[int]:
    """Trial columns that hold real markers: labeled, seen, and neither a model output
    (angles, forces, scalars, bones, joint centres) nor a copy of another column."""
    skip = set(trial.source.get("model_outputs", [])) | virtual_points(trial.labels)
    x = observed_positions(trial, slice(None))
    seen = ~np.isnan(x[..., 0]).all(axis=0)
    cand = [
        k
        for k, label in enumerate(trial.labels)
        if seen[k]
        and not trial.unlabeled[k]
        and label not in skip
        and split_subject(label)[1] not in skip
    ]
    computed = _computed(x[:, cand]) if cand else np.zeros(0, dtype=bool)
    return [k for k, c in zip(cand, computed, strict=True) if not c]


def template_columns(template: Template, trial: Trial) -> np.ndarray:
    """(M,) trial column of each template marker (``Name:Marker`` first, then ``Marker``)."""
    full = {label: k for k, label in enumerate(trial.labels)}
    stripped: dict[str, list[int]] = {}
    for k, label in enumerate(trial.labels):
        stripped.setdefault(split_subject(label)[1], []).append(k)
    cols = []
    for name in template.marker_names:
        k = full.get(f"{template.name}:{name}", full.get(name))
        if k is None:
            hits = stripped.get(name, [])
            if len(hits) != 1:
                raise MocapkitError(
                    f"template {template.name!r}: marker {name!r} is "
                    + (
                        "not in the trial"
                        if not hits
                        else "ambiguous in the trial (several subjects)"
                    )
                )
            k = hits[0]
        cols.append(k)
    return np.array(cols, dtype=np.int64)


def pair_lengths(positions: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(F, K) distance of each marker pair in each frame (NaN where either is missing).

    positions : (F, M, 3) ndarray; pairs : (K, 2) int ndarray.
    """
    diff = positions[:, pairs[:, 0]] - positions[:, pairs[:, 1]]
    return np.sqrt(np.einsum("fkc,fkc->fk", diff, diff))


def robust_range(
    lengths: np.ndarray, fraction: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower and upper order statistics that leave ``fraction`` of each column's observed
    samples out on each side, and the number of observed samples.

    lengths : (F, K) ndarray with NaN for unobserved; returns three (K,) arrays.
    """
    if len(lengths) == 0:
        empty = np.full(lengths.shape[1], np.nan)
        return empty, empty.copy(), np.zeros(lengths.shape[1], dtype=np.int64)
    s = np.sort(lengths, axis=0)  # NaN sorts last
    n = np.sum(~np.isnan(lengths), axis=0)
    last = np.maximum(n - 1, 0)
    lo_at = np.floor(fraction * last).astype(np.int64)
    hi_at = np.ceil((1.0 - fraction) * last).astype(np.int64)
    lo = np.take_along_axis(s, lo_at[None], axis=0)[0]
    hi = np.take_along_axis(s, hi_at[None], axis=0)[0]
    lo[n == 0] = np.nan
    hi[n == 0] = np.nan
    return lo, hi, n


def acceptance(template: Template, trial: Trial) -> dict:
    """How many of the trial's fully visible frames have every link within its range.

    Returns ``{"frames": n fully visible, "accepted": n, "rate": accepted / frames (None
    when no frame is fully visible), "worst_link": the link most often out of range, or
    None}``.
    """
    x = observed_positions(trial, template_columns(template, trial))
    full = ~np.isnan(x).any(axis=(1, 2))
    d = pair_lengths(x[full], template.link_index)
    lo, hi = template.link_bounds()
    out = (d < lo) | (d > hi)
    accepted = int((~out.any(axis=1)).sum())
    worst = None
    if out.any():
        k = int(out.sum(axis=0).argmax())
        worst = f"{template.links[k].a}-{template.links[k].b}"
    frames = int(full.sum())
    return {
        "frames": frames,
        "accepted": accepted,
        "rate": accepted / frames if frames else None,
        "worst_link": worst,
    }
