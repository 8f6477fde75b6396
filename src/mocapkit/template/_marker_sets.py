"""A small library of the marker sets people use, with their segments, matched to a
template by marker names.

Each set is a TOML file of ``marker_sets/`` (shipped in the wheel)::

    name = "plug-in-gait-lower"
    title = "Vicon Plug-in Gait, lower body"
    source = "where the names and segments come from"

    [[segment]]
    name = "{side}_thigh"          # {side} -> left, right; {S} -> L, R (one segment each)
    parent = "pelvis"
    markers = ["{S}THI", "{S}KNE"] # "A|B": B is another name of marker A

A marker belongs to the one segment it is fixed to (a joint marker to the bone it sits on).
Names match case-insensitively, without subject prefixes (``Subject:``) and without ``.``,
``_``, ``-`` or spaces, so ``R.ASIS``, ``R_ASIS`` and ``rasis`` are one name.
"""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

from mocapkit.errors import MocapkitError
from mocapkit.template.model import Template

MIN_SHARE = 0.6  # a library set must name at least this share of a template's markers
MIN_MATCHED = 3  # ... and at least this many of them
SIDES = (("L", "left"), ("R", "right"))
_SEPARATORS = re.compile(r"[._\-\s]")


def normalize(name: str) -> str:
    """A marker name as the library compares it: no subject prefix, no separators, lower
    case."""
    return _SEPARATORS.sub("", name.rsplit(":", 1)[-1]).lower()


@dataclass
class Segment:
    """One segment of a marker set: its markers, each a tuple of its accepted names (the
    first is the set's own)."""

    name: str
    markers: list[tuple[str, ...]]
    parent: str | None = None


@dataclass
class MarkerSet:
    """A library marker set: named segments, each listing the markers fixed to it."""

    name: str
    title: str
    segments: list[Segment]
    source: str = ""
    _lookup: dict[str, str] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        for seg in self.segments:
            for names in seg.markers:
                for n in names:
                    self._lookup.setdefault(normalize(n), seg.name)

    @property
    def marker_names(self) -> list[str]:
        """Every marker's own name, segment by segment."""
        return [names[0] for seg in self.segments for names in seg.markers]

    def segment_of(self, name: str) -> str | None:
        """The segment a marker name (any accepted spelling) is fixed to, or ``None``."""
        return self._lookup.get(normalize(name))

    def groups(self, names: list[str]) -> list[tuple[str, list[str]]]:
        """``(segment, [names])`` of the given names, in ``names`` order, by segment order
        (segments holding none of them are left out)."""
        by_seg: dict[str, list[str]] = {}
        for n in names:
            seg = self.segment_of(n)
            if seg is not None:
                by_seg.setdefault(seg, []).append(n)
        return [(s.name, by_seg[s.name]) for s in self.segments if s.name in by_seg]


def _expand(table: dict, where: str) -> list[Segment]:
    """One segment, or a left and a right one when its name says ``{side}``."""
    try:
        name, markers = str(table["name"]), [str(m) for m in table["markers"]]
    except (KeyError, TypeError):
        raise MocapkitError(
            f"marker set {where}: a [[segment]] needs a name and markers"
        ) from None
    parent = table.get("parent")
    sides = SIDES if "{side}" in name or "{S}" in " ".join(markers) else (("", ""),)
    out = []
    for s, side in sides:

        def fill(text: str, s=s, side=side) -> str:
            return text.replace("{S}", s).replace("{side}", side)

        out.append(
            Segment(
                fill(name),
                [tuple(fill(n) for n in m.split("|")) for m in markers],
                fill(parent) if parent else None,
            )
        )
    return out


def parse_marker_set(text: str, where: str = "marker set") -> MarkerSet:
    """A :class:`MarkerSet` from the text of its TOML file."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MocapkitError(f"{where}: malformed TOML: {exc}") from None
    segments = [s for table in doc.get("segment", []) for s in _expand(table, where)]
    if not segments or "name" not in doc:
        raise MocapkitError(f"{where}: a marker set needs a name and [[segment]] tables")
    return MarkerSet(
        str(doc["name"]), str(doc.get("title", doc["name"])), segments, str(doc.get("source", ""))
    )


@cache
def marker_sets() -> tuple[MarkerSet, ...]:
    """Every marker set of the shipped library, by name."""
    folder = resources.files("mocapkit.template").joinpath("marker_sets")
    files = sorted((f for f in folder.iterdir() if f.name.endswith(".toml")), key=lambda f: f.name)
    return tuple(parse_marker_set(f.read_text(encoding="utf-8"), f.name) for f in files)


def get_marker_set(name: str) -> MarkerSet:
    """The library set called ``name``."""
    for ms in marker_sets():
        if ms.name == name:
            return ms
    raise MocapkitError(
        f"no marker set {name!r} in the library (have "
        f"{', '.join(ms.name for ms in marker_sets())})"
    )


def match_marker_set(names: list[str]) -> tuple[MarkerSet | None, float]:
    """The library set that names most of ``names``.

    Parameters
    ----------
    names : list of str
        A template's marker names (any case, with or without ``Subject:`` prefixes).

    Returns
    -------
    marker_set : MarkerSet or None
        The set naming the largest share of ``names``; among equals the one with the fewest
        markers ``names`` lacks. ``None`` when no set names :data:`MIN_SHARE` of them (and
        at least :data:`MIN_MATCHED`).
    share : float
        Share of ``names`` the returned set names (the best share when it is ``None``).
    """
    unique = list(dict.fromkeys(normalize(n) for n in names))
    if not unique:
        return None, 0.0
    best, key = None, (-1.0, -1.0)
    for ms in marker_sets():
        hit = sum(ms.segment_of(n) is not None for n in unique)
        k = (hit / len(unique), hit / len(ms.marker_names))
        if k > key:
            best, key = ms, k
    share = key[0]
    if best is None or share < MIN_SHARE or share * len(unique) < MIN_MATCHED:
        return None, max(share, 0.0)
    return best, share


def apply_marker_set(template: Template, marker_set: MarkerSet | str | None = None) -> Template:
    """A copy of ``template`` whose rigid groups are a library set's segments.

    Parameters
    ----------
    template : Template
    marker_set : MarkerSet or str, optional
        The set (or its name); by default the one :func:`match_marker_set` finds.

    Returns
    -------
    Template
        ``rigid_groups`` = the set's segments restricted to the template's markers (groups
        of at least 2), ``extra["group_names"]`` their names and ``extra["marker_set"]`` the
        set's name; an unchanged copy when no set matches.
    """
    if isinstance(marker_set, str):
        marker_set = get_marker_set(marker_set)
    if marker_set is None:
        marker_set, _ = match_marker_set(template.marker_names)
    out = copy.deepcopy(template)
    if marker_set is None:
        return out
    groups = [(seg, g) for seg, g in marker_set.groups(template.marker_names) if len(g) >= 2]
    out.rigid_groups = [g for _, g in groups]
    out.extra = {
        **out.extra,
        "group_names": [seg for seg, _ in groups],
        "marker_set": marker_set.name,
    }
    return out
