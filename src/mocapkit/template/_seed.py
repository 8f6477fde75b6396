"""The seed paper's link tables: ``name  marker_i  marker_j  min  max`` rows (tabs or
spaces, ``#`` comments), one template per name. Markers are numbered from 1."""

from __future__ import annotations

from pathlib import Path

from mocapkit.errors import InputFileError
from mocapkit.template.model import ABSOLUTE, Link, Marker, Template


def read_seed_links(path: str | Path, tolerance: float = 3.0) -> list[Template]:
    """Read a seed link table; the seed used an absolute tolerance of 3 mm."""
    path = Path(path)
    if not path.exists():
        raise InputFileError("no such file", path)
    rows: dict[str, list[tuple[int, int, float, float]]] = {}
    for k, line in enumerate(path.read_text().splitlines(), start=1):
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
            raise InputFileError(f"line {k}: marker numbers and lengths must be numbers",
                                 path) from None
        rows.setdefault(cells[0], []).append((i, j, lo, hi))
    if not rows:
        raise InputFileError("no links in the file", path)
    templates = []
    for name, links in rows.items():
        n = max(max(i, j) for i, j, _, _ in links)
        markers = [Marker(f"{name}_{k}") for k in range(1, n + 1)]
        templates.append(Template(
            name, markers,
            [Link(f"{name}_{i}", f"{name}_{j}", lo, hi) for i, j, lo, hi in links],
            tolerance=tolerance, tolerance_mode=ABSOLUTE,
            extra={"format": "seed", "path": str(path)}))
    return templates
