"""The seed paper's link tables: ``name  marker_i  marker_j  min  max`` rows (tabs or
spaces, ``#`` comments), one template per name. Markers are numbered from 1 and named
``{name}_{number}``. A table whose links all keep their length (``max - min`` within
:data:`RIGID_MM` or :data:`RIGID_SHARE` of the length) and connect all its markers is one
rigid board: its one segment is the rigid group."""

from __future__ import annotations

from pathlib import Path

from mocapkit.errors import InputFileError
from mocapkit.template.model import ABSOLUTE, MAX_MARKERS, Link, Marker, Template

RIGID_MM, RIGID_SHARE = 5.0, 0.03  # a range this narrow is one rigid body's distance


def _rigid(n: int, links: list[Link]) -> bool:
    """All ``n`` markers joined by links that keep their length."""
    if not links or any(l.max - l.min > max(RIGID_MM, RIGID_SHARE * l.max) for l in links):
        return False
    parent = {l.a: l.a for l in links} | {l.b: l.b for l in links}

    def root(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for l in links:
        parent[root(l.a)] = root(l.b)
    return len(parent) == n and len({root(x) for x in parent}) == 1


def read_seed_links(path: str | Path, tolerance: float = 3.0) -> list[Template]:
    """Read a seed link table; the seed used an absolute tolerance of 3 mm."""
    path = Path(path)
    if not path.exists():
        raise InputFileError("no such file", path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[: exc.start].count(b"\n") + 1
        raise InputFileError(f"line {line}: not UTF-8 text ({exc.reason})", path) from None
    rows: dict[str, list[tuple[int, int, float, float, int]]] = {}
    for k, line in enumerate(text.splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        cells = text.split()
        if len(cells) == 4:  # a single unnamed template: i j min max
            cells = [path.stem, *cells]
        if len(cells) != 5:
            raise InputFileError(f"line {k}: expected 'name i j min max', got {line!r}", path)
        try:
            i, j, lo, hi = int(cells[1]), int(cells[2]), float(cells[3]), float(cells[4])
        except ValueError:
            raise InputFileError(
                f"line {k}: marker numbers and lengths must be numbers", path
            ) from None
        if min(i, j) < 1:
            raise InputFileError(f"line {k}: markers are numbered from 1, got {i} {j}", path)
        if max(i, j) > MAX_MARKERS:
            raise InputFileError(
                f"line {k}: marker number {max(i, j)} is absurd (a template "
                f"has at most {MAX_MARKERS} markers)",
                path,
            )
        rows.setdefault(cells[0], []).append((i, j, lo, hi, k))
    if not rows:
        raise InputFileError("no links in the file", path)
    templates = []
    for name, links in rows.items():
        n = max(max(i, j) for i, j, _, _, _ in links)
        markers = [Marker(f"{name}_{k}") for k in range(1, n + 1)]
        board = [Link(f"{name}_{i}", f"{name}_{j}", lo, hi, line=k) for i, j, lo, hi, k in links]
        rigid = _rigid(n, board)
        templates.append(
            Template(
                name,
                markers,
                board,
                tolerance=tolerance,
                tolerance_mode=ABSOLUTE,
                rigid_groups=[[m.name for m in markers]] if rigid else [],
                extra={"group_names": [name]} if rigid else {},
                origin=str(path),
            )
        )
    return templates


def write_seed_links(templates: list[Template], path: str | Path) -> None:
    """Write ``name i j min max`` rows; markers are numbered in template order from 1.

    The table stores no tolerance, no marker names and no chains: a lossy export for the
    published MATLAB code.
    """
    for t in templates:
        if not t.name or len(t.name.split()) != 1 or t.name.startswith("#"):
            raise InputFileError(
                f"template name {t.name!r} cannot be a column of a seed "
                "link table (no spaces, no leading #)",
                path,
            )
    out = [
        "# mocapkit template export: name  marker_i  marker_j  min  max",
        "# markers numbered from 1 in this order:",
    ]
    for t in templates:
        out.append(f"#   {t.name}: " + " ".join(t.marker_names))
    for t in templates:
        number = {m.name: k for k, m in enumerate(t.markers, start=1)}
        for l in t.links:
            out.append(f"{t.name}\t{number[l.a]}\t{number[l.b]}\t{l.min:.6f}\t{l.max:.6f}")
    Path(path).write_text("\n".join(out) + "\n")
