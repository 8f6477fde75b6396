"""What ``mocapkit info`` reports about a trial."""

from __future__ import annotations

import numpy as np

from mocapkit.gaps import find_gaps
from mocapkit.trial import Trial


def summarize(trial: Trial) -> dict:
    """Frames, rate, units, marker counts, missing share and a per-marker gap table.

    Returns
    -------
    dict
        JSON-ready. ``markers`` lists, per marker, its share missing, number of interior
        gaps and longest interior gap in frames.
    """
    missing = trial.missing
    unlabeled = trial.unlabeled
    gaps = find_gaps(missing)
    per_marker = []
    for m, label in enumerate(trial.labels):
        own = [g.length for g in gaps if g.marker == m]
        per_marker.append(
            {
                "label": label,
                "unlabeled": bool(unlabeled[m]),
                "missing_pct": round(100.0 * float(missing[:, m].mean()), 3)
                if trial.n_frames
                else 0.0,
                "gaps": len(own),
                "longest_gap": max(own, default=0),
                "filled": int(trial.filled[:, m].sum()),
            }
        )
    return {
        "file": trial.source.get("path"),
        "format": trial.source.get("format"),
        "frames": trial.n_frames,
        "rate": trial.rate,
        "duration_s": round(trial.duration, 6),
        "first_frame": trial.first_frame,
        "units": trial.units,
        "markers": trial.n_markers,
        "labeled": int((~unlabeled).sum()),
        "unlabeled": int(unlabeled.sum()),
        "subjects": [s for s in trial.subjects if s],
        "missing_pct": round(100.0 * float(missing.mean()), 3) if missing.size else 0.0,
        "gaps": len(gaps),
        "longest_gap": max((g.length for g in gaps), default=0),
        "filled_samples": int(trial.filled.sum()),
        "analog_channels": trial.source.get("n_analog_channels", 0),
        "log_steps": [e.get("step") for e in trial.log],
        "marker_table": per_marker,
    }


def format_summary(s: dict) -> str:
    """The human-readable form of :func:`summarize`."""
    lines = [
        f"file          {s['file']}",
        f"frames        {s['frames']}  (first {s['first_frame']})",
        f"rate          {s['rate']:g} Hz",
        f"duration      {s['duration_s']:.3f} s",
        f"units         {s['units']}",
        f"markers       {s['markers']}  ({s['labeled']} labeled, {s['unlabeled']} unlabeled)",
        f"missing       {s['missing_pct']:.2f} %",
        f"gaps          {s['gaps']}  (longest {s['longest_gap']} frames)",
    ]
    if s["subjects"]:
        lines.append(f"subjects      {', '.join(s['subjects'])}")
    if s["analog_channels"]:
        lines.append(f"analog        {s['analog_channels']} channels")
    if s["filled_samples"]:
        lines.append(f"filled        {s['filled_samples']} samples")
    width = max([len(m["label"]) for m in s["marker_table"]] + [6])
    lines.append("")
    lines.append(f"{'marker':<{width}}  {'missing %':>9}  {'gaps':>5}  {'longest':>7}")
    for m in s["marker_table"]:
        name = m["label"] or "(blank)"
        flag = "  unlabeled" if m["unlabeled"] else ""
        lines.append(
            f"{name:<{width}}  {m['missing_pct']:>9.2f}  {m['gaps']:>5}  "
            f"{m['longest_gap']:>7}{flag}"
        )
    return "\n".join(lines)


def missing_share(trial: Trial) -> float:
    return float(np.isnan(trial.positions[..., 0]).mean()) if trial.positions.size else 0.0
