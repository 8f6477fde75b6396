"""``mocapkit replay --protocol natnet``: a small NatNet server (UDP) serving a recorded
capture's points as Motive streams its point cloud."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time

from mocapkit.errors import MocapkitError
from mocapkit.live import _natproto as nn
from mocapkit.live._replay import ReplayServer


class NatNetReplayServer:
    """Serve a recorded capture over NatNet (bitstream 3.1), in metres.

    A client's ``NAT_CONNECT`` is answered with the server info; its stream starts at its
    first ``NAT_KEEPALIVE`` (``mocapkit live`` sends one when it starts reading) and
    goes to the address that connected, or to the multicast group. Each frame of data
    holds the frame's points as the unlabeled point cloud (marker id: the trial's
    trajectory + 1) and as the legacy other markers. At the end comes ``NAT_DISCONNECT``
    (a NatNet server has no end-of-data message; ``live`` takes it as the end), or with
    ``loop`` the capture over again. Requests answered: ``FrameRate`` (``<f``),
    ``Bitstream,3.x``, model definitions (none), keep-alives, disconnects.

    Parameters
    ----------
    data : Trial or PointCloudSequence
    rate : float, optional
        Frames per second (default: the capture's).
    host, port : str, int
        The command socket (port 0: any free port; see :attr:`port`).
    loop : bool
    multicast : str, optional
        Send frames to this group on ``data_port`` instead of to each client.
    data_port : int
    """

    def __init__(
        self,
        data,
        *,
        rate: float | None = None,
        host: str = "127.0.0.1",
        port: int = nn.DEFAULT_PORT,
        loop: bool = False,
        multicast: str | None = None,
        data_port: int = nn.DEFAULT_DATA_PORT,
    ):
        frames = ReplayServer(data, rate=rate, host=host, port=0)  # (the data only)
        self.rate, self.labels = frames.rate, frames.labels
        self.seq = frames.seq  # mm, as QTM's replay
        self._points_m = frames.seq.points / 1000.0
        self._ids = frames._ids
        most = int(self.seq.counts.max(initial=0))
        if 200 + 38 * most > nn.MAX_PAYLOAD:
            raise MocapkitError(
                f"frames of {most} points do not fit a NatNet datagram "
                f"({(nn.MAX_PAYLOAD - 200) // 38} at most)"
            )
        self.host, self.port, self.loop = host, int(port), bool(loop)
        self.multicast, self.data_port = multicast, int(data_port)
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._streams: dict = {}  # address -> its stop event (None: connected, waiting)
        self.clients = 0

    @property
    def n_frames(self) -> int:
        return self.seq.n_frames

    def start(self) -> NatNetReplayServer:
        """Listen and serve from background threads."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise MocapkitError(
                f"cannot listen on {self.host}:{self.port} ({exc.strerror or exc})"
            ) from None
        if self.multicast:
            sock.setsockopt(
                socket.IPPROTO_IP,
                socket.IP_MULTICAST_IF,
                socket.inet_aton(socket.gethostbyname(self.host)),
            )
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        sock.settimeout(0.05)
        self._sock, self.port = sock, sock.getsockname()[1]
        self._thread = threading.Thread(
            target=self._serve, name="mocapkit-natnet-replay", daemon=True
        )
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving (no message to the clients: they hear nothing more)."""
        self._stop.set()
        for stop in self._streams.values():
            if stop is not None:
                stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._sock is not None:
            self._sock.close()
        self._thread = self._sock = None

    def __enter__(self) -> NatNetReplayServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- commands -----------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(1 << 16)
            except TimeoutError:
                continue
            except OSError:  # a client's port closed (ICMP), or the socket closed
                continue
            if len(data) >= 4:
                kind, size = nn.HEADER.unpack_from(data)
                self._command(kind, data[4 : 4 + size], addr)

    def _command(self, kind: int, payload: bytes, addr) -> None:
        if kind == nn.NAT_CONNECT:
            self.clients += 1
            self._end(addr)
            self._streams[addr] = None
            self._send(nn.server_info("mocapkit replay", self.data_port, self.multicast), addr)
        elif kind == nn.NAT_KEEPALIVE:
            if addr in self._streams and self._streams[addr] is None:
                self._begin(addr)
        elif kind == nn.NAT_DISCONNECT:
            self._end(addr)
            self._streams.pop(addr, None)
        elif kind == nn.NAT_REQUEST_MODELDEF:
            self._send(nn.message(nn.NAT_MODELDEF, struct.pack("<i", 0)), addr)
        elif kind == nn.NAT_REQUEST:
            self._send(self._answer(payload.split(b"\0", 1)[0].decode(errors="replace")), addr)
        else:
            self._send(nn.message(nn.NAT_UNRECOGNIZED_REQUEST), addr)

    def _answer(self, text: str) -> bytes:
        verb, _, arg = text.partition(",")
        if verb.lower() == "framerate":
            return nn.message(nn.NAT_RESPONSE, struct.pack("<f", self.rate))
        if verb.lower() == "bitstream" and arg.strip().startswith("3."):
            return nn.message(nn.NAT_RESPONSE, b"OK\0")
        return nn.message(nn.NAT_UNRECOGNIZED_REQUEST)

    def _send(self, msg: bytes, addr) -> None:
        with contextlib.suppress(OSError):
            self._sock.sendto(msg, addr)

    # -- streaming ----------------------------------------------------------------------
    def _begin(self, addr) -> None:
        stop = threading.Event()
        self._streams[addr] = stop
        to = (self.multicast, self.data_port) if self.multicast else addr
        threading.Thread(
            target=self._stream, args=(to, stop), daemon=True, name="mocapkit-natnet-stream"
        ).start()

    def _end(self, addr) -> None:
        stop = self._streams.get(addr)
        if stop is not None:
            stop.set()

    def _stream(self, to, stop: threading.Event) -> None:
        """Send the frames at the rate, then ``NAT_DISCONNECT``."""
        period, n, t0 = 1.0 / self.rate, 0, time.perf_counter()
        off = self.seq.offsets
        while not stop.is_set():
            for f in range(self.n_frames):
                delay = t0 + n * period - time.perf_counter()
                if delay > 0 and stop.wait(delay):
                    return
                rows = slice(off[f], off[f + 1])
                self._send(
                    nn.message(
                        nn.NAT_FRAMEOFDATA,
                        nn.frame_payload(
                            self.seq.first_frame + n,
                            self._points_m[rows],
                            self._ids[rows],
                            n * period,
                        ),
                    ),
                    to,
                )
                n += 1
            if not self.loop or self.n_frames == 0:
                break
        if not stop.is_set():
            self._send(nn.message(nn.NAT_DISCONNECT), to)
