"""plot_template: the reference pose with links coloured by range width."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

from mocapkit.errors import MocapkitError
from mocapkit.template import Link, Marker, Template, plot_template

matplotlib.use("Agg")


def test_plot_template_returns_figure_and_axes():
    import matplotlib.pyplot as plt

    ref = np.array([[0, 0, 0], [50, 30, 0], [50, -30, 0], [120, 0, 0.0]])
    links = [
        Link("a", "b", 58.0, 59.0),
        Link("b", "c", 59.0, 61.0),
        Link("c", "d", 75, 80),
        Link("a", "d", 119, 121),
    ]
    t = Template("board", [Marker(n) for n in "abcd"], links, tolerance=1.0, reference=ref)
    fig, ax = plot_template(t)
    assert len(ax.lines) == len(t.links) and ax.get_title().startswith("board")
    fig2, ax2 = plot_template(t, ax=ax, labels=False)
    assert fig2 is fig and ax2 is ax
    plt.close(fig)
    with pytest.raises(MocapkitError, match="no reference pose"):
        plot_template(Template("bare", t.markers, links))
