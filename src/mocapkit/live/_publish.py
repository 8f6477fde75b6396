"""``--publish ws://HOST:PORT``: every labeled frame as one JSON message to each
websocket client (``websockets`` package, its asyncio server in a background thread)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from urllib.parse import urlsplit

import numpy as np

from mocapkit.live._queue import LiveError

SLOW_CLIENT = 4 << 20  # bytes waiting for a client beyond which its messages are skipped


def frame_message(
    number: int,
    time_s: float,
    names: list[str],
    points: np.ndarray,
    labels: np.ndarray,
    ids: np.ndarray,
    new: np.ndarray,
    dropped: int = 0,
    interim: bool = False,
) -> str:
    """The JSON text of one labeled frame.

    ``{"frame": N, "time": S, "dropped": D, "markers": [{"name", "position", "id",
    "new"}...], "unlabeled": [{"position", "id"}...]}``: positions in the source's units
    (rounded to 1e-4), ``new`` true where a marker is labeled and was not in the frame
    before, ``dropped`` the frames dropped so far. An interim frame (labeled by its
    trajectory ids while the labeler was busy, see :class:`~mocapkit.live.Interim`)
    also has ``"interim": true``.
    """
    pos = np.round(points, 4).tolist()
    idl = ids.tolist()
    lab = labels.tolist()
    markers, free = [], []
    for k, s in enumerate(lab):
        if s >= 0:
            markers.append(
                {"name": names[s], "position": pos[k], "id": idl[k], "new": bool(new[s])}
            )
        else:
            free.append({"position": pos[k], "id": idl[k]})
    msg = {
        "frame": int(number),
        "time": float(time_s),
        "dropped": int(dropped),
        "markers": markers,
        "unlabeled": free,
    }
    if interim:
        msg["interim"] = True
    return json.dumps(msg, allow_nan=False, separators=(",", ":"))


class Publisher:
    """A websocket server that sends each message to every connected client.

    Parameters
    ----------
    url : str
        ``ws://HOST:PORT`` to listen on (port 0: any free port; see :attr:`port`).

    Attributes
    ----------
    sent : int
        Messages published.
    skipped : int
        Messages not sent to a client too slow to take them (more than 4 MiB waiting).
    """

    def __init__(self, url: str):
        parts = urlsplit(url)
        if parts.scheme.lower() != "ws" or not parts.hostname:
            raise LiveError(f"--publish takes ws://HOST:PORT, got {url!r}")
        try:
            port = parts.port
        except ValueError:
            raise LiveError(f"bad port in {url!r}") from None
        if port is None:
            raise LiveError(f"no port in {url!r} (ws://HOST:PORT)")
        self.host, self.port = parts.hostname, port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server = None
        self._clients: set = set()
        self.sent = 0
        self.skipped = 0
        self._count = threading.Lock()  # (frames are published from several threads)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> Publisher:
        """Listen from a background thread; returns once listening."""
        ready = threading.Event()
        failed: list[BaseException] = []
        loop = asyncio.new_event_loop()

        def run() -> None:
            try:
                loop.run_until_complete(self._open())
            except BaseException as exc:  # given to start()'s caller
                failed.append(exc)
                ready.set()
                return
            ready.set()
            loop.run_forever()

        self._loop = loop
        self._thread = threading.Thread(target=run, name="mocapkit-publish", daemon=True)
        self._thread.start()
        ready.wait()
        if failed:
            self._thread.join()
            loop.close()
            self._loop = None
            exc = failed[0]
            raise LiveError(
                f"cannot publish on {self.url} ({getattr(exc, 'strerror', None) or exc})"
            ) from None
        return self

    async def _open(self) -> None:
        from websockets.asyncio.server import serve

        self._server = await serve(self._handler, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1] if self.port == 0 else self.port

    async def _handler(self, connection) -> None:
        self._clients.add(connection)
        try:
            await connection.wait_closed()
        finally:
            self._clients.discard(connection)

    @property
    def clients(self) -> int:
        """Clients connected now."""
        return len(self._clients)

    def wait_for_clients(self, n: int = 1, timeout: float = 10.0) -> bool:
        """Wait until ``n`` clients are connected (False if not within ``timeout``)."""
        end = time.monotonic() + timeout
        while len(self._clients) < n:
            if time.monotonic() > end:
                return False
            time.sleep(0.005)
        return True

    def publish(self, message: str) -> None:
        """Send ``message`` to every client (from any thread; returns at once)."""
        if self._loop is None:
            return
        with self._count:
            self.sent += 1
        self._loop.call_soon_threadsafe(self._send, message)

    def _send(self, message: str) -> None:
        from websockets.asyncio.server import broadcast

        ready = []
        for c in self._clients:
            transport = getattr(c, "transport", None)
            if transport is not None and transport.get_write_buffer_size() > SLOW_CLIENT:
                self.skipped += 1
            else:
                ready.append(c)
        broadcast(ready, message)

    def close(self, timeout: float = 5.0) -> None:
        """Send what is waiting, close the connections and stop."""
        loop = self._loop
        if loop is None:
            return
        future = asyncio.run_coroutine_threadsafe(self._shutdown(), loop)
        with contextlib.suppress(Exception):
            future.result(timeout=timeout)
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=timeout)
        if not loop.is_running():
            loop.close()
        self._loop = None

    async def _shutdown(self) -> None:
        self._server.close(close_connections=True)
        await self._server.wait_closed()

    def __enter__(self) -> Publisher:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
