"""Frames from OptiTrack Motive over NatNet (``natnet://HOST[:1510]``; needs the ``natnet``
client library: ``pip install 'streamrec[natnet]'``).

NatNet is UDP: the client sends its requests to the server's command port (1510) and
the frames of data come to the data port (1511), multicast to ``239.255.42.99`` by
default or, in Motive's unicast mode, to the client's own address. The ``natnet``
library (Tim Schneider's ``python-natnet-client``, from NaturalPoint's sample) decodes
every packet for every protocol version; the sockets are this source's own, on the
pipeline's event loop (the library's client runs two threads and prints its warnings).

* It says hello (``NAT_CONNECT``), learns the protocol version from the server's answer,
  asks for the model definitions and only then reads frames; it asks again whenever a
  frame says the tracked models changed (an asset added or renamed).
* Each **marker set** (one per skeleton or asset in Motive) is a session named after it
  (``?session=NAME`` takes only the set of that name); Motive's ``all`` set is skipped.
  Its markers are matched **by name** to the model's, with or without the set's own name
  as a prefix (``Anna_HeadTop`` is ``HeadTop``); a set that shares no marker with the
  model is ignored, once, with a warning.
* Coordinates are metres (Motive's streaming default; ``units=mm`` or ``cm`` where its
  streaming scale says otherwise); a marker sent at exactly ``(0, 0, 0)`` is one Motive
  does not see (NaN). The time is the frame's timestamp in seconds.
* Where no server answers within ``connect_timeout``, opening fails with a
  :class:`~streamrec.errors.SourceError` that says what to check in Motive.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
import socket
import struct
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamrec.errors import SourceError
from streamrec.events import Frame
from streamrec.limits import BACK_GAP_S, MAX_GAP_S
from streamrec.live.sessions import session_problem
from streamrec.live.sources.base import QueueSource
from streamrec.marker_names import MarkerIndex
from streamrec.recording import unit_scale

__all__ = ["NATNET_COMMAND_PORT", "NATNET_DATA_PORT", "NATNET_MULTICAST", "NatNetSource"]

log = logging.getLogger(__name__)

NATNET_COMMAND_PORT = 1510
NATNET_DATA_PORT = 1511
NATNET_MULTICAST = "239.255.42.99"
# NatNet message ids (NaturalPoint's NatNet SDK, NatNetTypes.h)
NAT_CONNECT, NAT_SERVERINFO, NAT_MODELDEF_REQUEST, NAT_MODELDEF = 0, 1, 4, 5
NAT_FRAMEOFDATA, NAT_KEEPALIVE = 7, 10
#: Seconds between the unicast keep-alives (Motive drops a silent unicast client).
KEEPALIVE_S = 1.0
_HEADER = struct.Struct("<HH")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]")


def request(message: int, text: str = "") -> bytes:
    """A NatNet request: ``<HH`` (message id, body size) then the NUL-terminated text."""
    body = text.encode() + b"\0"
    return _HEADER.pack(message, len(body)) + body


def session_of(marker_set: str) -> str:
    """The session name of a marker set (characters a session name cannot hold -> ``_``)."""
    name = _UNSAFE.sub("_", marker_set)[:64] or "natnet"
    return name if session_problem(name) is None else "natnet"


def set_index(
    set_name: str, names: Sequence[str], markers: MarkerIndex
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per marker of a set, the model marker it is (``-1``: none), and the names the model
    lacks; a name may carry the set's name as a prefix (``Anna_HeadTop``, ``Anna:HeadTop``)."""
    index, unknown = [], []
    for name in names:
        i = markers.get(name)
        if i is None:
            for sep in ("_", ":"):
                if name.startswith(set_name + sep):
                    i = markers.get(name[len(set_name) + 1 :])
                    break
        index.append(-1 if i is None else i)
        if i is None:
            unknown.append(name)
    return np.array(index, dtype=np.int64), tuple(unknown)


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, source: NatNetSource) -> None:
        self.source = source

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.source._datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # an ICMP refusal of a request
        self.source._refused(exc)


class NatNetSource(QueueSource):
    """Frames of the NatNet server (Motive) at ``host:port``, an async iterator.

    ``multicast``: the group the frames come to (``None``: Motive's unicast mode, frames
    to this host's ``data_port``); ``local``: the interface to join it on or to listen on
    (default all). ``units``: ``m`` (default), ``cm`` or ``mm``.
    """

    def __init__(
        self,
        markers: Sequence[str],
        host: str,
        port: int = NATNET_COMMAND_PORT,
        *,
        data_port: int = NATNET_DATA_PORT,
        multicast: str | None = NATNET_MULTICAST,
        local: str = "0.0.0.0",
        session: str | None = None,
        units: str = "m",
        connect_timeout: float = 10.0,
        queue_size: int = 4096,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
    ) -> None:
        super().__init__(queue_size, logger=log, max_gap=max_gap, back_gap=back_gap)
        if session is not None and (why := session_problem(session)):
            raise SourceError(why)
        self.markers = tuple(markers)
        self._index = MarkerIndex(self.markers)
        self.host = host
        self.port = int(port)
        self.data_port = int(data_port)
        self.multicast = multicast
        self.local = local
        self.session = session
        self.scale = unit_scale(units)  # (an unknown unit: RecordingError, naming them)
        self.connect_timeout = float(connect_timeout)
        self._version: Any = None
        self._sets: dict[str, tuple[np.ndarray, str]] = {}  # set -> (index, session)
        self._described: frozenset[str] | None = None  # every set the definitions name
        self._told: set[str] = set()  # sets warned about once
        self._answers: dict[int, asyncio.Future[Any]] = {}
        self._command: asyncio.DatagramTransport | None = None
        self._data: asyncio.DatagramTransport | None = None
        self._keepalive: asyncio.Task[None] | None = None
        self._asking = False  # model definitions asked for again, not answered yet

    @property
    def name(self) -> str:
        return f"NatNet {self.host}:{self.port}"

    # -- transport ------------------------------------------------------------------

    async def _open(self) -> None:
        try:
            import natnet  # noqa: F401
        except ImportError as exc:
            raise SourceError(
                "a natnet:// source needs the natnet library: pip install 'streamrec[natnet]'"
            ) from exc
        loop = asyncio.get_running_loop()
        try:
            data_sock = self._data_socket()
            self._data, _ = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self), sock=data_sock
            )
            self._command, _ = await loop.create_datagram_endpoint(  # (connected: refusals)
                lambda: _Datagrams(self), local_addr=(self.local, 0),
                remote_addr=(self.host, self.port),
            )  # fmt: skip
        except OSError as exc:
            await self._shutdown()
            raise SourceError(
                f"{self.name}: cannot listen for NatNet frames on UDP port {self.data_port}"
                f"{f' (multicast {self.multicast})' if self.multicast else ''}: "
                f"{exc.strerror or exc}"
            ) from exc
        try:
            info = await self._ask(NAT_CONNECT, NAT_SERVERINFO, "Ping")
            self._version = info.nat_net_protocol_version
            await self._ask(NAT_MODELDEF_REQUEST, NAT_MODELDEF)
        except BaseException:
            await self._shutdown()
            raise
        log.info(
            "%s: %s %s, NatNet %s; marker sets %s", self.name, info.application_name,
            info.server_version, self._version, ", ".join(self._sets) or "none",
        )  # fmt: skip
        if self.multicast is None:
            self._keepalive = loop.create_task(self._keep_alive())

    def _data_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # other clients too
            if self.multicast is None:
                sock.bind((self.local, self.data_port))
            else:
                sock.bind(("", self.data_port))
                local = "0.0.0.0" if self.local in ("", "0.0.0.0") else self.local
                group = socket.inet_aton(self.multicast) + socket.inet_aton(local)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group)
            sock.setblocking(False)
        except BaseException:
            sock.close()
            raise
        return sock

    async def _ask(self, message: int, answer: int, text: str = "") -> Any:
        """Send a request to the command port; the decoded answer, or a SourceError."""
        assert self._command is not None
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._answers[answer] = future
        self._command.sendto(request(message, text))
        try:
            return await asyncio.wait_for(future, self.connect_timeout)
        except TimeoutError:
            what = "the server info" if answer == NAT_SERVERINFO else "the model definitions"
            raise SourceError(
                f"{self.name}: no NatNet server sent {what} within {self.connect_timeout:g} s "
                "(is Motive running with streaming on, this its local interface and command "
                f"port, 1510, and {'multicast' if self.multicast else 'unicast'} its "
                "transmission type?)"
            ) from None
        finally:
            self._answers.pop(answer, None)

    async def _keep_alive(self) -> None:
        while self._command is not None and not self.closed:
            self._command.sendto(request(NAT_KEEPALIVE))
            await asyncio.sleep(KEEPALIVE_S)

    async def _shutdown(self) -> None:
        if self._keepalive is not None:
            self._keepalive.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._keepalive
        for transport in (self._command, self._data):
            if transport is not None:
                transport.close()
        self._command = self._data = None

    # -- packets --------------------------------------------------------------------

    def _datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        received = time.perf_counter()
        if len(data) < _HEADER.size:
            self._malformed("shorter than a NatNet header", addr, len(data))
            return
        message, size = _HEADER.unpack_from(data)
        if size != len(data) - _HEADER.size:
            self._malformed(f"header says {size} bytes, {len(data) - 4} came", addr, len(data))
            return
        from natnet import DataDescriptions, DataFrame, ServerInfo
        from natnet.packet_buffer import PacketBuffer

        buffer = PacketBuffer(data)
        buffer.pointer = _HEADER.size
        try:
            if message == NAT_SERVERINFO:
                self._answer(message, ServerInfo.read_from_buffer(buffer, None))
            elif self._version is None:
                self._ignored(f"NatNet message {message} before the server info", addr)
            elif message == NAT_MODELDEF:
                self._describe(DataDescriptions.read_from_buffer(buffer, self._version))
                self._answer(message, True)
            elif message == NAT_FRAMEOFDATA:
                self._stats.received += 1
                self._frame(DataFrame.read_from_buffer(buffer, self._version), received, addr)
            else:
                self._ignored(f"NatNet message {message}", addr)
        except Exception as exc:  # the library's reads of a broken packet: struct / decode
            self._malformed(
                f"NatNet message {message} does not decode ({type(exc).__name__}: {exc})",
                addr, len(data),
            )  # fmt: skip

    def _refused(self, exc: Exception) -> None:
        """A request came back refused (nothing listens on the command port): the
        pending wait fails at once instead of at ``connect_timeout``."""
        log.debug("%s: %s", self.name, exc)
        if not isinstance(exc, ConnectionRefusedError):
            return
        for future in self._answers.values():
            if not future.done():
                future.set_exception(SourceError(
                    f"{self.name}: the NatNet command port refused the request (nothing "
                    "listens there: is Motive running with streaming on, and this its "
                    "command port, 1510?)"
                ))  # fmt: skip

    def _answer(self, message: int, value: Any) -> None:
        future = self._answers.get(message)
        if future is not None and not future.done():
            future.set_result(value)

    def _describe(self, descriptions: Any) -> None:
        """The marker sets of the model definitions: which model marker each marker is."""
        self._asking = False
        self._described = frozenset(str(d.name) for d in descriptions.marker_sets)
        sets: dict[str, tuple[np.ndarray, str]] = {}
        for desc in descriptions.marker_sets:
            name = str(desc.name)
            if name.lower() == "all" or (self.session is not None and name != self.session):
                continue
            index, unknown = set_index(name, desc.marker_names, self._index)
            session = session_of(name) if self.session is None else self.session
            if not (index >= 0).any():
                if name not in self._told:
                    self._told.add(name)
                    log.warning(
                        "%s: marker set %r shares no marker with the model (%s...): ignored",
                        self.name, name, ", ".join(desc.marker_names[:4]),
                    )  # fmt: skip
                continue
            if unknown:
                self._unknown_markers(unknown, session)
            sets[name] = (index, session)
        if self.session is not None and not sets:
            log.warning("%s: no marker set named %r in Motive's models", self.name, self.session)
        self._sets = sets

    def _frame(self, frame: Any, received: float, addr: object) -> None:
        t = float(frame.suffix.timestamp)
        if not math.isfinite(t):
            self._malformed("a non-finite timestamp", addr)
            return
        if self._described is None:
            self._ignored("a frame before the model definitions", addr)
            return
        number = int(frame.prefix.frame_number)
        changed = bool(frame.suffix.tracked_models_changed)
        for marker_set in frame.marker_sets or ():
            known = self._sets.get(str(marker_set.model_name))
            if known is None:  # not the model's, or new since the definitions
                changed |= str(marker_set.model_name) not in self._described
                continue
            index, session = known
            points = np.asarray(marker_set.marker_pos_list, dtype=np.float64).reshape(-1, 3)
            if len(points) != len(index):
                self._malformed(
                    f"marker set {marker_set.model_name!r} has {len(points)} markers where "
                    f"its definition named {len(index)}", addr,
                )  # fmt: skip
                continue
            points[(points == 0.0).all(axis=1)] = np.nan  # not seen
            pos = np.full((len(self.markers), 3), np.nan)
            seen = index >= 0
            pos[index[seen]] = points[seen] * self.scale
            self._offer(Frame(session, t, pos, number, received))
        if changed and not self._asking and self._command is not None:
            self._asking = True  # (answered by _describe)
            self._command.sendto(request(NAT_MODELDEF_REQUEST))
