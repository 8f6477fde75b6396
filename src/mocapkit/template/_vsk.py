"""Vicon subject skeletons (``.vsk``, XML).

Markers come from ``<MarkerSet><Markers>``; each sits on a segment (``SEGMENT`` of the
marker in VSK 2.x, of its ``<TargetLocalPointToWorldPoint>`` in VSK 3.x) at a position in the
segment's frame, given as numbers or as names of ``<Parameter>`` values. ``<Sticks>`` become
links. A stick between two markers of one segment gets its length from their positions; a
stick across a joint has no fixed length, so it is kept in ``extra["vsk"]["unmeasured"]``
and :func:`~mocapkit.template.build_template` learns it from a trial. Segments become rigid
groups, and the segment tree becomes bone chains.

The reference pose is the skeleton at its default pose: each segment's frame is its
parent's composed with its joint's ``PRE-POSITION``/``PRE-ORIENTATION`` (orientations are
helical vectors, radians) and the inverse of ``POST-POSITION``/``POST-ORIENTATION`` (VSK 2.x)
or ``INVERSE-POST-POSITION``/``INVERSE-POST-ORIENTATION`` (VSK 3.x), every degree of
freedom at zero; a marker's position is its segment-frame position mapped through its
segment's frame. Markers whose segment or position cannot be resolved are NaN.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError, MocapkitError
from mocapkit.template._xml import local, parse_xml, write_xml
from mocapkit.template.model import MODEL, RELATIVE, Link, Marker, Template

# skin markers on one segment move by a few percent; this is Cortex's default stretch too
VSK_STRETCH = 0.15
_TOKEN = re.compile(r"^(-?)'?([A-Za-z_][\w.]*)'?(?:/([0-9.]+))?$")


def _parameters(root: ET.Element) -> dict[str, float]:
    values = {}
    for elem in root.iter():
        if local(elem.tag) in ("Parameter", "StaticParameter") and "NAME" in elem.attrib:
            try:
                values[elem.attrib["NAME"]] = float(elem.attrib.get("VALUE", "nan"))
            except ValueError:
                continue
    return values


def _position(text: str | None, params: dict[str, float]) -> np.ndarray | None:
    """A ``POSITION`` attribute: numbers, or (possibly negated) parameter names."""
    if not text:
        return None
    out = []
    for token in text.split():
        try:
            out.append(float(token))
            continue
        except ValueError:
            pass
        m = _TOKEN.match(token)
        if not m or m.group(2) not in params:
            return None
        value = params[m.group(2)] / (float(m.group(3)) if m.group(3) else 1.0)
        out.append(-value if m.group(1) else value)
    pos = np.array(out, dtype=np.float64)
    return pos if pos.shape == (3,) and np.isfinite(pos).all() else None


def _segment_tree(root: ET.Element) -> tuple[list[str], dict[str, str | None]]:
    """Segment names depth-first, and each segment's parent."""
    order, parent = [], {}

    def walk(elem, up):
        for child in elem:
            if local(child.tag) == "Segment":
                name = child.attrib.get("NAME", f"segment{len(order) + 1}")
                order.append(name)
                parent[name] = up
                walk(child, name)
            else:
                walk(child, up)

    for skeleton in (e for e in root.iter() if local(e.tag) == "Skeleton"):
        walk(skeleton, None)
    return order, parent


def _rotation(v: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a helical vector (axis times angle in radians; Rodrigues)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


def _joint_transform(joint: ET.Element, params: dict[str, float]):
    """``(R, p)`` taking child-segment coordinates to parent-segment ones (``x_parent =
    R x + p``) at the joint's zero pose, or ``None`` when a value cannot be resolved."""

    def vec(key):
        text = joint.attrib.get(key)
        return np.zeros(3) if text is None else _position(text, params)

    pre_p, pre_r = vec("PRE-POSITION"), vec("PRE-ORIENTATION")
    if "INVERSE-POST-POSITION" in joint.attrib or "INVERSE-POST-ORIENTATION" in joint.attrib:
        post_p, post_r, inverse = (
            vec("INVERSE-POST-POSITION"),
            vec("INVERSE-POST-ORIENTATION"),
            False,
        )
    else:
        post_p, post_r, inverse = vec("POST-POSITION"), vec("POST-ORIENTATION"), True
    if any(v is None for v in (pre_p, pre_r, post_p, post_r)):
        return None
    r_pre, r_post = _rotation(pre_r), _rotation(post_r)
    if inverse:  # POST maps child to joint: apply its inverse
        r_post, post_p = r_post.T, -r_post.T @ post_p
    return r_pre @ r_post, r_pre @ post_p + pre_p


def _segment_frames(root: ET.Element, params: dict[str, float]) -> dict[str, tuple]:
    """Each segment's ``(R, p)`` in the skeleton's common frame at the default pose
    (segments whose chain has an unresolved value are left out)."""
    frames: dict[str, tuple] = {}

    def walk(elem, up):
        for child in elem:
            if local(child.tag) != "Segment":
                walk(child, up)
                continue
            joint = next(
                (
                    j
                    for j in child
                    if local(j.tag).startswith("Joint") and local(j.tag) != "JointTemplate"
                ),
                None,
            )
            step = (np.eye(3), np.zeros(3)) if joint is None else _joint_transform(joint, params)
            pose = None
            if step is not None and up is not None:
                pose = (up[0] @ step[0], up[0] @ step[1] + up[1])
            if pose is not None:
                frames[child.attrib.get("NAME", "")] = pose
            walk(child, pose)

    for skeleton in (e for e in root.iter() if local(e.tag) == "Skeleton"):
        walk(skeleton, (np.eye(3), np.zeros(3)))
    return frames


def _reference(
    markers: list[Marker], segment_of: dict, position: dict, frames: dict
) -> np.ndarray | None:
    """(M, 3) marker positions at the default pose, NaN where unknown; ``None`` if none."""
    ref = np.full((len(markers), 3), np.nan)
    for k, m in enumerate(markers):
        pose, local_pos = frames.get(segment_of.get(m.name)), position.get(m.name)
        if pose is not None and local_pos is not None:
            ref[k] = pose[0] @ local_pos + pose[1]
    return ref if np.isfinite(ref).any() else None


def _chains(order: list[str], parent: dict, members: dict[str, list[str]]) -> list[list[str]]:
    """Bone chains down the segment tree: a chain runs through segments with one child and
    a new chain starts at each branch, from the last marker of the branching segment."""
    children: dict[str | None, list[str]] = {}
    for seg in order:
        children.setdefault(parent[seg], []).append(seg)
    chains: list[list[str]] = []

    def run(seg: str, start: list[str]):
        chain = list(start)
        while True:
            chain += [m for m in members.get(seg, []) if m not in chain]
            kids = children.get(seg, [])
            if len(kids) != 1:
                break
            seg = kids[0]
        if len(chain) >= 2:
            chains.append(chain)
        anchor = chain[-1:] if chain else []
        for kid in kids:
            run(kid, anchor)

    for top in children.get(None, []):
        run(top, [])
    return chains


def read_vsk(path: Path) -> list[Template]:
    root = parse_xml(path, "Vicon VSK file")
    if local(root.tag) != "KinematicModel":
        raise InputFileError(
            f"root element is <{local(root.tag)}>, not <KinematicModel>: not a Vicon VSK file",
            path,
        )
    params = _parameters(root)
    segment_of, position = {}, {}
    for target in (e for e in root.iter() if local(e.tag) == "TargetLocalPointToWorldPoint"):
        name = target.attrib.get("MARKER")
        if name:
            segment_of[name] = target.attrib.get("SEGMENT")
            position[name] = _position(target.attrib.get("POSITION"), params)
    markers = []
    for elem in (e for e in root.iter() if local(e.tag) == "Marker"):
        name = elem.attrib.get("NAME", "").strip()
        if not name:
            raise InputFileError("a <Marker> has no NAME", path)
        optional = elem.attrib.get("STATUS", "required").lower() == "optional"
        markers.append(Marker(name, required=not optional))
        segment_of.setdefault(name, elem.attrib.get("SEGMENT"))
        if position.get(name) is None:
            position[name] = _position(elem.attrib.get("POSITION"), params)
    if not markers:
        raise InputFileError("no <Marker> in <MarkerSet>", path)
    names = {m.name for m in markers}
    links, unmeasured = [], []
    for stick in (e for e in root.iter() if local(e.tag) == "Stick"):
        a, b = stick.attrib.get("MARKER1"), stick.attrib.get("MARKER2")
        for end in (a, b):
            if end not in names:
                raise InputFileError(
                    f"<Stick MARKER1={a!r} MARKER2={b!r}> names unknown marker {end!r}", path
                )
        pa, pb = position.get(a), position.get(b)
        length = float(np.linalg.norm(pa - pb)) if pa is not None and pb is not None else 0.0
        if segment_of.get(a) and segment_of.get(a) == segment_of.get(b) and length > 0:
            links.append(Link(a, b, length, length))
        else:  # across a joint, or positions unknown: the length must come from a trial
            unmeasured.append([a, b])
    order, parent = _segment_tree(root)
    members: dict[str, list[str]] = {}
    for m in markers:
        if segment_of.get(m.name):
            members.setdefault(segment_of[m.name], []).append(m.name)
    groups = [(seg, members[seg]) for seg in order if len(members.get(seg, [])) >= 2]
    groups += [(seg, g) for seg, g in members.items() if seg not in order and len(g) >= 2]
    extra = {
        "vsk": {
            "model": root.attrib.get("MODEL", ""),
            "unmeasured": unmeasured,
            "segments": {m.name: segment_of[m.name] for m in markers if segment_of.get(m.name)},
        },
        "group_names": [seg for seg, _ in groups],
    }
    reference = _reference(markers, segment_of, position, _segment_frames(root, params))
    return [
        Template(
            path.stem,
            markers,
            links,
            tolerance=VSK_STRETCH,
            tolerance_mode=RELATIVE,
            chains=_chains(order, parent, members),
            rigid_groups=[g for _, g in groups],
            reference=reference,
            reference_pose=MODEL,
            units="mm",
            extra=extra,
            origin=str(path),
        )
    ]


def write_vsk(templates: list[Template], path: Path) -> None:
    """A VSK whose segments are the rigid groups (one per ungrouped marker) and whose
    marker positions are the reference pose, so that lengths within a segment survive."""
    if len(templates) != 1:
        raise MocapkitError(f"a .vsk file holds one subject, got {len(templates)} templates", path)
    t = templates[0]
    names = t.extra.get("group_names", [])
    segment_of: dict[str, str] = {}
    for k, group in enumerate(t.rigid_groups):
        for name in group:
            segment_of.setdefault(name, names[k] if k < len(names) else f"segment{k + 1}")
    for m in t.markers:
        segment_of.setdefault(m.name, m.name)
    root = ET.Element("KinematicModel", MODEL=t.name, VERSION="3.2")
    skeleton = ET.SubElement(root, "Skeleton")
    for seg in dict.fromkeys(segment_of.values()):
        ET.SubElement(skeleton, "Segment", NAME=seg)
    markers = ET.SubElement(ET.SubElement(root, "MarkerSet"), "Markers")
    sticks = markers.makeelement("Sticks", {})
    markers_parent = root.find("MarkerSet")
    for k, m in enumerate(t.markers):
        attrs = {
            "NAME": m.name,
            "STATUS": "required" if m.required else "optional",
            "SEGMENT": segment_of[m.name],
            "RADIUS": "12.5",
        }
        if t.reference is not None and np.isfinite(t.reference[k]).all():
            attrs["POSITION"] = " ".join(f"{v:.6g}" for v in t.reference[k])
        ET.SubElement(markers, "Marker", attrs)
    pairs = [(l.a, l.b) for l in t.links]
    pairs += [tuple(p) for p in t.extra.get("vsk", {}).get("unmeasured", [])]
    for a, b in pairs:
        ET.SubElement(sticks, "Stick", MARKER1=a, MARKER2=b)
    markers_parent.append(sticks)
    if any(not math.isfinite(l.min) for l in t.links):
        raise MocapkitError("a link without a finite length", path)
    write_xml(root, path)
