"""Plots (matplotlib). Each takes ``ax=None`` and returns ``(fig, ax)``."""

from __future__ import annotations

from collections import defaultdict

import numpy as np


def _axes(ax):
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        return fig, ax
    return ax.figure, ax


def plt_colour(i: int):
    """A colour beyond matplotlib's 10-colour cycle."""
    import matplotlib

    return matplotlib.colormaps["tab20"](i % 20)


def plot_fill_errors(result: dict, metric: str = "rmse_cm", ax=None, log: bool = True):
    """Error against gap length per method, from :func:`mocapkit.evaluate.protocols.run_protocol`.

    Scenarios with the same gap length and number of hidden markers are averaged
    (weighted by samples); one line per method and marker count.

    Parameters
    ----------
    result : dict
        ``run_protocol`` output (or its JSON).
    metric : str
        A key of the per-method results, e.g. ``"rmse_cm"`` or ``"mean_error_mm"``.
    ax : matplotlib Axes, optional
    log : bool
        Logarithmic error axis (interpolation errors dwarf the others on long gaps).

    Returns
    -------
    fig, ax
    """
    fig, ax = _axes(ax)
    lines: dict[tuple, dict[int, list]] = defaultdict(lambda: defaultdict(list))
    for sc in result["scenarios"]:
        if sc.get("gap_frames") is None:
            continue
        for method, r in sc["results"].items():
            value = r.get(metric)
            if value is None or not np.isfinite(value):
                continue
            key = (method, len(sc["markers"]))
            lines[key][sc["gap_frames"]].append((value, max(r.get("n_samples", 1), 1)))
    # one colour per method, one line style per number of hidden markers
    methods = list(dict.fromkeys(k[0] for k in lines))
    sets = sorted({k[1] for k in lines})
    colours = {m: f"C{i % 10}" if i < 10 else plt_colour(i) for i, m in enumerate(methods)}
    styles = ["-", "--", ":", "-."]
    for (method, n_markers), points in sorted(lines.items()):
        xs = sorted(points)
        ys = [np.average([v for v, _ in points[x]], weights=[n for _, n in points[x]]) for x in xs]
        label = method if len(sets) == 1 else f"{method} ({n_markers} markers)"
        ax.plot(
            xs,
            ys,
            marker="o",
            color=colours[method],
            linestyle=styles[sets.index(n_markers) % len(styles)],
            label=label,
        )
    ax.set_xlabel("gap length (frames)")
    ax.set_ylabel(metric.replace("_", " "))
    if log and lines:
        ax.set_yscale("log")
    ax.set_title(f"{result.get('protocol', '')} protocol".strip())
    if lines:
        ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    return fig, ax
