"""``qtm://``: frames from Qualisys Track Manager's real-time server, through the official
``qtm-rt`` client (asyncio, run in a background thread)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time

from mocapkit.live import _rtproto as rt
from mocapkit.live._queue import Frame, FrameQueue, LiveError
from mocapkit.live._source import Source, SourceInfo

# events after which no more frames come: the file played in RT ended, the measurement
# was closed, QTM is quitting (a capture stopping leaves the live preview running)
_END_EVENTS = ("EventRTfromFileStopped", "EventConnectionClosed", "EventQTMShuttingDown")


class _LastError(logging.Handler):
    """Keeps the last error qtm-rt logs (it logs why a connection failed, and returns
    None)."""

    def __init__(self):
        super().__init__(logging.ERROR)
        self.message: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        self.message = record.getMessage()


class QtmSource(Source):
    """Unlabeled 3D points streamed by QTM (or ``mocapkit replay``).

    Parameters
    ----------
    host : str
    port : int, optional
        QTM's little-endian port (default 22223).
    component : {"3dnolabels", "3dnolabelsres"}
        The component streamed: unidentified points with QTM's trajectory ids.
    timeout : float
        Seconds to wait for the connection and each answer.
    """

    def __init__(
        self,
        host: str,
        port: int | None = None,
        *,
        component: str = "3dnolabels",
        timeout: float = 5.0,
    ):
        component = component.lower()
        if component not in rt.UNLABELED_COMPONENTS:
            raise LiveError(
                f"unknown component {component!r}: live labeling streams "
                f"{' or '.join(rt.UNLABELED_COMPONENTS)}"
            )
        self.host, self.port = host, int(port or rt.DEFAULT_PORT)
        self.component, self._kind = component, rt.COMPONENTS[component]
        self.timeout = float(timeout)
        self.url = f"qtm://{host}:{self.port}"
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._conn = None
        self._sink: FrameQueue | None = None
        self._stopping = False
        self._component_enum = None

    # -- connecting ---------------------------------------------------------------------
    def open(self) -> SourceInfo:
        import qtm_rt  # noqa: F401  (a clear error below if it is missing)
        from qtm_rt.packet import QRTComponentType

        self._component_enum = QRTComponentType(self._kind)
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="mocapkit-qtm", daemon=True
        )
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(self._connect(), self._loop)
        try:
            return future.result()
        except BaseException:
            self.stop()
            raise

    async def _connect(self) -> SourceInfo:
        import qtm_rt

        log = logging.getLogger("qtm_rt")
        why = _LastError()
        log.addHandler(why)
        try:
            self._conn = await asyncio.wait_for(
                qtm_rt.connect(
                    self.host,
                    self.port,
                    on_event=self._on_event,
                    on_disconnect=self._on_disconnect,
                    timeout=self.timeout,
                ),
                self.timeout,
            )
        except TimeoutError:
            raise LiveError(
                f"cannot connect to {self.url}: no answer within {self.timeout:g} s"
            ) from None
        finally:
            log.removeHandler(why)
        if self._conn is None:
            raise LiveError(f"cannot connect to {self.url}: {_connect_reason(why.message)}")
        try:
            xml = await self._conn.get_parameters(["general", "3d"])
        except TimeoutError:
            raise LiveError(
                f"{self.url} did not send its parameters within {self.timeout:g} s"
            ) from None
        except qtm_rt.QRTCommandException as exc:
            raise LiveError(f"{self.url} refused its parameters: {_text(exc.value)}") from None
        try:
            rate, labels = rt.parse_parameters(xml)
        except LiveError:
            raise
        except Exception as exc:  # MocapkitError from the XML
            raise LiveError(f"{self.url}: {exc}") from None
        if rate is None or not rate > 0:
            raise LiveError(f"{self.url} gives no frame rate in its parameters")
        return SourceInfo(rate, "mm", labels, self.url)

    # -- streaming ----------------------------------------------------------------------
    def start(self, sink: FrameQueue) -> None:
        if self._conn is None:
            raise LiveError(f"{self.url} is not connected")
        self._sink = sink
        asyncio.run_coroutine_threadsafe(self._stream(), self._loop)

    async def _stream(self) -> None:
        import qtm_rt

        try:
            await self._conn.stream_frames(
                frames="allframes", components=[self.component], on_packet=self._on_packet
            )
        except TimeoutError:
            # QTM answers streamframes with its first frame; none yet is no error (no
            # measurement running: frames come when one starts)
            pass
        except qtm_rt.QRTCommandException as exc:
            self._sink.close(
                "error", f"{self.url} refused to stream {self.component}: {_text(exc.value)}"
            )
        except Exception as exc:  # the connection went away while asking
            self._sink.close("error", f"{self.url}: {exc}")

    def _on_packet(self, packet) -> None:
        received = time.perf_counter()
        sink = self._sink
        try:
            position = packet.components.get(self._component_enum)
            if position is None:
                sink.close(
                    "error", f"{self.url} sent a frame without the {self.component} component"
                )
                return
            pts, ids = rt.decode_unlabeled(packet.data, position, self._kind)
            sink.put(Frame(int(packet.framenumber), packet.timestamp / 1e6, pts, ids, received))
        except Exception as exc:  # a malformed packet: never raise into qtm-rt's parser
            sink.close("error", f"{self.url} sent a frame that cannot be read ({exc})")

    def _on_event(self, event) -> None:
        if self._sink is not None and getattr(event, "name", "") in _END_EVENTS:
            self._sink.close("end_of_stream")

    def _on_disconnect(self, exc) -> None:
        if self._sink is None or self._stopping:
            return
        n = self._sink.received
        why = f" ({exc})" if exc else ""
        self._sink.close(
            "lost",
            f"lost the connection to {self.url} after {n} frame{'s' if n != 1 else ''}{why}",
        )

    # -- stopping -----------------------------------------------------------------------
    def stop(self) -> None:
        if self._loop is None:
            return
        self._stopping = True
        if self._conn is not None and self._loop.is_running():
            future = asyncio.run_coroutine_threadsafe(self._close(), self._loop)
            with contextlib.suppress(Exception):
                future.result(timeout=self.timeout)
        self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=5)
        if not self._loop.is_running():
            self._loop.close()
        self._loop, self._thread, self._conn = None, None, None

    async def _close(self) -> None:
        conn = self._conn
        if conn.has_transport():
            with contextlib.suppress(Exception):
                await conn.stream_frames_stop()
            conn.disconnect()


def _text(value) -> str:
    return value.decode(errors="replace") if isinstance(value, bytes) else str(value)


def _connect_reason(logged: str | None) -> str:
    if not logged:
        return "no answer"
    if "refused" in logged.lower() or "Connect call failed" in logged:
        return "connection refused (is QTM running, with real-time output on?)"
    return _text(logged)
