"""Marker-set templates: the model and its file formats."""

from mocapkit.template._seed import read_seed_links
from mocapkit.template.model import ABSOLUTE, RELATIVE, Link, Marker, Template

__all__ = ["ABSOLUTE", "RELATIVE", "Link", "Marker", "Template", "read_seed_links"]
