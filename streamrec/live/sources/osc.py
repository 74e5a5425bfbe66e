"""Frames from OSC over UDP, in the ``flat``, ``markers`` or ``qtm`` layout.

The source owns its datagram endpoint (``loop.create_datagram_endpoint`` with its own
protocol) and uses python-osc only to parse (see :mod:`streamrec.live.codecs.osc`): python-osc's
asyncio server dispatches synchronously, waits for future timetags and drops malformed
packets without a word. Here the callback decodes the datagram, counts what it cannot use
and puts the frame on the bounded queue without ever blocking.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import math
import socket
import time
from collections.abc import Sequence

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame
from streamrec.limits import (
    BACK_GAP_S,
    MAX_BUNDLE_DEPTH,
    MAX_BUNDLE_ELEMENTS,
    MAX_GAP_S,
    MAX_PAYLOAD_BYTES,
)
from streamrec.live.codecs.osc import (
    LAYOUTS,
    Codec,
    DecodedFrame,
    NotAFrame,
    OscDecodeError,
    encode_message,
    make_codec,
)
from streamrec.live.sources.base import QueueSource

__all__ = ["OscSource"]

log = logging.getLogger(__name__)

#: Socket receive buffer asked for (the kernel caps it at net.core.rmem_max): bursts of
#: frames wait there while the event loop is busy instead of being dropped by the kernel.
RECEIVE_BUFFER = 4 << 20


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it resolves to some interface
        return False


def warn_if_exposed(name: str, host: str, port: int) -> None:
    """Warn that a socket on ``host`` takes frames from beyond this machine."""
    if not is_loopback(host):
        log.warning(
            "%s: listening beyond this machine: any host that reaches %s:%d can send "
            "frames (and create sessions); bind 127.0.0.1 unless the sender is elsewhere "
            "on a network you trust (docs/LIVE.md)",
            name,
            host,
            port,
        )


#: Datagrams read after one the event loop delivered, at most, while the pipeline is
#: behind (then other tasks run; :meth:`~streamrec.live.sources.base.QueueSource._read_budget`).
DRAIN_DATAGRAMS = 256
RECV_BYTES = 65536  # (the largest UDP payload, and a byte more)
#: Seconds at most a closing source reads what its socket holds.
CLOSE_DRAIN_S = 0.5


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, source: OscSource) -> None:
        self._source = source

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        budget = self._source._read_budget(DRAIN_DATAGRAMS)  # (before this one is queued)
        self._source._datagram(data, addr)
        self._source._drain(budget)

    def error_received(self, exc: Exception) -> None:
        self._source._transport_error(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self._source._fail(exc, "UDP socket failed")


class OscSource(QueueSource):
    """Frames received as OSC over UDP on ``host:port``.

    ``markers`` are the model's markers: every frame's ``positions`` is
    ``(len(markers), 3)`` metres in that order. ``layout`` is ``"flat"``, ``"markers"`` or
    ``"qtm"`` (see :mod:`streamrec.live.codecs.osc`); ``address`` is the frame message's address
    (``flat`` and ``markers``), ``marker_address`` the prefix of the ``markers`` layout's
    per-marker messages. ``port=0`` binds a free port: read it from :attr:`port` once
    started. ``queue_size`` frames wait for the consumer; beyond that frames are dropped
    (counted in ``stats.dropped`` and logged). A session's clock going back more than
    ``max_gap`` seconds is a new take (kept); less is out of order (dropped). Datagrams
    over ``max_payload`` bytes are refused before parsing (``stats.oversize``).

    ``qtm=(HOST, PORT)`` (layout ``qtm``) does QTM's handshake from the listening socket:
    QTM streams over OSC only to a client that sent ``/qtm "Connect" PORT`` (``,si``) and
    ``/qtm "StreamFrames AllFrames 3D"`` to its OSC port (22225 by default). Both are sent
    at start and again after ``qtm_resend`` seconds without a frame; ``/qtm "Disconnect"``
    on close.

    ::

        async with OscSource(markers, port=9000) as source:
            async for frame in source:
                ...
    """

    def __init__(
        self,
        markers: Sequence[str],
        host: str = "127.0.0.1",
        port: int = 9000,
        layout: str = "flat",
        address: str = "/streamrec/frame",
        queue_size: int = 4096,
        *,
        marker_address: str = "/streamrec/marker",
        receive_buffer: int = RECEIVE_BUFFER,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        max_payload: int = MAX_PAYLOAD_BYTES,
        qtm: tuple[str, int] | None = None,
        qtm_resend: float = 2.0,
        max_bundle_depth: int = MAX_BUNDLE_DEPTH,
        max_bundle_elements: int = MAX_BUNDLE_ELEMENTS,
    ) -> None:
        super().__init__(queue_size, logger=log, max_gap=max_gap, back_gap=back_gap)
        self._given: socket.socket | None = None  # (use_socket)
        if qtm is not None and layout != "qtm":
            raise ConfigError("qtm= (the QTM handshake) needs layout='qtm'")
        if qtm is not None and not (isinstance(qtm[1], int) and 0 < qtm[1] < 65536):
            raise ConfigError(f"QTM port must be an integer in 1..65535, got {qtm[1]!r}")
        if not qtm_resend > 0:
            raise ConfigError(f"qtm_resend must be > 0 seconds, got {qtm_resend!r}")
        self.qtm = qtm
        self.qtm_resend = qtm_resend
        self._qtm_task: asyncio.Task[None] | None = None
        self._last_frame = 0.0  # monotonic time of the last frame decoded
        if not isinstance(max_payload, int) or max_payload < 1:
            raise ConfigError(f"max_payload must be a positive integer, got {max_payload!r}")
        self.max_payload = max_payload
        if layout not in LAYOUTS:
            raise ConfigError(f"unknown OSC layout {layout!r}: expected one of {LAYOUTS}")
        if not isinstance(port, int) or not 0 <= port < 65536:
            raise ConfigError(f"port must be an integer in 0..65535, got {port!r}")
        self.markers = tuple(markers)
        self.host = host
        self.layout = layout
        self.address = address
        self.marker_address = marker_address
        self.receive_buffer = receive_buffer
        self._codec: Codec = make_codec(layout, self.markers, address, marker_address)
        for name, value in (("max_bundle_depth", max_bundle_depth),
                            ("max_bundle_elements", max_bundle_elements)):  # fmt: skip
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if hasattr(self._codec, "bundle_limits"):  # (the layouts that take bundles)
            self._codec.bundle_limits = (max_bundle_depth, max_bundle_elements)
        self._requested_port = port
        self._bound_port: int | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None

    @property
    def port(self) -> int:
        """The bound UDP port once started (useful with ``port=0``), else the one asked for."""
        return self._bound_port if self._bound_port is not None else self._requested_port

    @property
    def name(self) -> str:
        return f"OSC {self.layout} source {self.host}:{self.port}"

    def __repr__(self) -> str:
        return (
            f"OscSource({len(self.markers)} markers, host={self.host!r}, port={self.port}, "
            f"layout={self.layout!r}, address={self.address!r}, queue_size={self.queue_size})"
        )

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            sock = await self._bind(loop)
            transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
        except OSError as exc:
            reason = exc.strerror or str(exc)
            raise SourceError(
                f"OSC source cannot listen on UDP {self.host}:{self._requested_port}: {reason}"
            ) from exc
        self._transport = transport
        self._sock = sock
        # (a worker's socket: the run's port, where its sender sends, not its own)
        given = self._given is not None and self._requested_port
        self._bound_port = int(self._requested_port if given else sock.getsockname()[1])
        log.info("%s listening (%d markers)", self.name, len(self.markers))
        if self._given is None:  # (whoever bound a given socket warned already)
            with contextlib.suppress(OSError):  # a platform without the option
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer)
            warn_if_exposed(self.name, self.host, self.port)

        if self.qtm is not None:
            self._qtm_task = asyncio.create_task(self._qtm_handshake(), name="qtm-handshake")

    def use_socket(self, sock: socket.socket) -> None:
        """Read ``sock``, a UDP socket bound already (on this source's port), instead of
        binding one at start: ``run --workers`` binds one per worker on a shared port and
        keeps it open, so that a dead worker's senders wait for the next."""
        if self._state != "new":
            raise SourceError(f"{self.name}: use_socket() before the source starts")
        self._given = sock

    async def _bind(self, loop: asyncio.AbstractEventLoop) -> socket.socket:
        """The UDP socket on ``host:port`` (or the one :meth:`use_socket` gave)."""
        if self._given is not None:
            self._given.setblocking(False)
            return self._given
        infos = await loop.getaddrinfo(self.host, self._requested_port, type=socket.SOCK_DGRAM)
        family, kind, proto, _, addr = infos[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.bind(addr)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        return sock

    def _drain(self, most: int) -> None:
        """After a datagram, the ones already waiting in the socket (up to ``most``):
        read in one go instead of one per turn of the event loop, so a receiver that
        falls behind finds them on its queue, where the pipeline takes a session's frames
        together, rather than in the kernel's buffer, which drops."""
        sock = self._sock
        if sock is None:
            return
        for _ in range(most):
            try:
                data, addr = sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # (an ICMP error of an earlier send, as error_received)
                self._transport_error(exc)
                return
            self._datagram(data, addr)

    def _before_close(self) -> None:
        """The datagrams in the socket's buffer at the stop: decoded and queued (or
        counted, if the queue is full), not left unread in a closed socket (for at most
        :data:`CLOSE_DRAIN_S`, against a sender that never pauses)."""
        deadline = time.perf_counter() + CLOSE_DRAIN_S
        while self._sock is not None and time.perf_counter() < deadline:
            before = self._stats.received
            self._drain(DRAIN_DATAGRAMS)
            if self._stats.received - before < DRAIN_DATAGRAMS:
                break
        pending = getattr(self._codec, "pending", None)  # (a layout of frames in parts)
        if pending is not None:  # frames begun: the parts that came
            for decoded in pending():
                self._stats.parts -= 1  # (its last part is the frame's packet)
                self._accept(decoded, time.perf_counter())

    async def _shutdown(self) -> None:
        task, self._qtm_task = self._qtm_task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            self._qtm_command("Disconnect")
        self._sock = None
        if self._transport is not None:
            self._transport.close()

    # -- the QTM handshake ------------------------------------------------------------

    def _qtm_command(self, *args: str | int) -> None:
        assert self.qtm is not None
        if self._transport is None:
            return
        types = "".join("s" if isinstance(a, str) else "i" for a in args)
        try:
            self._transport.sendto(encode_message("/qtm", types, list(args)), self.qtm)
        except OSError as exc:
            self._log("qtm", logging.WARNING, "%s: cannot reach QTM at %s:%d: %s", self.name,
                      *self.qtm, exc)  # fmt: skip

    async def _qtm_handshake(self) -> None:
        """Ask QTM to stream to this socket, and again whenever frames stop coming for
        ``qtm_resend`` seconds (QTM restarted, a new measurement, a lost datagram)."""
        assert self.qtm is not None
        asked = -math.inf
        while True:
            now = time.monotonic()
            if now - max(self._last_frame, asked) >= self.qtm_resend:
                self._qtm_command("Connect", self.port)
                self._qtm_command("StreamFrames AllFrames 3D")
                if asked > -math.inf:
                    log.info("%s: no frame from QTM for %.1f s: asked again", self.name,
                             now - max(self._last_frame, asked))  # fmt: skip
                else:
                    log.info("%s: asked QTM at %s:%d to stream 3D frames here", self.name,
                             *self.qtm)  # fmt: skip
                asked = now
            await asyncio.sleep(min(0.25, self.qtm_resend / 4))

    def _datagram(self, data: bytes, addr: object) -> None:
        received = time.perf_counter()
        self._stats.received += 1
        if self._oversize(len(data), addr):
            return
        try:
            decoded = self._codec.decode(data)
        except OscDecodeError as exc:
            self._malformed(str(exc), addr, len(data))
            return
        except NotAFrame as exc:
            self._ignored(str(exc), addr)
            if exc.ends_take:
                self._end_take(exc.session, exc.ends_take, received)
            return
        except Exception as exc:  # a parser bug must not kill the callback
            self._malformed(f"{type(exc).__name__}: {exc}", addr, len(data))
            return
        if decoded is None:  # a piece of a frame sent in several messages, held
            self._stats.parts += 1
            return
        self._accept(decoded, received)

    def _accept(self, decoded: DecodedFrame, received: float) -> None:
        if decoded.unknown:
            self._unknown_markers(decoded.unknown, decoded.session)
        self._last_frame = time.monotonic()
        self._offer(
            Frame(decoded.session, decoded.time, decoded.positions, decoded.frame, received)
        )

    def _transport_error(self, exc: Exception) -> None:
        self._log("transport", logging.WARNING, "%s: socket error: %s", self.name, exc)
