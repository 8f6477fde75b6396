"""Marker-set templates: the model, its file formats, learning one from a labeled trial,
validation and near-symmetries."""

from mocapkit.template._build import build_template
from mocapkit.template._io import link_pairs, read_template, write_template
from mocapkit.template._lengths import (
    acceptance,
    computed_columns,
    raw_marker_columns,
    template_columns,
)
from mocapkit.template._marker_sets import (
    MarkerSet,
    apply_marker_set,
    get_marker_set,
    marker_sets,
    match_marker_set,
)
from mocapkit.template._plot import plot_template
from mocapkit.template._seed import read_seed_links, write_seed_links
from mocapkit.template._symmetry import Symmetry, find_symmetries
from mocapkit.template._toml import templates_toml
from mocapkit.template._validate import Issue, check_template, validate_template
from mocapkit.template.model import ABSOLUTE, RELATIVE, Link, Marker, Template

__all__ = [
    "ABSOLUTE",
    "RELATIVE",
    "Issue",
    "Link",
    "Marker",
    "MarkerSet",
    "Symmetry",
    "Template",
    "acceptance",
    "apply_marker_set",
    "build_template",
    "check_template",
    "computed_columns",
    "find_symmetries",
    "get_marker_set",
    "link_pairs",
    "marker_sets",
    "match_marker_set",
    "plot_template",
    "raw_marker_columns",
    "read_seed_links",
    "read_template",
    "template_columns",
    "templates_toml",
    "validate_template",
    "write_seed_links",
    "write_template",
]
