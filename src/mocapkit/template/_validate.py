"""Template validation: errors that make a template unusable and warnings that make it weak.

Each finding names the marker or link at fault, and the file line where a reader recorded it.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mocapkit.errors import MocapkitError
from mocapkit.template.model import MAX_MARKERS, Link, Template

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Issue:
    """One finding of :func:`validate_template`.

    ``where`` names the marker or link; ``line`` is the file line when known.
    """

    severity: str
    template: str
    where: str
    message: str
    line: int | None = None

    def __str__(self) -> str:
        at = f"line {self.line}: " if self.line is not None else ""
        return f"{at}{self.severity}: template {self.template!r}, {self.where}: {self.message}"


def _finite_tolerance(tol: float) -> bool:
    # an infinite tolerance would make every link accept any length
    return math.isfinite(tol) and tol >= 0


def _link_name(link: Link) -> str:
    return f"link {link.a}-{link.b}"


def components(template: Template) -> list[list[str]]:
    """Connected parts of the link graph, largest first, markers in template order."""
    n = template.n_markers
    if n == 0:
        return []
    known = {m.name: k for k, m in enumerate(template.markers)}
    ij = np.array(
        [(known[l.a], known[l.b]) for l in template.links if l.a in known and l.b in known],
        dtype=np.int64,
    ).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    parts = [
        [template.markers[k].name for k in np.flatnonzero(label == c)]
        for c in dict.fromkeys(label)
    ]
    return sorted(parts, key=len, reverse=True)


def validate_template(template: Template) -> list[Issue]:
    """Every error and warning of one template.

    Errors: more than ``MAX_MARKERS`` markers, duplicate marker names, duplicate links, a
    link to an unknown marker or to itself, min > max, a zero or negative length, a negative
    or non-finite tolerance, an unknown marker in a chain or rigid group.
    Warnings: a disconnected link graph, a marker with fewer than 2 links.
    """
    out: list[Issue] = []

    def add(severity, where, message, line=None):
        out.append(Issue(severity, template.name, where, message, line))

    if template.n_markers > MAX_MARKERS:  # the checks and matching below would take forever
        add(ERROR, "markers", f"{template.n_markers} markers is absurd (at most {MAX_MARKERS})")
        return out
    counts = Counter(m.name for m in template.markers)
    seen: set[str] = set()
    for m in template.markers:
        if not m.name.strip():
            add(ERROR, "marker", "empty marker name", m.line)
        elif counts[m.name] > 1 and m.name in seen:
            add(ERROR, f"marker {m.name!r}", "duplicate marker name", m.line)
        seen.add(m.name)
    names = set(counts)
    pairs: set[frozenset[str]] = set()
    for link in template.links:
        where = _link_name(link)
        for end in (link.a, link.b):
            if end not in names:
                add(ERROR, where, f"unknown marker {end!r}", link.line)
        if link.a == link.b:
            add(ERROR, where, "links a marker to itself", link.line)
        elif link.pair in pairs:
            add(ERROR, where, "duplicate link", link.line)
        pairs.add(link.pair)
        if not (math.isfinite(link.min) and math.isfinite(link.max)):
            add(
                ERROR,
                where,
                f"length must be a finite number, got {link.min}..{link.max}",
                link.line,
            )
        elif link.min > link.max:
            add(ERROR, where, f"min {link.min:g} is greater than max {link.max:g}", link.line)
        elif link.min <= 0:
            add(ERROR, where, f"zero or negative length {link.min:g}", link.line)
        if link.tolerance is not None and not _finite_tolerance(link.tolerance):
            add(
                ERROR,
                where,
                f"tolerance must be a finite number >= 0, got {link.tolerance:g}",
                link.line,
            )
    if not _finite_tolerance(template.tolerance):
        add(ERROR, "tolerance", f"must be a finite number >= 0, got {template.tolerance:g}")
    for kind, groups in (("chain", template.chains), ("rigid group", template.rigid_groups)):
        for k, group in enumerate(groups):
            for name in group:
                if name not in names:
                    add(ERROR, f"{kind} {k + 1}", f"unknown marker {name!r}")
    if any(i.severity == ERROR for i in out):
        return out  # the graph checks below assume valid names
    unmeasured = template.extra.get("vsk", {}).get("unmeasured", [])
    if unmeasured:
        add(
            WARNING,
            "sticks",
            f"{len(unmeasured)} stick(s) cross a joint and have no fixed "
            "length (e.g. " + "-".join(unmeasured[0]) + "); learn them from a labeled trial "
            "(mocapkit template build TRIAL --links FILE)",
        )
    if not template.links:
        add(
            WARNING,
            "links",
            "no links: learn them from a labeled trial "
            "(mocapkit template build TRIAL --links FILE)",
        )
        return out
    parts = components(template)
    if len(parts) > 1:
        shown = "; ".join(", ".join(p[:4]) + (" ..." if len(p) > 4 else "") for p in parts[:4])
        add(
            WARNING,
            "link graph",
            f"disconnected: {len(parts)} parts ({shown}); the parts are matched independently",
            None,
        )
    degree = Counter(end for l in template.links for end in (l.a, l.b))
    for m in template.markers:
        if degree[m.name] < 2:
            add(
                WARNING,
                f"marker {m.name!r}",
                f"only {degree[m.name]} link(s); a marker needs at least 2 to be placed",
                m.line,
            )
    return out


def check_template(template: Template, path=None) -> list[Issue]:
    """Raise :class:`MocapkitError` listing the errors, if any; return the warnings."""
    issues = validate_template(template)
    errors = [str(i) for i in issues if i.severity == ERROR]
    if errors:
        more = f" (and {len(errors) - 3} more)" if len(errors) > 3 else ""
        raise MocapkitError("; ".join(errors[:3]) + more, path or template.origin)
    return [i for i in issues if i.severity == WARNING]
