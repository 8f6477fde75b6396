"""Shared XML helpers of the VSK, OpenSim and QTM readers."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mocapkit.errors import InputFileError

MAX_XML_BYTES = 64 * 2**20  # marker-set files are kilobytes; refuse anything absurd


def parse_xml(path: Path, what: str) -> ET.Element:
    """The root element, or an :class:`InputFileError` naming the line of the fault."""
    if path.stat().st_size > MAX_XML_BYTES:
        raise InputFileError(f"{path.stat().st_size} bytes is too large for a {what}", path)
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        line = exc.position[0] if exc.position else "?"
        raise InputFileError(f"line {line}: malformed XML in a {what} ({exc})", path) from None


def local(tag: str) -> str:
    """A tag without its ``{namespace}``."""
    return tag.rsplit("}", 1)[-1]


def root_tag(path: Path) -> str:
    """The root element's name, reading only the start of the file."""
    try:
        for _, elem in ET.iterparse(path, events=("start",)):
            return local(elem.tag)
    except ET.ParseError:
        return ""
    return ""


def write_xml(root: ET.Element, path: Path) -> None:
    ET.indent(root, space="  ")
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


# -- OpenSim models (.osim): each body's frame in ground at the default pose ----------------
def _numbers(elem: ET.Element | None, n: int) -> np.ndarray:
    """The first ``n`` numbers of an element's text (zeros when absent or malformed)."""
    try:
        vals = [float(v) for v in (elem.text or "").split()] if elem is not None else []
    except ValueError:
        vals = []
    return np.array((vals + [0.0] * n)[:n], dtype=np.float64)


def _child(elem: ET.Element, tag: str) -> ET.Element | None:
    return next((c for c in elem if local(c.tag) == tag), None)


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12 or angle == 0.0:
        return np.eye(3)
    k = axis / norm
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


def _xyz_rotation(angles: np.ndarray) -> np.ndarray:
    """OpenSim's orientation: body-fixed X, then Y, then Z rotations (radians)."""
    ex, ey, ez = np.eye(3)
    return (
        _axis_rotation(ex, angles[0])
        @ _axis_rotation(ey, angles[1])
        @ _axis_rotation(ez, angles[2])
    )


def _function(elem: ET.Element, q: float) -> float:
    """An OpenSim function of one coordinate at ``q`` (splines linearly interpolated)."""
    for f in elem:
        tag = local(f.tag)
        if tag == "LinearFunction":
            a, b = _numbers(_child(f, "coefficients"), 2)
            return a * q + b
        if tag == "Constant":
            return float(_numbers(_child(f, "value"), 1)[0])
        if tag in (
            "SimmSpline",
            "NaturalCubicSpline",
            "PiecewiseLinearFunction",
            "GCVSpline",
            "PiecewiseConstantFunction",
        ):
            x = (
                _numbers(_child(f, "x"), len((_child(f, "x").text or "").split()))
                if _child(f, "x") is not None
                else np.zeros(0)
            )
            y = _numbers(_child(f, "y"), len(x))
            return float(np.interp(q, x, y)) if len(x) else 0.0
        if tag == "MultiplierFunction":
            scale = float(_numbers(_child(f, "scale"), 1)[0])
            inner = _child(f, "function")
            return scale * _function(inner if inner is not None else f, q)
    return 0.0


def _joint_motion(joint: ET.Element, defaults: dict[str, float]) -> tuple:
    """``(R, p)`` of a joint's mobilizer at its coordinates' default values: a CustomJoint's
    SpatialTransform (rotations in order about their axes, then translations), a PinJoint's
    z rotation; other joints at their identity."""
    spatial = next((e for e in joint.iter() if local(e.tag) == "SpatialTransform"), None)
    if spatial is None:
        if local(joint.tag) == "PinJoint":
            coord = next((e for e in joint.iter() if local(e.tag) == "Coordinate"), None)
            q = defaults.get(coord.attrib.get("name", ""), 0.0) if coord is not None else 0.0
            return _axis_rotation(np.array([0.0, 0.0, 1.0]), q), np.zeros(3)
        return np.eye(3), np.zeros(3)
    rot, trans = np.eye(3), np.zeros(3)
    for axis in (e for e in spatial if local(e.tag) == "TransformAxis"):
        coords = (
            (_child(axis, "coordinates").text or "").split()
            if _child(axis, "coordinates") is not None
            else []
        )
        value = _function(axis, defaults.get(coords[0], 0.0) if coords else 0.0)
        direction = _numbers(_child(axis, "axis"), 3)
        if axis.attrib.get("name", "").startswith("rotation"):
            rot = rot @ _axis_rotation(direction, value)
        else:
            trans = trans + value * direction
    return rot, trans


def _compose(a: tuple, b: tuple) -> tuple:
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _inverse(a: tuple) -> tuple:
    return a[0].T, -a[0].T @ a[1]


def _offset(elem: ET.Element | None, position: str, orientation: str) -> tuple:
    if elem is None:
        return np.eye(3), np.zeros(3)
    return (
        _xyz_rotation(_numbers(_child(elem, orientation), 3)),
        _numbers(_child(elem, position), 3),
    )


def _frame_of(joint: ET.Element, socket: str) -> tuple[str, tuple]:
    """(body, offset in it) of an OpenSim 4 joint's parent or child frame."""
    ref = (_child(joint, socket).text or "").strip() if _child(joint, socket) is not None else ""
    frames = _child(joint, "frames")
    for frame in frames if frames is not None else []:
        if frame.attrib.get("name") == ref.rsplit("/", 1)[-1]:
            parent = (
                (_child(frame, "socket_parent").text or "").strip()
                if _child(frame, "socket_parent") is not None
                else ""
            )
            return parent.rstrip("/").rsplit("/", 1)[-1], _offset(
                frame, "translation", "orientation"
            )
    return ref.rstrip("/").rsplit("/", 1)[-1], (np.eye(3), np.zeros(3))


def opensim_body_frames(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each body's ``(R, p)`` in ground (metres) at the model's default pose.

    OpenSim 4 joints (``<JointSet>``, parent and child offset frames) and OpenSim 3 joints
    (inside each ``<Body>``: ``location_in_parent``/``orientation_in_parent`` and
    ``location``/``orientation``) are both read; coordinates take their ``default_value``.
    """
    root = parse_xml(path, "OpenSim model")
    defaults = {
        c.attrib.get("name", ""): float(_numbers(_child(c, "default_value"), 1)[0])
        for c in root.iter()
        if local(c.tag) == "Coordinate"
    }
    steps: dict[str, tuple[str, tuple]] = {}  # child body -> (parent body, child in parent)
    for body in (e for e in root.iter() if local(e.tag) == "Body"):
        holder = _child(body, "Joint")
        joint = next(iter(holder), None) if holder is not None else None
        if joint is not None and _child(joint, "parent_body") is not None:  # OpenSim 3
            x = _compose(
                _compose(
                    _offset(joint, "location_in_parent", "orientation_in_parent"),
                    _joint_motion(joint, defaults),
                ),
                _inverse(_offset(joint, "location", "orientation")),
            )
            steps[body.attrib.get("name", "")] = (
                (_child(joint, "parent_body").text or "").strip(),
                x,
            )
    jointset = next((e for e in root.iter() if local(e.tag) == "JointSet"), None)
    for joint in jointset.iter() if jointset is not None else []:
        if (
            _child(joint, "socket_parent_frame") is None
            or _child(joint, "socket_child_frame") is None
        ):
            continue
        parent, p_off = _frame_of(joint, "socket_parent_frame")
        child, c_off = _frame_of(joint, "socket_child_frame")
        steps[child] = (
            parent,
            _compose(_compose(p_off, _joint_motion(joint, defaults)), _inverse(c_off)),
        )
    frames: dict[str, tuple] = {"ground": (np.eye(3), np.zeros(3))}

    def resolve(name: str, depth: int = 0):
        if name not in frames and name in steps and depth < len(steps) + 1:
            parent, x = steps[name]
            up = resolve(parent, depth + 1)
            if up is not None:
                frames[name] = _compose(up, x)
        return frames.get(name)

    for name in steps:
        resolve(name)
    return frames
