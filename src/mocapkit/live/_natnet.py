"""``natnet://``: frames from OptiTrack Motive's NatNet stream (or ``mocapkit replay
--protocol natnet``): the point cloud of each frame of data, over UDP."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time

from mocapkit.errors import MocapkitError
from mocapkit.live import _natproto as nn
from mocapkit.live._queue import Frame, FrameQueue, LiveError
from mocapkit.live._source import Source, SourceInfo

KEEPALIVE = 1.0  # seconds between keep-alive messages to the server


class NatNetSource(Source):
    """Measured markers streamed by a NatNet server, in metres.

    Parameters
    ----------
    host : str
    port : int, optional
        The server's command port (default 1510). Frames come to the connecting socket
        (unicast) or to the multicast group and data port the server names.
    rate : float, optional
        Frames per second (default: the server's answer to ``FrameRate``).
    timeout : float
        Seconds to wait for each answer, and the silence after frames that counts as a
        lost connection.
    """

    def __init__(
        self,
        host: str,
        port: int | None = None,
        *,
        rate: float | None = None,
        timeout: float = 5.0,
    ):
        self.host, self.port = host, int(port or nn.DEFAULT_PORT)
        self.rate, self.timeout = rate, float(timeout)
        self.url = f"natnet://{host}:{self.port}"
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.server: dict = {}

    # -- connecting ---------------------------------------------------------------------
    def open(self) -> SourceInfo:
        try:
            self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._cmd.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            self._cmd.connect((self.host, self.port))
            self.server = nn.parse_server_info(
                self._ask(nn.connect_message(), nn.NAT_SERVERINFO, "connect")
            )
            self._bitstream()
            if self.server["multicast"]:
                self._data = _multicast_socket(
                    self.server["multicast"],
                    self.server["data_port"] or nn.DEFAULT_DATA_PORT,
                    self._cmd.getsockname()[0],
                )
            rate = self.rate or self._frame_rate()
        except OSError as exc:
            self.stop()
            raise LiveError(f"cannot connect to {self.url}: {_why(exc)}") from None
        except BaseException:
            self.stop()
            raise
        self.rate = rate
        name = self.server["name"] or "NatNet server"
        return SourceInfo(rate, "m", [], f"{self.url} ({name})")

    def _ask(self, msg: bytes, answer: int, what: str) -> bytes:
        """Send ``msg`` on the command socket and return the payload of the answer of
        kind ``answer`` (frames arriving meanwhile are skipped)."""
        self._cmd.send(msg)
        end = time.monotonic() + self.timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise LiveError(
                    f"{self.url} did not answer {what} within "
                    f"{self.timeout:g} s (is Motive streaming there?)"
                )
            self._cmd.settimeout(left)
            try:
                data = self._cmd.recv(1 << 16)
            except TimeoutError:
                continue
            kind, size = nn.HEADER.unpack_from(data) if len(data) >= 4 else (-1, 0)
            if kind == answer:
                return data[4 : 4 + size]
            if kind == nn.NAT_UNRECOGNIZED_REQUEST:
                raise LiveError(f"{self.url} does not know the request {what!r}")

    def _bitstream(self) -> None:
        """Ask for bitstream 3.1 from a server that streams another."""
        if nn.readable(self.server["natnet"]):
            return
        self._ask(nn.request("Bitstream,3.1"), nn.NAT_RESPONSE, "Bitstream,3.1")

    def _frame_rate(self) -> float:
        payload = self._ask(nn.request("FrameRate"), nn.NAT_RESPONSE, "FrameRate")
        rate = struct.unpack_from("<f", payload)[0] if len(payload) >= 4 else 0.0
        if not rate > 0:
            raise LiveError(f"{self.url} gives no frame rate: give one (natnet://HOST?rate=HZ)")
        return float(rate)

    # -- streaming ----------------------------------------------------------------------
    def start(self, sink: FrameQueue) -> None:
        if self._cmd is None:
            raise LiveError(f"{self.url} is not connected")
        self._thread = threading.Thread(
            target=self._run, args=(sink,), name="mocapkit-natnet", daemon=True
        )
        self._thread.start()

    def _run(self, sink: FrameQueue) -> None:
        sock = self._data or self._cmd
        sock.settimeout(min(KEEPALIVE, self.timeout))
        last = time.monotonic()  # last frame (or the start)
        alive = -KEEPALIVE  # (the first goes at once: replay starts streaming then)
        while not self._stop.is_set():
            now = time.monotonic()
            if now - alive >= KEEPALIVE:
                self._send(nn.message(nn.NAT_KEEPALIVE))
                alive = now
            if sink.received and now - last > self.timeout:
                sink.close(
                    "lost",
                    f"no frame from {self.url} for {self.timeout:g} s "
                    f"after {sink.received} frames",
                )
                return
            try:
                data = sock.recv(1 << 16)
            except TimeoutError:
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    sink.close(
                        "lost",
                        f"lost the connection to {self.url} after "
                        f"{sink.received} frames ({_why(exc)})",
                    )
                return
            received = time.perf_counter()
            if self._message(data, received, sink):
                return
            last = time.monotonic()

    def _message(self, data: bytes, received: float, sink: FrameQueue) -> bool:
        """Handle one datagram; whether the stream ended."""
        if len(data) < 4:
            return False
        kind, size = nn.HEADER.unpack_from(data)
        if kind == nn.NAT_DISCONNECT:  # the server is going (replay: end of data)
            sink.close("end_of_stream")
            return True
        if kind != nn.NAT_FRAMEOFDATA:
            return False
        try:
            number, stamp, pts, ids = nn.decode_frame(data[4 : 4 + size])
        except MocapkitError as exc:
            sink.close("error", f"{self.url} sent a frame that cannot be read ({exc})")
            return True
        sink.put(Frame(number, stamp, pts, ids, received))
        return False

    def _send(self, msg: bytes) -> None:
        with contextlib.suppress(OSError):
            self._cmd.send(msg)

    # -- stopping -----------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        if self._cmd is not None:
            self._send(nn.message(nn.NAT_DISCONNECT))
            self._cmd.close()
        if self._data is not None:
            self._data.close()
        self._cmd = self._data = None


def _multicast_socket(group: str, port: int, interface: str) -> socket.socket:
    """A socket on ``port`` that has joined multicast ``group`` on the interface of local
    address ``interface`` (the one facing the server)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("", port))
    sock.setsockopt(
        socket.IPPROTO_IP,
        socket.IP_ADD_MEMBERSHIP,
        socket.inet_aton(group) + socket.inet_aton(interface),
    )
    return sock


def _why(exc: OSError) -> str:
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused (is Motive streaming, NatNet on?)"
    return exc.strerror or str(exc)
