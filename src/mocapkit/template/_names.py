"""Marker sets that carry names but no lengths: OpenSim ``MarkerSet.xml`` (markers fixed to
bodies) and Qualisys QTM label lists. Their templates have no links until
:func:`~mocapkit.template.build_template` learns them from a labeled trial."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template._xml import local, opensim_body_frames, parse_xml, write_xml
from mocapkit.template.model import MODEL, Marker, Template
from mocapkit.units import mm_per_unit


def _body(marker: ET.Element) -> str | None:
    for child in marker:
        tag = local(child.tag)
        if tag in ("socket_parent_frame", "body") and child.text and child.text.strip():
            return child.text.strip().rstrip("/").rsplit("/", 1)[-1]
    return None


def _model_reference(
    path: Path, names: list[str], body_of: dict[str, str], location: dict[str, np.ndarray]
) -> tuple[np.ndarray | None, str | None]:
    """(M, 3) marker positions in mm at the default pose of an OpenSim model (``.osim``)
    beside the MarkerSet that holds all its bodies, and the model's file name; ``(None,
    None)`` when there is none."""
    needed = set(body_of.values())
    for model in sorted(path.parent.glob("*.osim")):
        try:
            frames = opensim_body_frames(model)
        except InputFileError:
            continue
        if not needed <= set(frames):
            continue
        ref = np.full((len(names), 3), np.nan)
        for k, n in enumerate(names):
            if n in body_of and n in location:
                rot, origin = frames[body_of[n]]
                ref[k] = (rot @ location[n] + origin) * 1000.0
        return ref, model.name
    return None, None


def read_opensim(path: Path) -> list[Template]:
    """Markers, their bodies (the rigid groups) and, when an OpenSim model (``.osim``) with
    those bodies is beside the file, the reference pose: each marker's ``location`` (in its
    body's frame, metres) taken through the model's default pose, in mm."""
    root = parse_xml(path, "OpenSim MarkerSet file")
    markers, body_of, location = [], {}, {}
    for elem in (e for e in root.iter() if local(e.tag) == "Marker"):
        name = (elem.attrib.get("name") or "").strip()
        if not name:
            raise InputFileError("a <Marker> has no name attribute", path)
        markers.append(Marker(name))
        body = _body(elem)
        if body:
            body_of[name] = body
        loc = next((c for c in elem if local(c.tag) == "location"), None)
        if loc is not None and loc.text and len(loc.text.split()) == 3:
            try:
                location[name] = np.array([float(v) for v in loc.text.split()])
            except ValueError:
                raise InputFileError(
                    f"marker {name!r}: location must be 3 numbers, got {loc.text.strip()!r}", path
                ) from None
    if not markers:
        raise InputFileError("no <Marker> elements: not an OpenSim MarkerSet file", path)
    bodies: dict[str, list[str]] = {}
    for name, body in body_of.items():
        bodies.setdefault(body, []).append(name)
    groups = [(b, g) for b, g in bodies.items() if len(g) >= 2]
    marker_set = next((e for e in root.iter() if local(e.tag) == "MarkerSet"), None)
    name = (marker_set.attrib.get("name") if marker_set is not None else None) or path.stem
    reference, model = _model_reference(path, [m.name for m in markers], body_of, location)
    opensim = {"bodies": body_of} | ({"model": model} if model else {})
    return [
        Template(
            name,
            markers,
            rigid_groups=[g for _, g in groups],
            reference=reference,
            reference_pose=MODEL,  # the model's default pose, every coordinate at zero
            extra={"opensim": opensim, "group_names": [b for b, _ in groups]},
            origin=str(path),
        )
    ]


def write_opensim(templates: list[Template], path: Path) -> None:
    """Markers fixed to one body per rigid group; locations (metres) from the reference pose
    relative to the group's centroid when there is one."""
    if len(templates) != 1:
        raise MocapkitError(f"a MarkerSet file holds one marker set, got {len(templates)}", path)
    t = templates[0]
    body_of = dict(t.extra.get("opensim", {}).get("bodies", {}))
    names = t.extra.get("group_names", [])
    for k, group in enumerate(t.rigid_groups):
        for m in group:
            body_of.setdefault(m, names[k] if k < len(names) else f"body{k + 1}")
    scale = mm_per_unit(t.units) / 1000.0
    location = {}
    if t.reference is not None:
        for body in set(body_of.values()):
            idx = [t.index(m) for m in body_of if body_of[m] == body]
            centre = np.nanmean(t.reference[idx], axis=0)
            for k in idx:
                location[t.markers[k].name] = (t.reference[k] - centre) * scale
    root = ET.Element("OpenSimDocument", Version="40000")
    objects = ET.SubElement(ET.SubElement(root, "MarkerSet", name=t.name), "objects")
    for m in t.markers:
        elem = ET.SubElement(objects, "Marker", name=m.name)
        body = body_of.get(m.name, "ground")
        ET.SubElement(elem, "socket_parent_frame").text = f"/bodyset/{body}"
        loc = location.get(m.name, np.zeros(3))
        ET.SubElement(elem, "location").text = " ".join(f"{v:.6g}" for v in np.nan_to_num(loc))
        ET.SubElement(elem, "fixed").text = "false"
    write_xml(root, path)


def read_qtm_labels(path: Path) -> list[Template]:
    root = parse_xml(path, "QTM label list")
    markers, colors = [], {}
    for traj in (e for e in root.iter() if local(e.tag) == "Trajectory"):
        name_elem = next((c for c in traj if local(c.tag) == "Name"), None)
        name = (name_elem.text or "").strip() if name_elem is not None else ""
        if not name:
            raise InputFileError("a <Trajectory> has no <Name>", path)
        markers.append(Marker(name))
        color = next((c for c in traj if local(c.tag) == "Color"), None)
        if color is not None:
            colors[name] = [color.attrib.get(k, "0") for k in "RGB"]
    if not markers:
        raise InputFileError("no <Trajectory> names in the QTM label list", path)
    return [Template(path.stem, markers, extra={"qtm": {"colors": colors}}, origin=str(path))]
