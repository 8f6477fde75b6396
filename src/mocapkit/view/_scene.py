"""What the player page shows, prepared in NumPy: the frames kept, float32 positions, a
status per sample, colours, links, the camera's centre and the up axis."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.trial import Trial
from mocapkit.units import MM_PER_UNIT
from mocapkit.view._links import TrialLinks
from mocapkit.view._meta import UpAxis

MAX_PAGE_BYTES = 15_000_000  # the bound for 1 min x 60 markers x 120 Hz
PAGE_OVERHEAD = 60_000  # bytes of HTML, CSS and JavaScript around the data
MISSING, OBSERVED, FILLED = 0, 1, 2

# tab10 then the light half of tab20: distinct on white, none of them grey
PALETTE = [
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#ff9896",
    "#c5b0d5",
    "#c49c94",
    "#f7b6d2",
    "#dbdb8d",
    "#9edae5",
    "#393b79",
    "#637939",
]
UNLABELED_COLOUR = "#9a9a9a"
CROSS_LINK_COLOUR = "#a8a8a8"


def page_bytes(n_frames: int, n_markers: int) -> int:
    """Size of a page showing ``n_frames`` frames of ``n_markers`` markers: base64 of 12
    bytes of position and 1 of status per sample and 12 of centre per frame."""
    raw = n_frames * (13 * n_markers + 12)
    return PAGE_OVERHEAD + 4 * math.ceil(raw / 3) + 40 * n_markers


def choose_every(n_frames: int, n_markers: int, max_bytes: int = MAX_PAGE_BYTES) -> int:
    """The smallest decimation step that keeps the page within ``max_bytes``."""
    k = 1
    while page_bytes(math.ceil(n_frames / k), n_markers) > max_bytes and k < n_frames:
        k = max(k + 1, int(k * page_bytes(math.ceil(n_frames / k), n_markers) / max_bytes))
    return k


@dataclass
class ViewScene:
    """Everything the page draws.

    Attributes
    ----------
    rows : (F',) ndarray of int
        Trial rows shown (``start + k * every``).
    positions : (F', M, 3) ndarray of float32
    status : (F', M) ndarray of uint8
        0 missing, 1 observed, 2 filled.
    centre : (F', 3) ndarray of float32
        Smoothed body centre of each shown frame (the camera follows it).
    meta : dict
        JSON-ready: labels, colours, links, rate, up axis, camera and grid sizes.
    notes : list of str
        What the page says about itself (decimation, up axis, links).
    """

    rows: np.ndarray
    positions: np.ndarray
    status: np.ndarray
    centre: np.ndarray
    meta: dict
    notes: list[str] = field(default_factory=list)


def _colours(trial: Trial, links: TrialLinks) -> list[str]:
    colours = [UNLABELED_COLOUR] * trial.n_markers
    for k, seg in enumerate(links.segments):
        for c in seg:
            colours[c] = PALETTE[k % len(PALETTE)]
    unlabeled = trial.unlabeled
    return [UNLABELED_COLOUR if unlabeled[m] else c for m, c in enumerate(colours)]


def _link_colours(links: TrialLinks, colours: list[str]) -> list[str]:
    seg = {c: k for k, s in enumerate(links.segments) for c in s}
    return [
        colours[a] if seg.get(a, -1) == seg.get(b, -2) else CROSS_LINK_COLOUR
        for a, b in links.pairs.tolist()
    ]


def _smooth_centre(x: np.ndarray, window: int) -> np.ndarray:
    """(F, 3) per-frame median of the markers, gaps bridged, moving-averaged."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        c = np.nanmedian(x, axis=1)
    ok = np.isfinite(c).all(axis=1)
    if not ok.any():
        return np.zeros((len(x), 3))
    t = np.arange(len(c))
    c = np.stack([np.interp(t, t[ok], c[ok, k]) for k in range(3)], axis=1)
    if window > 1 and len(c) > window:
        kernel = np.ones(window) / window
        pad = np.pad(c, ((window // 2, window - 1 - window // 2), (0, 0)), mode="edge")
        c = np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(3)], axis=1)
    return c


def _camera(x: np.ndarray, centre: np.ndarray, up: UpAxis, unit_mm: float) -> dict:
    """Centre, radii, floor height and grid step for the camera, in the data's units."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        whole = np.nanmedian(x.reshape(-1, 3), axis=0)
        whole = np.where(np.isfinite(whole), whole, 0.0)
        radius = np.nanpercentile(np.linalg.norm(x - whole, axis=2), 95)
        radius_frame = np.nanmedian(np.nanmax(np.linalg.norm(x - centre[:, None], axis=2), axis=1))
        floor = np.nanpercentile(up.sign * x[..., up.axis], 1)
    fallback = 1000.0 / unit_mm
    radius = float(radius) if np.isfinite(radius) and radius > 0 else fallback
    radius_frame = (
        float(radius_frame) if np.isfinite(radius_frame) and radius_frame > 0 else radius
    )
    return {
        "centre": whole.tolist(),
        "radius": radius,
        "radius_frame": radius_frame,
        "floor": float(floor) if np.isfinite(floor) else 0.0,
        "grid_step": 500.0 / unit_mm,
        "marker_size": 14.0 / unit_mm,
        "decimals": max(0, min(6, round(math.log10(unit_mm)) + 1)),
    }


def build_scene(
    trial: Trial,
    links: TrialLinks,
    up: UpAxis,
    *,
    start: int = 0,
    stop: int | None = None,
    every: int | None = None,
    max_bytes: int = MAX_PAGE_BYTES,
    title: str = "",
) -> ViewScene:
    """The frames ``start:stop`` (0-based rows), every ``every``-th one (default: the
    smallest step keeping the page within ``max_bytes``), ready for the page."""
    stop = trial.n_frames if stop is None else min(stop, trial.n_frames)
    start = max(0, start)
    if stop <= start:
        raise MocapkitError(
            f"no frames to show in rows {start}:{stop} (the trial has {trial.n_frames})"
        )
    auto = every is None
    every = choose_every(stop - start, trial.n_markers, max_bytes) if auto else int(every)
    if every < 1:
        raise MocapkitError(f"--every must be 1 or more, got {every}")
    rows = np.arange(start, stop, every)
    missing = trial.missing[rows]
    status = np.where(missing, MISSING, np.where(trial.filled[rows], FILLED, OBSERVED))
    x = trial.positions[rows]
    unit_mm = MM_PER_UNIT.get(trial.units.strip().lower(), 1.0)
    centre = _smooth_centre(x, max(1, round(0.5 * trial.rate / every)))
    colours = _colours(trial, links)
    short = trial.stripped_labels if len(trial.subjects) == 1 else list(trial.labels)
    meta = {
        "title": title,
        "labels": list(trial.labels),
        "short_labels": short,
        "colours": colours,
        "cross_colour": CROSS_LINK_COLOUR,
        "unlabeled": trial.unlabeled.tolist(),
        "links": links.pairs.tolist(),
        "link_colours": _link_colours(links, colours),
        "frames": len(rows),
        "rows_start": start,
        "every": every,
        "rate": trial.rate,
        "first_frame": trial.first_frame,
        "units": trial.units,
        "up_axis": up.axis,
        "up_sign": up.sign,
        "up_name": up.name,
        **_camera(x, centre, up, unit_mm),
    }
    notes = _notes(trial, links, up, rows, every, auto)
    return ViewScene(
        rows,
        np.ascontiguousarray(x, dtype="<f4"),
        np.ascontiguousarray(status, dtype=np.uint8),
        np.ascontiguousarray(centre, dtype="<f4"),
        meta,
        notes,
    )


def _notes(
    trial: Trial, links: TrialLinks, up: UpAxis, rows: np.ndarray, every: int, auto: bool
) -> list[str]:
    notes = []
    if every > 1:
        why = "to keep the page under 15 MB" if auto else "(--every)"
        notes.append(
            f"Every {every}th frame is shown {why}: {len(rows)} of "
            f"{rows[-1] - rows[0] + 1} frames; gaps shorter than {every} frames "
            "may not show."
        )
    origin = {
        "Y_SCREEN": "from the file's POINT:Y_SCREEN",
        "--up": "set with --up",
        "guessed": "guessed from the markers' spread (set it with --up)",
    }[up.origin]
    notes.append(f"Up axis {up.name}, {origin}.")
    notes.append(
        {
            "template": f"{links.n_links} links from the template.",
            "file": f"{links.n_links} links from the file's MOCAPKIT template.",
            "learned": f"{links.n_links} links learned from this trial "
            "(give -t TEMPLATE for the marker set's own).",
            "none": "No links: no template and nothing labeled to learn from.",
        }[links.origin]
    )
    n_unl = int(trial.unlabeled.sum())
    if n_unl:
        notes.append(f"{n_unl} unlabeled trajectories in grey.")
    return notes
