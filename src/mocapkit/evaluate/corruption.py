"""Hiding samples of complete data: gap masks, random dropout, pelvis-centred copies."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.trial import Trial


def gap_mask(
    shape: tuple[int, int], markers: Sequence[int], starts: Sequence[int], length: int
) -> np.ndarray:
    """(F, M) bool mask hiding ``markers`` together for ``length`` frames at each start."""
    n_frames, n_markers = shape
    mask = np.zeros(shape, dtype=bool)
    for s in starts:
        if s < 1 or s + length >= n_frames:
            raise MocapkitError(
                f"a {length}-frame gap at row {s} does not fit inside "
                f"{n_frames} frames with an observed frame on each side"
            )
        mask[s : s + length, list(markers)] = True
    return mask


def spaced_starts(
    n_frames: int, length: int, count: int, rng: np.random.Generator, margin: int | None = None
) -> list[int]:
    """Up to ``count`` random gap starts, gaps at least ``margin`` frames apart and from the
    trial's ends (default: one gap length, so each gap has observed context)."""
    margin = length if margin is None else int(margin)
    room = margin // 2  # random shift of each gap inside its slot
    slot = length + margin + room
    usable = n_frames - 2 * margin - length - room
    if usable < 0 or count < 1:
        raise MocapkitError(
            f"{n_frames} frames are too few for a {length}-frame gap "
            f"with {margin} frames of context"
        )
    n_slots = usable // slot + 1
    chosen = np.sort(rng.choice(n_slots, size=min(count, n_slots), replace=False))
    jitter = rng.integers(0, room + 1, size=chosen.size)
    return [int(margin + k * slot + j) for k, j in zip(chosen, jitter, strict=True)]


def dropout_mask(
    shape: tuple[int, int],
    fraction: float,
    rng: np.random.Generator,
    markers: Sequence[int] | None = None,
) -> np.ndarray:
    """Independent dropout of ``fraction`` of the marker-frames of ``markers`` (default
    all); the first and last frames stay observed so every gap is interior."""
    if not 0.0 <= fraction < 1.0:
        raise MocapkitError(f"dropout fraction must be in [0, 1), got {fraction}")
    mask = rng.random(shape) < fraction
    if markers is not None:
        keep = np.ones(shape[1], dtype=bool)
        keep[list(markers)] = False
        mask[:, keep] = False
    mask[[0, -1]] = False
    return mask


def random_gap_mask(
    shape: tuple[int, int],
    length: int,
    fraction: float,
    rng: np.random.Generator,
    markers: Sequence[int] | None = None,
) -> np.ndarray:
    """Gaps of ``length`` frames at random places, about ``fraction`` of each marker's
    frames hidden; gaps of one marker do not touch and leave both ends observed."""
    n_frames, n_markers = shape
    cols = range(n_markers) if markers is None else markers
    mask = np.zeros(shape, dtype=bool)
    count = max(int(round(fraction * n_frames / length)), 1)
    for m in cols:
        for s in spaced_starts(n_frames, length, count, rng, margin=max(length // 2, 2)):
            mask[s : s + length, m] = True
    return mask


def hide(trial: Trial, mask: np.ndarray, note: str = "") -> Trial:
    """A copy of ``trial`` with the ``mask`` samples missing (and logged)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != trial.missing.shape:
        raise MocapkitError(
            f"mask shape {mask.shape} does not match the trial {trial.missing.shape}"
        )
    out = trial.copy()
    out.positions[mask] = np.nan
    out.add_log("hide", samples=int(mask.sum()), note=note)
    return out


def centre_on(trial: Trial, markers: Sequence[str]) -> Trial:
    """A copy expressed relative to the per-frame mean of ``markers`` (e.g. the 4 pelvis
    markers, as Kucherenko et al. 2018 do), which must be observed in every frame."""
    cols = [trial.index(n) for n in markers]
    centre = trial.positions[:, cols].mean(axis=1)
    if not np.isfinite(centre).all():
        raise MocapkitError(f"centre markers {list(markers)} are missing in some frames")
    out = trial.copy()
    out.positions -= centre[:, None, :]
    out.add_log("centre", markers=list(markers))
    return out
