"""A picture of a template: its reference pose, with each link coloured by how much its
length may vary."""

from __future__ import annotations

import numpy as np

from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template


def plot_template(template: Template, ax=None, *, labels: bool = True, cmap: str = "viridis"):
    """Draw the reference pose in 3D with its links; colour = accepted range width.

    Parameters
    ----------
    template : Template
        Needs a reference pose (templates learned from a trial have one).
    ax : matplotlib 3D Axes, optional
        Drawn into when given; otherwise a new figure is made.
    labels : bool
        Write the marker names.
    cmap : str
        Colour map of the link range widths.

    Returns
    -------
    fig, ax
    """
    import matplotlib.pyplot as plt
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    if template.reference is None:
        raise MocapkitError(
            f"template {template.name!r} has no reference pose to draw; "
            "learn one with mocapkit template build"
        )
    if ax is None:
        fig = plt.figure(figsize=(6, 6))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    ref = template.reference
    seen = np.isfinite(ref).all(axis=1)
    ax.scatter(*ref[seen].T, s=12, color="k", depthshade=False)
    if len(template.links):
        lo, hi = template.link_bounds()
        width = hi - lo
        norm = Normalize(vmin=float(width.min()), vmax=float(max(width.max(), width.min() + 1e-9)))
        colour = colormaps[cmap]
        for (i, j), w in zip(template.link_index, width, strict=True):
            if seen[i] and seen[j]:
                ax.plot(*np.stack([ref[i], ref[j]]).T, color=colour(norm(w)), lw=1.5)
        bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=colour), ax=ax, shrink=0.6)
        bar.set_label(f"accepted range width ({template.units})")
    if labels:
        for name, p in zip(template.marker_names, ref, strict=True):
            if np.isfinite(p).all():
                ax.text(*p, name, fontsize=6)
    span = np.nanmax(ref[seen], axis=0) - np.nanmin(ref[seen], axis=0)
    ax.set_box_aspect(np.maximum(span, span.max() * 0.05))
    ax.set_title(f"{template.name}: {template.n_markers} markers, {len(template.links)} links")
    return fig, ax


def image_format(path) -> str:
    """The image format of an output path by its suffix (``png`` without one), after
    checking that matplotlib writes it and that the folder exists."""
    from pathlib import Path

    from matplotlib.backend_bases import FigureCanvasBase

    from mocapkit.io import check_output_path

    path = Path(path)
    fmt = path.suffix[1:].lower() or "png"
    known = FigureCanvasBase.get_supported_filetypes()
    if fmt not in known:
        raise MocapkitError(
            f"cannot write a {path.suffix!r} image (use "
            f"{', '.join('.' + k for k in sorted(known))})",
            path,
        )
    check_output_path(path)
    return fmt


def save_figure(fig, path, dpi: int = 120) -> None:
    """Save a figure atomically, in the format its suffix names."""
    from mocapkit.io import atomic_path

    fmt = image_format(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
