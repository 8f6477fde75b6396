"""Report plots (matplotlib). Each takes ``ax=None`` and returns ``(fig, ax)``."""

from __future__ import annotations

import numpy as np

STATUS_COLOURS = ["#d62728", "#becdd6", "#ff9e28"]  # missing, observed, filled


def _axes(ax, size=(9.0, 4.0)):
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=size)
        return fig, ax
    return ax.figure, ax


def plot_coverage(
    status: np.ndarray, labels: list[str], columns: list[int] | None = None, ax=None
):
    """Coverage timeline: one row per marker, observed / filled / missing per frame.

    Parameters
    ----------
    status : (F, M) ndarray of uint8
        0 missing, 1 observed, 2 filled.
    labels : list of str
        (M,) names.
    columns : list of int, optional
        Markers to draw, in order (default all).
    ax : matplotlib Axes, optional

    Returns
    -------
    fig, ax
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    cols = list(range(status.shape[1])) if columns is None else list(columns)
    fig, ax = _axes(ax, (9.0, max(2.0, 0.14 * len(cols) + 1.2)))
    img = status[:, cols].T if cols else np.ones((1, max(len(status), 1)), np.uint8)
    ax.imshow(
        img,
        aspect="auto",
        interpolation="nearest",
        vmin=0,
        vmax=2,
        cmap=ListedColormap(STATUS_COLOURS),
    )
    ax.set_yticks(range(len(cols)))
    size = max(4, min(8, 500 // max(len(cols), 1)))
    ax.set_yticklabels([labels[c] for c in cols], fontsize=size)
    ax.set_xlabel("frame (0-based row)")
    ax.set_title("coverage")
    ax.legend(
        handles=[
            Patch(color=c, label=n)
            for c, n in zip(STATUS_COLOURS, ("missing", "observed", "filled"), strict=True)
        ],
        loc="upper right",
        fontsize="small",
        ncol=3,
        framealpha=0.9,
    )
    return fig, ax


def plot_link_lengths(
    lengths: np.ndarray, names: list[str], bounds: np.ndarray, which: list[int], ax=None
):
    """Length over time of some links, with their accepted range as a band.

    Parameters
    ----------
    lengths : (F, K) ndarray
        mm, NaN where an end has no position.
    names : list of str
        (K,) ``"A-B"`` names.
    bounds : (K, 2) ndarray
        Accepted range of each link, mm.
    which : list of int
        Links to draw.
    ax : matplotlib Axes, optional

    Returns
    -------
    fig, ax
    """
    fig, ax = _axes(ax)
    t = np.arange(len(lengths))
    for i, k in enumerate(which):
        colour = f"C{i % 10}"
        ax.plot(t, lengths[:, k], color=colour, lw=1.0, label=names[k])
        ax.axhspan(bounds[k, 0], bounds[k, 1], color=colour, alpha=0.08)
    ax.set_xlabel("frame (0-based row)")
    ax.set_ylabel("length (mm)")
    ax.set_title("link length, worst links (bands: accepted range)")
    if which:
        ax.legend(fontsize="small", ncol=2)
    ax.grid(True, alpha=0.3)
    return fig, ax


def plot_confidence(confidence: np.ndarray, ax=None):
    """The labeler's per-frame confidence (F,) over time; returns ``(fig, ax)``."""
    fig, ax = _axes(ax, (9.0, 2.4))
    ax.plot(np.arange(len(confidence)), confidence, lw=1.0)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("frame (0-based row)")
    ax.set_ylabel("confidence")
    ax.grid(True, alpha=0.3)
    return fig, ax
