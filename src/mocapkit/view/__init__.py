"""Seeing a trial: ``write_view`` writes a self-contained 3D player page (one HTML file, no
network request) and ``quality_report`` measures coverage, gaps, link lengths and
suspected swaps for ``mocapkit report``.

>>> from mocapkit.view import write_view
>>> write_view(trial, "trial.html")  # doctest: +SKIP
"""

from mocapkit.view._links import TrialLinks, load_templates, trial_links
from mocapkit.view._meta import FileMeta, UpAxis, read_file_meta, up_axis
from mocapkit.view._page import render_page, write_view
from mocapkit.view._scene import MAX_PAGE_BYTES, ViewScene, build_scene, choose_every, page_bytes

__all__ = [
    "MAX_PAGE_BYTES",
    "FileMeta",
    "TrialLinks",
    "UpAxis",
    "ViewScene",
    "build_scene",
    "choose_every",
    "load_templates",
    "page_bytes",
    "read_file_meta",
    "render_page",
    "trial_links",
    "up_axis",
    "write_view",
]
