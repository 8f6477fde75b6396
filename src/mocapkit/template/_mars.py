"""Motion Analysis Cortex marker sets (``.mars``): an INI-like file of ``[Sections]``.

``[Markers]`` rows are ``Marker#, Name, Color, PhysicalColor, Size, Optional``;
``[Linkages]`` rows are ``Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength,
ExtraStretch`` (Cortex 2.6) with an 8th field in Cortex 5 files (seed paper, Fig. 4).
ExtraStretch is a relative tolerance per link. ``[Segments]`` rows are ``Segment#, Name,
Parent, OriginMarker#, LongAxisMarker#, PlaneAxisMarker#, X/Y/ZRotationOffset``: the three
markers that define each segment's frame are its members (see :func:`_segments`), the rigid
groups. ``[ModelPose]`` rows are ``Marker#, X, Y, Z`` (a marker name in place of the number,
or bare ``X, Y, Z`` rows in marker order, are read too): the reference pose. Every other
section, and the unused fields, are kept verbatim in ``Template.extra["mars"]`` and written
back.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template.model import RELATIVE, Link, Marker, Template

MARKERS_COMMENT = "Comment= Marker#, Name, Color, PhysicalColor, Size, Optional"
LINKS_COMMENT = (
    "Comment= Name, LinkColor, LinkType, Marker1# Marker2#, MinLength, MaxLength, ExtraStretch"
)
DEFAULT_STRETCH = 0.15  # Cortex's default ExtraStretch
CORTEX_EMPTY = 9.99e6  # Cortex writes 9999999 for a coordinate it does not know
TIGHT_MM, TIGHT_SHARE = 5.0, 0.03  # a link whose range is this narrow joins rigid markers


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
            raise InputFileError(f"line {k}: text before the first [Section]: {stripped!r}", path)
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
                raise InputFileError(
                    f"line {k}: [{section}] NumberOf must be an integer, got {s!r}", path
                ) from None
            continue
        rows.append((k, [c.strip() for c in s.split(",")]))
    if number_of is not None and number_of[1] != len(rows):
        raise InputFileError(
            f"line {number_of[0]}: [{section}] says NumberOf="
            f"{number_of[1]} but has {len(rows)} rows",
            path,
        )
    return rows


def _float(cell: str, what: str, k: int, path: Path) -> float:
    try:
        return float(cell)
    except ValueError:
        raise InputFileError(f"line {k}: {what} must be a number, got {cell!r}", path) from None


def _loose_rows(body: list[tuple[int, str]], section: str, path: Path):
    """Rows of an optional section; a file that wraps each row onto two lines (as Cortex
    wraps the section's comment) has twice ``NumberOf`` lines, joined here in pairs."""
    rows, number_of = [], None
    for k, text in body:
        s = text.strip()
        if not s or s.startswith("Comment=") or s.startswith(","):
            continue
        if "=" in s:  # NumberOf=, or key=value settings the section may carry
            key, _, value = s.partition("=")
            if key.strip() == "NumberOf":
                try:
                    number_of = (k, int(value))
                except ValueError:
                    raise InputFileError(
                        f"line {k}: [{section}] NumberOf must be an integer, got {s!r}", path
                    ) from None
            continue
        rows.append((k, [c.strip() for c in s.split(",")] if "," in s else s.split()))
    if number_of is not None and number_of[1] != len(rows):
        if number_of[1] and len(rows) == 2 * number_of[1]:
            rows = [(rows[i][0], rows[i][1] + rows[i + 1][1]) for i in range(0, len(rows), 2)]
        else:
            raise InputFileError(
                f"line {number_of[0]}: [{section}] says NumberOf="
                f"{number_of[1]} but has {len(rows)} rows",
                path,
            )
    return rows


def _model_pose(body, number: dict[int, str], names: list[str], path: Path):
    """(M, 3) marker positions of ``[ModelPose]`` (NaN where not given), or ``None``."""
    index = {n: k for k, n in enumerate(names)}
    ref = np.full((len(names), 3), np.nan)
    rows = _loose_rows(body, "ModelPose", path)
    for r, (k, cells) in enumerate(rows):
        if len(cells) == 3:  # bare coordinates, in marker order
            who, xyz = (names[r] if r < len(names) else None), cells
        elif len(cells) >= 4:
            who, xyz = cells[0], cells[1:4]
            try:
                who = number.get(int(who))
            except ValueError:
                who = who if who in index else None
        else:
            raise InputFileError(
                f"line {k}: a [ModelPose] row is 'Marker#, X, Y, Z', got {', '.join(cells)!r}",
                path,
            )
        if who is None:
            continue  # a virtual marker, or a number [Markers] does not define
        pos = np.array(
            [_float(c, "a [ModelPose] coordinate", k, path) if c else np.nan for c in xyz]
        )
        ref[index[who]] = np.where(np.abs(pos) >= CORTEX_EMPTY, np.nan, pos)
    return ref if np.isfinite(ref).any() else None


def _tightness(marker: str, others: list[str], spans: dict) -> float:
    """Mean relative width ``(max - min) / max`` of the links from ``marker`` to ``others``
    (infinite without any): how rigidly the marker rides with them."""
    widths = [spans[frozenset((marker, o))] for o in others if frozenset((marker, o)) in spans]
    return float(np.mean(widths)) if widths else math.inf


def _is_tight(link: Link) -> bool:
    return link.max - link.min <= max(TIGHT_MM, TIGHT_SHARE * link.max)


def _segments(body, number: dict[int, str], links: list[Link], path: Path):
    """``[(segment name, [markers])]`` of ``[Segments]``, each marker on one segment.

    A segment's members are its origin, long-axis and plane-axis markers (virtual markers
    and 0 are skipped). A marker that defines several segments stays on the one its links
    are tightest with (Cortex learns a link's range over a range-of-motion trial, so links
    within a segment are narrow); a marker no segment names joins the segment it has narrow
    links to (at least two, and no wide one).
    """
    claims: dict[str, list[str]] = {}
    order: list[str] = []
    for k, cells in _loose_rows(body, "Segments", path):
        if len(cells) < 3:
            raise InputFileError(
                f"line {k}: a [Segments] row is 'Segment#, Name, Parent, "
                f"OriginMarker#, LongAxisMarker#, PlaneAxisMarker#, ...', "
                f"got {', '.join(cells)!r}",
                path,
            )
        name = cells[1]
        order.append(name)
        for cell in cells[3:6]:
            if not cell:
                continue
            try:
                who = number.get(int(float(cell)))
            except ValueError:
                raise InputFileError(
                    f"line {k}: segment {name!r}: marker numbers must be integers, got {cell!r}",
                    path,
                ) from None
            if who is not None and name not in claims.setdefault(who, []):
                claims[who].append(name)
    spans = {l.pair: (l.max - l.min) / l.max if l.max > 0 else math.inf for l in links}
    members: dict[str, list[str]] = {seg: [] for seg in order}
    for who, segs in claims.items():
        best = min(
            segs,
            key=lambda seg: _tightness(
                who, [m for m, s in claims.items() if seg in s and m != who], spans
            ),
        )
        members[best].append(who)
    tight = {l.pair for l in links if _is_tight(l)}
    for who in dict.fromkeys([l.a for l in links] + [l.b for l in links]):
        if who in claims:
            continue
        fits = [
            (sum(frozenset((who, m)) in tight for m in g), seg)
            for seg, g in members.items()
            if not any(
                frozenset((who, m)) in spans and frozenset((who, m)) not in tight for m in g
            )
        ]
        fits = [f for f in fits if f[0] >= 2]
        if fits:
            members[max(fits, key=lambda f: f[0])[1]].append(who)
    return [(seg, g) for seg, g in members.items() if g]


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
            raise InputFileError(
                f"line {k}: expected 'Marker#, Name, ...', got {', '.join(cells)!r}", path
            )
        try:
            num = int(cells[0])
        except ValueError:
            raise InputFileError(
                f"line {k}: marker number must be an integer, got {cells[0]!r}", path
            ) from None
        if num in number:
            raise InputFileError(f"line {k}: marker number {num} is used twice", path)
        optional = len(cells) > 5 and cells[5] not in ("", "0")
        number[num] = cells[1]
        markers.append(Marker(cells[1], required=not optional, line=k))
        marker_rows.append([cells[1], *cells[2:5]])
    links, link_rows, stretches = [], [], []
    for k, cells in _rows(by_name.get("Linkages", (0, []))[1], "Linkages", path):
        if len(cells) not in (7, 8):
            raise InputFileError(
                f"line {k}: a link row has 7 fields (Cortex 2.6) or 8 "
                f"(Cortex 5), got {len(cells)}",
                path,
            )
        ends = cells[3].split()
        try:
            i, j = (int(e) for e in ends)
        except ValueError:
            raise InputFileError(
                f"line {k}: expected two marker numbers 'i j', got {cells[3]!r}", path
            ) from None
        for e in (i, j):
            if e not in number:
                raise InputFileError(
                    f"line {k}: link names marker number {e}, which [Markers] does not define",
                    path,
                )
        lo = _float(cells[4], "MinLength", k, path)
        hi = _float(cells[5], "MaxLength", k, path)
        stretch = _float(cells[6], "ExtraStretch", k, path)
        links.append(Link(number[i], number[j], lo, hi, stretch, line=k))
        stretches.append(stretch)
        link_rows.append([number[i], number[j], cells[0], cells[1], cells[2], *cells[7:]])
    # the most common ExtraStretch is the template's; others stay per link
    tolerance = Counter(stretches).most_common(1)[0][0] if stretches else DEFAULT_STRETCH
    for l in links:
        if l.tolerance == tolerance:
            l.tolerance = None
    names = [m.name for m in markers]
    segments = (
        _segments(by_name["Segments"][1], number, links, path) if "Segments" in by_name else []
    )
    groups = [(seg, g) for seg, g in segments if len(g) >= 2]
    reference = (
        _model_pose(by_name["ModelPose"][1], number, names, path)
        if "ModelPose" in by_name
        else None
    )
    kept = [
        {"name": name, "lines": [text for _, text in body]}
        for name, _, body in sections
        if name not in ("Markers", "Linkages")
    ]
    order = [name for name, _, _ in sections]
    name = path.stem
    general = by_name.get("General Information")
    if general:
        for _, text in general[1]:
            if text.strip().startswith("ProjectName=") and text.split("=", 1)[1].strip():
                name = text.split("=", 1)[1].strip()
    extra = {
        "mars": {
            "sections": kept,
            "order": order,
            "markers": marker_rows,
            "links": link_rows,
            "newline": newline,
        }
    }
    if groups:
        extra["group_names"] = [seg for seg, _ in groups]
    return [
        Template(
            name,
            markers,
            links,
            tolerance=tolerance,
            tolerance_mode=RELATIVE,
            rigid_groups=[g for _, g in groups],
            reference=reference,
            units="mm",
            extra=extra,
            origin=str(path),
        )
    ]


def _relative_stretch(t: Template) -> list[float]:
    """ExtraStretch per link; an absolute tolerance becomes the stretch that covers it."""
    tols = t.link_tolerances()
    if t.tolerance_mode == RELATIVE:
        return [float(x) for x in tols]
    # rounded up to the 6 decimals written, so the range never shrinks
    return [
        math.ceil(tol / l.min * 1e6) / 1e6 if l.min > 0 else 0.0
        for tol, l in zip(tols, t.links, strict=True)
    ]


def _pose_lines(
    t: Template, lines: list[str] | None, number: dict[str, int], path: Path
) -> list[str]:
    """``[ModelPose]`` lines of the reference pose: the file's own when they say the same."""
    if lines is not None:
        try:
            old = _model_pose(
                list(enumerate(lines, start=1)),
                {k: n for n, k in number.items()},
                t.marker_names,
                path,
            )
        except InputFileError:
            old = None
        if old is not None and np.allclose(old, t.reference, rtol=0, atol=1e-6, equal_nan=True):
            return lines
    out = ["Comment= Marker#, X, Y, Z", f"NumberOf={t.n_markers}"]
    for m, xyz in zip(t.markers, t.reference, strict=True):
        cells = [f"{v:.6f}" if np.isfinite(v) else "9999999" for v in xyz]
        out.append(f"{number[m.name]}, " + ", ".join(cells))
    return out


def write_mars(templates: list[Template], path: Path) -> None:
    if len(templates) != 1:
        raise MocapkitError(
            f"a .mars file holds one marker set, got {len(templates)} "
            "templates (write .toml, or one .mars per template)",
            path,
        )
    t = templates[0]
    mars = t.extra.get("mars", {})
    marker_extra = {row[0]: row[1:] for row in mars.get("markers", [])}
    link_extra = {frozenset(row[:2]): row[2:] for row in mars.get("links", [])}
    number = {m.name: k for k, m in enumerate(t.markers, start=1)}
    marker_lines = [MARKERS_COMMENT, f"NumberOf={len(t.markers)}"]
    for m in t.markers:
        color, phys, size = (marker_extra.get(m.name, []) + [""] * 3)[:3]
        color = color or str((number[m.name] - 1) % 16)
        marker_lines.append(
            f"{number[m.name]}, {m.name}, {color}, {phys or '0'}, "
            f"{size or '0.000000'}, {0 if m.required else 1}"
        )
    link_lines = [LINKS_COMMENT, f"NumberOf={len(t.links)}"]
    for l, stretch in zip(t.links, _relative_stretch(t), strict=True):
        name, color, kind, *rest = link_extra.get(l.pair) or ["Link", "0", "0"]
        cells = [
            name,
            color,
            kind,
            f"{number[l.a]} {number[l.b]}",
            f"{l.min:.6f}",
            f"{l.max:.6f}",
            f"{stretch:.6f}",
            *rest,
        ]
        link_lines.append(", ".join(cells))
    kept = {s["name"]: s["lines"] for s in mars.get("sections", [])}
    order = mars.get("order") or ["General Information", "Markers", "Linkages"]
    if t.reference is not None:
        kept["ModelPose"] = _pose_lines(t, kept.get("ModelPose"), number, path)
        if "ModelPose" not in order:
            order = [*order, "ModelPose"]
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
