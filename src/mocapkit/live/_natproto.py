"""The parts of OptiTrack's NatNet protocol (Motive's streaming, UDP, little endian) that
mocapkit speaks, after the public packet format of the NatNet SDK.

Every message is ``<HH`` (message id, payload bytes) then its payload. A client sends
``NAT_CONNECT`` to the server's command port (1510) and gets ``NAT_SERVERINFO``: the
server's name and versions, its data port, and whether frames go to a multicast group
(else to the address that connected). ``NAT_REQUEST`` carries a NUL-terminated command
(``FrameRate``, ``Bitstream,3.1``...), answered by ``NAT_RESPONSE``.

A ``NAT_FRAMEOFDATA`` payload (bitstream 3.0 to 4.0) is: frame number ``<i``; marker sets
(``<i`` count; each a NUL-terminated name, ``<i`` count, ``<3f`` points); the legacy
unlabeled "other" markers (``<i`` count, ``<3f`` each); rigid bodies (``<i`` count; each
``<i`` id, ``<3f`` position, ``<4f`` orientation, ``<f`` mean error, ``<h`` params);
skeletons (``<i`` count; each ``<i`` id, then rigid bodies as above); labeled markers
(``<i`` count; each ``<i`` id (model id << 16 | marker id; model 0: the unlabeled point
cloud), ``<3f`` position, ``<f`` size, ``<h`` params (0x01 occluded, 0x10 unlabeled),
``<f`` residual); force plates and devices (``<i`` count; each ``<i`` id, ``<i``
channels; each ``<i`` samples, ``<f`` each); ``<II`` timecode, ``<d`` time stamp in
seconds, ``<QQQ`` camera mid-exposure, data received and transmit times, ``<h`` params,
``<i`` 0. Positions are in metres.
"""

from __future__ import annotations

import struct

import numpy as np

from mocapkit.errors import MocapkitError

DEFAULT_PORT = 1510  # command port
DEFAULT_DATA_PORT = 1511
VERSION = (3, 1, 0, 0)  # the bitstream mocapkit reads and replay sends

# message ids
NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_FRAMEOFDATA = 4, 5, 6, 7
NAT_MESSAGESTRING, NAT_DISCONNECT, NAT_KEEPALIVE = 8, 9, 10
NAT_UNRECOGNIZED_REQUEST = 100

OCCLUDED = 0x01  # labeled-marker params: the position is predicted, not measured
UNLABELED = 0x10

HEADER = struct.Struct("<HH")
SENDER = struct.Struct("<256s4B4B")  # name, application version, NatNet version
SERVER_INFO = struct.Struct("<256s4B4BQH?4B")  # + clock, data port, multicast, group
MARKER = np.dtype(
    [("id", "<i4"), ("xyz", "<f4", 3), ("size", "<f4"), ("params", "<i2"), ("residual", "<f4")]
)  # one labeled marker, 26 bytes
RIGID_BODY = 38  # bytes of one rigid body: id, position, orientation, error, params
MAX_PAYLOAD = 65503  # a UDP datagram's payload less the header


def message(kind: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise MocapkitError(
            f"a NatNet message holds {MAX_PAYLOAD} bytes at most, got {len(payload)}"
        )
    return HEADER.pack(kind, len(payload)) + payload


def request(text: str) -> bytes:
    """A ``NAT_REQUEST`` with a command string."""
    return message(NAT_REQUEST, text.encode() + b"\0")


def connect_message(name: str = "mocapkit") -> bytes:
    """``NAT_CONNECT`` with the client's name and NatNet version, as SDK clients send."""
    return message(NAT_CONNECT, SENDER.pack(name.encode()[:255], 0, 0, 0, 0, *VERSION))


def server_info(name: str, data_port: int, multicast: str | None = None) -> bytes:
    """``NAT_SERVERINFO`` of a server speaking :data:`VERSION`."""
    group = [int(b) for b in multicast.split(".")] if multicast else [0, 0, 0, 0]
    return message(
        NAT_SERVERINFO,
        SERVER_INFO.pack(
            name.encode()[:255],
            *VERSION,
            *VERSION,
            10**9,
            data_port,
            multicast is not None,
            *group,
        ),
    )


def parse_server_info(payload: bytes) -> dict:
    """The fields of a ``NAT_SERVERINFO`` payload (older servers send no connection
    part: no data port, no multicast)."""
    if len(payload) < SENDER.size:
        raise MocapkitError(
            f"a NatNet server info of {len(payload)} bytes (expected {SERVER_INFO.size})"
        )
    if len(payload) < SERVER_INFO.size:
        name, *rest = SENDER.unpack_from(payload)
        return {
            "name": _cstr(name),
            "version": tuple(rest[:4]),
            "natnet": tuple(rest[4:]),
            "data_port": None,
            "multicast": None,
        }
    name, *rest = SERVER_INFO.unpack_from(payload)
    group = ".".join(str(b) for b in rest[11:15])
    return {
        "name": _cstr(name),
        "version": tuple(rest[:4]),
        "natnet": tuple(rest[4:8]),
        "data_port": rest[9],
        "multicast": group if rest[10] else None,
    }


def readable(natnet: tuple) -> bool:
    """Whether frames of this NatNet version are read as they come (3.0 to 4.0)."""
    return natnet[0] == 3 or tuple(natnet[:2]) == (4, 0)


def frame_payload(number: int, points: np.ndarray, ids: np.ndarray, timestamp: float) -> bytes:
    """A ``NAT_FRAMEOFDATA`` payload (bitstream 3.1) of unlabeled points (metres): no
    marker set, the points as the legacy other markers and as the labeled-marker
    list's unlabeled point cloud (model 0, marker id ``ids + 1``)."""
    n = len(points)
    xyz = np.ascontiguousarray(points, dtype="<f4")
    markers = np.zeros(n, dtype=MARKER)
    markers["id"] = ids + 1
    markers["xyz"] = xyz
    markers["size"] = 0.014
    markers["params"] = UNLABELED
    plates_devices = struct.pack("<ii", 0, 0)
    stamp = round(timestamp * 1e9)
    tail = struct.pack("<IIdQQQhi", 0, 0, timestamp, stamp, stamp, stamp, 0, 0)
    return b"".join(
        [
            struct.pack("<iii", number, 0, n),
            xyz.tobytes(),
            struct.pack("<ii", 0, 0),
            struct.pack("<i", n),
            markers.tobytes(),
            plates_devices,
            tail,
        ]
    )


class _Reader:
    """Sequential reads from a payload, with a clear error when it is short."""

    def __init__(self, data: bytes):
        self.data, self.at = memoryview(data), 0

    def take(self, n: int) -> memoryview:
        if n < 0 or self.at + n > len(self.data):
            raise MocapkitError(f"a NatNet frame cut short at byte {self.at}")
        out = self.data[self.at : self.at + n]
        self.at += n
        return out

    def count(self, limit: int = 1 << 20) -> int:
        (n,) = struct.unpack("<i", self.take(4))
        if not 0 <= n <= limit:
            raise MocapkitError(f"a NatNet frame with a count of {n} at byte {self.at - 4}")
        return n

    def cstr(self) -> str:
        end = bytes(self.data[self.at :]).find(b"\0")
        if end < 0:
            raise MocapkitError("a NatNet name without its NUL")
        return _cstr(bytes(self.take(end + 1)))


def decode_frame(payload: bytes) -> tuple[int, float, np.ndarray, np.ndarray]:
    """Frame number, time stamp (s), measured points (N, 3) in metres and their ids of a
    ``NAT_FRAMEOFDATA`` payload (bitstream 3.0 to 4.0).

    The points are the labeled-marker list's markers that are not occluded (the whole
    point cloud: unlabeled and asset markers alike, each with its id); a frame with
    none there gives the legacy other markers (ids -1).
    """
    r = _Reader(payload)
    (number,) = struct.unpack("<i", r.take(4))
    for _ in range(r.count()):  # marker sets
        r.cstr()
        r.take(12 * r.count())
    other = np.frombuffer(r.take(12 * r.count()), dtype="<f4").reshape(-1, 3)
    r.take(RIGID_BODY * r.count())
    for _ in range(r.count()):  # skeletons
        r.take(4)
        r.take(RIGID_BODY * r.count())
    markers = np.frombuffer(r.take(MARKER.itemsize * r.count()), dtype=MARKER)
    for _ in range(2):  # force plates, devices
        for _ in range(r.count()):
            r.take(4)
            for _ in range(r.count()):
                r.take(4 * r.count())
    r.take(8)  # timecode
    (stamp,) = struct.unpack("<d", r.take(8))
    seen = markers[(markers["params"] & OCCLUDED) == 0]
    if len(seen) or not len(other):
        pts, ids = seen["xyz"].astype(np.float64), seen["id"].astype(np.int64)
    else:
        pts, ids = other.astype(np.float64), np.full(len(other), -1, dtype=np.int64)
    keep = np.isfinite(pts).all(axis=1)
    return number, stamp, pts[keep], ids[keep]


def _cstr(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode(errors="replace")
