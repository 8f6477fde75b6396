"""Gap filling: interpolation, Woltring spline, pattern, rigid-body, PCA and model-averaged
fills, with an automatic choice per gap.

>>> from mocapkit.fill import fill
>>> filled, report = fill(trial, method="auto", max_gap=600)  # doctest: +SKIP

The learned LSTM lives in :mod:`mocapkit.fill.lstm` (torch optional); ``auto`` uses it for
long gaps when a model matching the trial's markers is installed.

:data:`METHODS` is the one registry of fill methods (name -> function returning a filled
copy of a trial) that the benchmarks (:mod:`mocapkit.evaluate.protocols`, ``mocapkit eval
fill``) compare: the methods of :func:`fill` and the installed LSTM models
(:func:`learned_methods`); :func:`register_method` adds one.
"""

from mocapkit.fill._analysis import GapInfo, analyze_gaps
from mocapkit.fill._bones import learned_links, project_bones
from mocapkit.fill._file import check_fill_options, fill_file
from mocapkit.fill._fill import (
    AVERAGE_CANDIDATES,
    GAP_METHODS,
    METHOD_NAMES,
    SHORT_GAP_SECONDS,
    average_fill,
    fill,
)
from mocapkit.fill._interp import linear_fill, spline_fill, woltring_fill, woltring_gcv
from mocapkit.fill._pca import PCAFiller, PCAModel, train_pca
from mocapkit.fill._registry import (
    DEFAULT_METHODS,
    METHODS,
    learned_methods,
    register_method,
    registered_methods,
)
from mocapkit.fill._rigid import kabsch, pattern_fill, rigid_fill
from mocapkit.fill._segments import (
    distance_spread,
    learn_segments,
    segments_from_template,
    template_links,
)

__all__ = [
    "AVERAGE_CANDIDATES",
    "DEFAULT_METHODS",
    "GAP_METHODS",
    "METHODS",
    "METHOD_NAMES",
    "SHORT_GAP_SECONDS",
    "GapInfo",
    "PCAFiller",
    "PCAModel",
    "analyze_gaps",
    "average_fill",
    "check_fill_options",
    "distance_spread",
    "fill",
    "fill_file",
    "kabsch",
    "learn_segments",
    "learned_links",
    "learned_methods",
    "register_method",
    "registered_methods",
    "linear_fill",
    "pattern_fill",
    "project_bones",
    "rigid_fill",
    "segments_from_template",
    "spline_fill",
    "template_links",
    "train_pca",
    "woltring_fill",
    "woltring_gcv",
]
