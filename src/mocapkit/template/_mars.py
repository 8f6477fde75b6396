"""Motion Analysis Cortex marker sets (``.mars``): an INI-like file of ``[Sections]``.

``[Markers]`` rows are ``Marker#, Name, Color, PhysicalColor, Size, Optional``;
``[Linkages]`` rows are ``Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength,
ExtraStretch`` (Cortex 2.6) with an 8th field in Cortex 5 files (seed paper, Fig. 4).
ExtraStretch is a relative tolerance per link. Every other section, and the unused fields,
are kept verbatim in ``Template.extra["mars"]`` and written back.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template.model import RELATIVE, Link, Marker, Template

MARKERS_COMMENT = "Comment= Marker#, Name, Color, PhysicalColor, Size, Optional"
LINKS_COMMENT = ("Comment= Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength, "
                 "ExtraStretch")
DEFAULT_STRETCH = 0.15  # Cortex's default ExtraStretch


def _sections(lines: list[str], path: Path) -> list[tuple[str, int, list[tuple[int, str]]]]:
    """``(name, header line, [(line number, text), ...])`` in file order."""
    out: list[tuple[str, int, list[tuple[int, str]]]] = []
    for k, raw in enumerate(lines, start=1):
        text = raw.rstrip("\r\n")
        stripped = text.strip()
        if stripped.startswith("[") and stripped.endswith("]"):
            out.append((stripped[1:-1].strip(), k, []))
        elif out:
            out[-1][2].append((k, text))
        elif stripped:
            raise InputFileError(f"line {k}: text before the first [Section]: {stripped!r}",
                                 path)
    return out


def _rows(body: list[tuple[int, str]], section: str, path: Path):
    """Data rows of a section (``Comment=`` and ``NumberOf=`` lines are checked and dropped)."""
    number_of, rows = None, []
    for k, text in body:
        s = text.strip()
        if not s or s.startswith("Comment=") or s.startswith(","):
            continue  # Cortex wraps long comments onto lines that start with a comma
        if s.startswith("NumberOf="):
            try:
                number_of = (k, int(s.split("=", 1)[1]))
            except ValueError:
                raise InputFileError(f"line {k}: [{section}] NumberOf must be an integer, "
                                     f"got {s!r}", path) from None
            continue
        rows.append((k, [c.strip() for c in s.split(",")]))
    if number_of is not None and number_of[1] != len(rows):
        raise InputFileError(f"line {number_of[0]}: [{section}] says NumberOf="
                             f"{number_of[1]} but has {len(rows)} rows", path)
    return rows


def _float(cell: str, what: str, k: int, path: Path) -> float:
    try:
        return float(cell)
    except ValueError:
        raise InputFileError(f"line {k}: {what} must be a number, got {cell!r}", path) from None


def read_mars(path: Path) -> list[Template]:
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    newline = "\r\n" if "\r\n" in text else "\n"
    lines = text.splitlines()
    sections = _sections(lines, path)
    by_name = {name: (k, body) for name, k, body in sections}
    if "Markers" not in by_name:
        raise InputFileError("no [Markers] section: not a Cortex .mars file", path)
    markers, number, marker_rows = [], {}, []
    for k, cells in _rows(by_name["Markers"][1], "Markers", path):
        if len(cells) < 2 or not cells[1]:
            raise InputFileError(f"line {k}: expected 'Marker#, Name, ...', got "
                                 f"{', '.join(cells)!r}", path)
        try:
            num = int(cells[0])
        except ValueError:
            raise InputFileError(f"line {k}: marker number must be an integer, got "
                                 f"{cells[0]!r}", path) from None
        if num in number:
            raise InputFileError(f"line {k}: marker number {num} is used twice", path)
        optional = len(cells) > 5 and cells[5] not in ("", "0")
        number[num] = cells[1]
        markers.append(Marker(cells[1], required=not optional, line=k))
        marker_rows.append([cells[1], *cells[2:5]])
    links, link_rows, stretches = [], [], []
    for k, cells in _rows(by_name.get("Linkages", (0, []))[1], "Linkages", path):
        if len(cells) not in (7, 8):
            raise InputFileError(f"line {k}: a link row has 7 fields (Cortex 2.6) or 8 "
                                 f"(Cortex 5), got {len(cells)}", path)
        ends = cells[3].split()
        try:
            i, j = (int(e) for e in ends)
        except ValueError:
            raise InputFileError(f"line {k}: expected two marker numbers 'i j', got "
                                 f"{cells[3]!r}", path) from None
        for e in (i, j):
            if e not in number:
                raise InputFileError(f"line {k}: link names marker number {e}, which "
                                     "[Markers] does not define", path)
        lo = _float(cells[4], "MinLength", k, path)
        hi = _float(cells[5], "MaxLength", k, path)
        stretch = _float(cells[6], "ExtraStretch", k, path)
        links.append(Link(number[i], number[j], lo, hi, stretch, line=k))
        stretches.append(stretch)
        link_rows.append([number[i], number[j], cells[0], cells[1], cells[2],
                          *cells[7:]])
    # the most common ExtraStretch is the template's; others stay per link
    tolerance = Counter(stretches).most_common(1)[0][0] if stretches else DEFAULT_STRETCH
    for l in links:
        if l.tolerance == tolerance:
            l.tolerance = None
    kept = [{"name": name, "lines": [text for _, text in body]}
            for name, _, body in sections if name not in ("Markers", "Linkages")]
    order = [name for name, _, _ in sections]
    name = path.stem
    general = by_name.get("General Information")
    if general:
        for _, text in general[1]:
            if text.strip().startswith("ProjectName=") and text.split("=", 1)[1].strip():
                name = text.split("=", 1)[1].strip()
    extra = {"mars": {"sections": kept, "order": order, "markers": marker_rows,
                      "links": link_rows, "newline": newline}}
    return [Template(name, markers, links, tolerance=tolerance, tolerance_mode=RELATIVE,
                     units="mm", extra=extra, origin=str(path))]


def _relative_stretch(t: Template) -> list[float]:
    """ExtraStretch per link; an absolute tolerance becomes the stretch that covers it."""
    tols = t.link_tolerances()
    if t.tolerance_mode == RELATIVE:
        return [float(x) for x in tols]
    # rounded up to the 6 decimals written, so the range never shrinks
    return [math.ceil(tol / l.min * 1e6) / 1e6 if l.min > 0 else 0.0
            for tol, l in zip(tols, t.links, strict=True)]


def write_mars(templates: list[Template], path: Path) -> None:
    if len(templates) != 1:
        raise MocapkitError(f"a .mars file holds one marker set, got {len(templates)} "
                            "templates (write .toml, or one .mars per template)", path)
    t = templates[0]
    mars = t.extra.get("mars", {})
    marker_extra = {row[0]: row[1:] for row in mars.get("markers", [])}
    link_extra = {frozenset(row[:2]): row[2:] for row in mars.get("links", [])}
    number = {m.name: k for k, m in enumerate(t.markers, start=1)}
    marker_lines = [MARKERS_COMMENT, f"NumberOf={len(t.markers)}"]
    for m in t.markers:
        color, phys, size = (marker_extra.get(m.name, []) + [""] * 3)[:3]
        color = color or str((number[m.name] - 1) % 16)
        marker_lines.append(f"{number[m.name]}, {m.name}, {color}, {phys or '0'}, "
                            f"{size or '0.000000'}, {0 if m.required else 1}")
    link_lines = [LINKS_COMMENT, f"NumberOf={len(t.links)}"]
    for l, stretch in zip(t.links, _relative_stretch(t), strict=True):
        name, color, kind, *rest = (link_extra.get(l.pair) or ["Link", "0", "0"])
        cells = [name, color, kind, f"{number[l.a]} {number[l.b]}", f"{l.min:.6f}",
                 f"{l.max:.6f}", f"{stretch:.6f}", *rest]
        link_lines.append(", ".join(cells))
    kept = {s["name"]: s["lines"] for s in mars.get("sections", [])}
    order = mars.get("order") or ["General Information", "Markers", "Linkages"]
    if "General Information" not in kept:
        kept["General Information"] = ["Version=5", f"ProjectName={t.name}"]
    for needed in ("General Information", "Markers", "Linkages"):
        if needed not in order:
            order = [*order, needed]
    out: list[str] = []
    for name in order:
        out.append(f"[{name}]")
        if name == "Markers":
            out += marker_lines
        elif name == "Linkages":
            out += link_lines
        else:
            out += kept.get(name, [])
    for name, lines in kept.items():  # sections the order list did not know
        if name not in order:
            out += [f"[{name}]", *lines]
    if not all(math.isfinite(l.min) and math.isfinite(l.max) for l in t.links):
        raise MocapkitError("a .mars link needs finite lengths", path)
    newline = mars.get("newline", "\n")
    path.write_bytes((newline.join(out) + newline).encode("utf-8"))
