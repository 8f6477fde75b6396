"""The parts of Qualisys Track Manager's real-time protocol (little-endian TCP, version
1.x) that mocapkit speaks, on the server side (``mocapkit replay``) and for fast decoding
of the unlabeled 3D components on the client side.

Every packet is ``<II`` (size including these 8 bytes, type) then its body. Command,
error and XML bodies are NUL-terminated text; an event body is one byte. A data packet is
``<qII`` (time stamp in microseconds, frame number, component count), then components,
each ``<II`` (size including these 8 bytes, component type) then its body; the 3D
components start with ``<Ihh`` (marker count, 2D drop rate, out-of-sync rate).
"""

from __future__ import annotations

import struct
from xml.sax.saxutils import escape

import numpy as np

from mocapkit.errors import MocapkitError

DEFAULT_PORT = 22223  # QTM's little-endian port
PROTOCOL_VERSION = "1.25"

# packet types
ERROR, COMMAND, XML, DATA, NO_MORE_DATA, C3D_FILE, EVENT = 0, 1, 2, 3, 4, 5, 6
# events
EVENT_CONNECTED = 1
EVENT_CONNECTION_CLOSED = 2
EVENT_CAPTURE_STOPPED = 4
EVENT_RT_FROM_FILE_STARTED = 8
EVENT_RT_FROM_FILE_STOPPED = 9
EVENT_QTM_SHUTTING_DOWN = 12
# components
C3D, C3D_NO_LABELS, C3D_RES, C3D_NO_LABELS_RES = 1, 2, 9, 10
COMPONENTS = {
    "3d": C3D,
    "3dres": C3D_RES,
    "3dnolabels": C3D_NO_LABELS,
    "3dnolabelsres": C3D_NO_LABELS_RES,
}
UNLABELED_COMPONENTS = ("3dnolabels", "3dnolabelsres")

HEADER = struct.Struct("<II")
DATA_HEADER = struct.Struct("<qII")
COMPONENT_3D = struct.Struct("<Ihh")
# one point of each 3D component
POINT_DTYPES = {
    C3D: np.dtype([("p", "<f4", 3)]),
    C3D_RES: np.dtype([("p", "<f4", 3), ("r", "<f4")]),
    C3D_NO_LABELS: np.dtype([("p", "<f4", 3), ("id", "<i4")]),
    C3D_NO_LABELS_RES: np.dtype([("p", "<f4", 3), ("id", "<i4"), ("r", "<f4")]),
}


def packet(kind: int, body: bytes) -> bytes:
    """One packet: header and body."""
    return HEADER.pack(HEADER.size + len(body), kind) + body


def text_packet(kind: int, text: str) -> bytes:
    """A command, error or XML packet (NUL-terminated text)."""
    return packet(kind, text.encode() + b"\0")


def event_packet(event: int) -> bytes:
    return packet(EVENT, bytes([event]))


def component_3d(
    kind: int,
    points: np.ndarray,
    ids: np.ndarray | None = None,
    residuals: np.ndarray | None = None,
) -> bytes:
    """One 3D component (``kind`` of :data:`COMPONENTS`) of ``points`` (N, 3) in mm: NaN
    rows are sent as NaN (QTM's missing labeled marker)."""
    rows = np.zeros(len(points), dtype=POINT_DTYPES[kind])
    rows["p"] = points
    if "id" in rows.dtype.names:
        rows["id"] = -1 if ids is None else ids
    if "r" in rows.dtype.names:
        rows["r"] = 0.0 if residuals is None else residuals
    body = COMPONENT_3D.pack(len(points), 0, 0) + rows.tobytes()
    return HEADER.pack(HEADER.size + len(body), kind) + body


def data_packet(timestamp_us: int, frame_number: int, components: list[bytes]) -> bytes:
    body = DATA_HEADER.pack(timestamp_us, frame_number, len(components)) + b"".join(components)
    return packet(DATA, body)


def decode_unlabeled(data: bytes, position: int, kind: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) float64 and ids (N,) int64 of a 3DNoLabels(Res) component whose
    body starts at ``position`` of a data packet's body (``qtm_rt.QRTPacket.components``
    gives it); rows that are not finite are left out."""
    count = COMPONENT_3D.unpack_from(data, position)[0]
    dtype = POINT_DTYPES[kind]
    start = position + COMPONENT_3D.size
    if start + count * dtype.itemsize > len(data):
        raise MocapkitError(f"a 3D component announces {count} points but its packet is shorter")
    rows = np.frombuffer(data, dtype=dtype, count=count, offset=start)
    pts = rows["p"].astype(np.float64)
    ids = rows["id"].astype(np.int64)
    keep = np.isfinite(pts).all(axis=1)
    if not keep.all():
        pts, ids = pts[keep], ids[keep]
    return pts, ids


def parameters_xml(parts: list[str], rate: float, labels: list[str], frames: int) -> str:
    """The ``getparameters`` answer for ``parts`` (``general``, ``3d``; ``all`` is
    both), as QTM writes it: General carries the frequency, The_3D the labels."""
    want = {p.lower() for p in parts} or {"all"}
    out = [f"<QTM_Parameters_Ver_{PROTOCOL_VERSION}>"]
    if want & {"all", "general"}:
        out += [
            "<General>",
            f"<Frequency>{_number(rate)}</Frequency>",
            f"<Capture_Time>{frames / rate:.3f}</Capture_Time>",
            "<Start_On_External_Trigger>False</Start_On_External_Trigger>",
            "</General>",
        ]
    if want & {"all", "3d"}:
        out += [
            "<The_3D>",
            "<AxisUpwards>+Z</AxisUpwards>",
            "<CalibrationTime>mocapkit replay</CalibrationTime>",
            f"<Labels>{len(labels)}</Labels>",
        ]
        for name in labels:
            out += [
                f"<Label><Name>{escape(name)}</Name><RGBColor>16711680</RGBColor>"
                "<Trajectory_Type>Measured</Trajectory_Type></Label>"
            ]
        out += ["</The_3D>"]
    out.append(f"</QTM_Parameters_Ver_{PROTOCOL_VERSION}>")
    return "".join(out)


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def parse_parameters(xml: str | bytes) -> tuple[float | None, list[str]]:
    """Frequency (General) and trajectory labels (The_3D) of a ``getparameters``
    answer."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise MocapkitError(f"the 3D parameters are not XML ({exc})") from None
    freq = root.findtext("General/Frequency")
    try:
        rate = float(freq) if freq is not None else None
    except ValueError:
        raise MocapkitError(f"the frame rate {freq!r} of the parameters is not a number") from None
    labels = [e.findtext("Name") or "" for e in root.findall("The_3D/Label")]
    return rate, labels
