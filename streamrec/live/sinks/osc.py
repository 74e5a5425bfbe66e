"""Events as OSC messages over UDP, in one of two layouts.

``compact`` (the default): at most four typed arguments each, since some receivers
(Unity OSC plug-ins among them) take no more::

    /streamrec/motion   s:label  f:start  f:end  f:score      (Detection, seconds)
    /streamrec/segment  s:part   s:symbol f:start f:end       (Symbol, seconds)
    /streamrec/candidate s:label f:start  f:score f:progress  (Candidate, early)
    /streamrec/cancel   s:label  f:start                      (Cancel of a candidate)
    /streamrec/event    s:type   s:json                       (any other dict event)

Times are float32 (what such receivers read): 1 ms resolution or better for the first
2.3 hours of stream time, 128 s for Unix-epoch times.

``full``: the decision time, the label's integer id (``streamrec labels MODEL``; -1 for
a label the model does not know) and float64 times, for receivers that read more::

    /streamrec/motion    s:label i:id d:start d:end f:score d:decided_at
    /streamrec/segment   s:part  s:symbol d:start d:end
    /streamrec/candidate s:label i:id d:start f:score f:progress d:decided_at
    /streamrec/cancel    s:label i:id d:start d:decided_at

``wekinator``: Wekinator's classifier outputs, for programs written to take them (motions
only; no session prefix; Wekinator sends them to port 12000)::

    /wek/outputs f:class      (the label's id, ``streamrec labels MODEL``, plus one)

``symbol`` is the string of ``Symbol.to_json()`` (``"PART:INDEX"`` or its name); with a
``session_prefix`` every address starts with ``/SESSION``. ``events`` chooses the kinds
sent (default motions, candidates and cancels; segments, about 28 per motion, only when
asked); the others are left out (counted in ``stats.skipped``).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
from collections.abc import Mapping
from typing import Any

from pythonosc.osc_message_builder import OscMessageBuilder

from streamrec.errors import ConfigError, InputError, SinkError
from streamrec.events import Cancel, Candidate, Detection, Symbol
from streamrec.live.codecs.osc import DEFAULT_SESSION, check_address, check_session
from streamrec.live.logs import RateLimitedLog
from streamrec.live.sinks.base import Event, Sink, SinkStats, check_events, event_json

__all__ = [
    "DEFAULT_EVENTS",
    "OscSink",
    "SessionOscSink",
    "UdpSender",
    "event_message",
    "full_message",
]

log = logging.getLogger(__name__)


class _SenderProtocol(asyncio.DatagramProtocol):
    def __init__(self, sender: UdpSender) -> None:
        self._sender = sender
        self._writable = asyncio.Event()
        self._writable.set()

    def pause_writing(self) -> None:
        self._writable.clear()

    def resume_writing(self) -> None:
        self._writable.set()

    def error_received(self, exc: Exception) -> None:
        self._sender._error(exc)


#: Seconds a UDP sender waits at close for the errors of its last datagrams.
CLOSE_LINGER = 0.05


class UdpSender:
    """A connected UDP socket on an asyncio datagram transport, with back-pressure.

    :meth:`send` waits while the transport's buffer is above its high-water mark (the
    kernel's send buffer is full), so a sender faster than the network does not grow
    memory without bound. Errors the kernel reports (ICMP "port unreachable" when nobody
    listens yet) are counted in ``errors`` and logged, rate-limited; UDP goes on.
    """

    def __init__(self, host: str, port: int) -> None:
        self.host = host
        self.port = port
        self.errors = 0
        self._sent = False
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _SenderProtocol | None = None
        self._log = RateLimitedLog(log)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            transport, protocol = await loop.create_datagram_endpoint(
                lambda: _SenderProtocol(self), remote_addr=(self.host, self.port)
            )
        except OSError as exc:
            raise SinkError(
                f"cannot open UDP to {self.host}:{self.port}: {exc.strerror or exc}"
            ) from exc
        self._transport, self._protocol = transport, protocol

    async def send(self, data: bytes) -> None:
        if self._transport is None or self._protocol is None:
            raise SinkError(f"UDP sender to {self.host}:{self.port} is not open")
        if not self._protocol._writable.is_set():
            await self._protocol._writable.wait()
        self._transport.sendto(data)
        self._sent = True

    async def close(self) -> None:
        """Close, once the errors of the last datagrams had :data:`CLOSE_LINGER` seconds
        to come back (a closed port's ICMP answer, counted in ``errors``)."""
        transport = self._transport
        if transport is None:
            return
        if self._sent:
            await asyncio.sleep(CLOSE_LINGER)
            sock = transport.get_extra_info("socket")
            code = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) if sock else 0
            if code:  # (one the event loop had not read yet)
                self._error(OSError(code, os.strerror(code)))
        self._transport = None
        transport.close()

    def _error(self, exc: Exception) -> None:
        self.errors += 1
        hint = " (nobody listening there yet?)" if isinstance(exc, ConnectionRefusedError) else ""
        self._log(
            "error",
            logging.WARNING,
            "UDP to %s:%d: %s%s (%d errors so far)",
            self.host,
            self.port,
            exc,
            hint,
            self.errors,
        )


def _build(address: str, args: list[tuple[Any, str]]) -> bytes:
    builder = OscMessageBuilder(address)
    for value, kind in args:
        builder.add_arg(value, kind)
    return builder.build().dgram


#: The kinds of event an OSC sink sends by default.
DEFAULT_EVENTS = ("motion", "candidate", "cancel")
LAYOUTS = ("compact", "full", "wekinator")
#: Where a ``wekinator`` sink sends (Wekinator's own outputs: a program written to take
#: Wekinator's classes takes streamrec's motions as they are).
WEKINATOR_OUTPUTS = "/wek/outputs"
WEKINATOR_OUTPUT_PORT = 12000


def check_osc_events(events: object, layout: object) -> frozenset[str]:
    """The event kinds to send, checked (with the layout)."""
    if layout not in LAYOUTS:
        raise ConfigError(f"OSC sink layout must be one of {LAYOUTS}, got {layout!r}")
    kinds = check_events(events, "OSC sink")
    if kinds is None:
        raise ConfigError("OSC sink events must be some of the event kinds, got None")
    if layout == "wekinator" and kinds != {"motion"}:
        raise ConfigError(
            "the OSC sink's wekinator layout sends motions only (/wek/outputs f:class); "
            f"got events {sorted(kinds)}"
        )
    return kinds


def full_message(
    event: Event, prefix: str, names: dict[int, str] | None, ids: Mapping[str, int]
) -> bytes:
    """The ``full`` layout's datagram of one event."""
    if isinstance(event, Detection):
        return _build(prefix + "/streamrec/motion", [
            (event.label, "s"), (ids.get(event.label, -1), "i"), (event.start, "d"),
            (event.end, "d"), (event.score, "f"), (event.decided_at, "d"),
        ])  # fmt: skip
    if isinstance(event, Candidate):
        return _build(prefix + "/streamrec/candidate", [
            (event.label, "s"), (ids.get(event.label, -1), "i"), (event.start, "d"),
            (event.score, "f"), (event.progress, "f"), (event.decided_at, "d"),
        ])  # fmt: skip
    if isinstance(event, Cancel):
        return _build(prefix + "/streamrec/cancel", [
            (event.label, "s"), (ids.get(event.label, -1), "i"), (event.start, "d"),
            (event.decided_at, "d"),
        ])  # fmt: skip
    if isinstance(event, Symbol):
        obj = event.to_json(names)
        return _build(prefix + "/streamrec/segment", [
            (obj["part"], "s"), (obj["symbol"], "s"), (event.start, "d"), (event.end, "d"),
        ])  # fmt: skip
    return event_message(event, prefix, names)


def osc_message(
    event: Event,
    prefix: str,
    names: dict[int, str] | None,
    layout: str,
    ids: Mapping[str, int],
) -> bytes:
    if layout == "full":
        return full_message(event, prefix, names, ids)
    if layout == "wekinator":
        return wekinator_message(event, ids)
    return event_message(event, prefix, names)


def wekinator_message(event: Event, ids: Mapping[str, int]) -> bytes:
    """``/wek/outputs f:class``, Wekinator's classifier output: the motion's label id
    plus one (Wekinator numbers classes from 1; 0 for a label the model does not know)."""
    if not isinstance(event, Detection):
        raise InputError(f"the wekinator layout sends motions only, got {type(event).__name__}")
    return _build(WEKINATOR_OUTPUTS, [(float(ids.get(event.label, -1) + 1), "f")])


def event_message(event: Event, prefix: str = "", names: dict[int, str] | None = None) -> bytes:
    """The ``compact`` datagram of one event (see the module docstring for the layouts)."""
    if isinstance(event, Detection):
        return _build(
            prefix + "/streamrec/motion",
            [(event.label, "s"), (event.start, "f"), (event.end, "f"), (event.score, "f")],
        )
    if isinstance(event, Symbol):
        obj = event.to_json(names)
        return _build(
            prefix + "/streamrec/segment",
            [(obj["part"], "s"), (obj["symbol"], "s"), (event.start, "f"), (event.end, "f")],
        )
    obj = event_json(event, names)
    kind = obj["type"]
    if kind in _DICT_LAYOUTS and isinstance(event, Mapping | Candidate | Cancel):
        keys, types = _DICT_LAYOUTS[kind]
        missing = [k for k in keys if k not in obj]
        if missing:
            raise InputError(f"a {kind!r} event needs keys {list(keys)}, missing {missing}")
        try:
            args = [
                (str(obj[k]) if t == "s" else float(obj[k]), t)
                for k, t in zip(keys, types, strict=True)
            ]
        except (TypeError, ValueError) as exc:
            raise InputError(f"a {kind!r} event has a non-numeric time or score: {obj!r}") from exc
        return _build(f"{prefix}/streamrec/{kind}", args)
    return _build(
        prefix + "/streamrec/event",
        [(str(kind), "s"), (json.dumps(obj, separators=(",", ":")), "s")],
    )


_DICT_LAYOUTS: dict[str, tuple[tuple[str, ...], str]] = {
    "motion": (("label", "start", "end", "score"), "sfff"),
    "segment": (("part", "symbol", "start", "end"), "ssff"),
    "candidate": (("label", "start", "score", "progress"), "sfff"),
    "cancel": (("label", "start"), "sf"),
}


class _UdpSink(Sink):
    """What the OSC sinks share: the checked options, a :class:`UdpSender` to
    ``host:port`` and its errors."""

    def __init__(
        self,
        host: str,
        port: int,
        symbol_names: dict[int, str] | None,
        layout: str,
        events: tuple[str, ...] | frozenset[str],
        label_ids: Mapping[str, int] | None,
    ) -> None:
        super().__init__(check_osc_events(events, layout))
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ConfigError(f"port must be an integer in 1..65535, got {port!r}")
        self.layout = layout
        self.label_ids = dict(label_ids or {})
        self.host = host
        self.port = port
        self.symbol_names = symbol_names
        self._sender = UdpSender(host, port)

    @property
    def errors(self) -> int:
        """Errors the network reported (e.g. nobody listening)."""
        return self._sender.errors

    @property
    def stats(self) -> SinkStats:
        self._stats.network_errors = self._sender.errors
        return self._stats

    async def _open(self) -> None:
        await self._sender.open()

    async def _close(self) -> None:
        await self._sender.close()


class OscSink(_UdpSink):
    """Send events as OSC messages to ``host:port`` (UDP).

    ``session_prefix`` (e.g. the performer's session) is put in front of every address:
    ``/SESSION/streamrec/motion``. ``symbol_names`` names the symbols of Symbol events;
    ``layout``, ``events`` and ``label_ids`` (a model's :attr:`~streamrec.model.Model.label_ids`)
    as in the module docstring.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 9001,
        session_prefix: str | None = None,
        *,
        symbol_names: dict[int, str] | None = None,
        layout: str = "compact",
        events: tuple[str, ...] | frozenset[str] = DEFAULT_EVENTS,
        label_ids: Mapping[str, int] | None = None,
    ) -> None:
        super().__init__(host, port, symbol_names, layout, events, label_ids)
        if session_prefix is not None:
            check_session(session_prefix)
        self.session_prefix = session_prefix
        self._prefix = f"/{session_prefix}" if session_prefix else ""

    def __repr__(self) -> str:
        return f"OscSink({self.host!r}, {self.port}, session_prefix={self.session_prefix!r})"

    async def _send(self, event: Event, session: str) -> None:
        await self._sender.send(osc_message(event, self._prefix, self.symbol_names,
                                            self.layout, self.label_ids))  # fmt: skip


class SessionOscSink(_UdpSink):
    """OSC events to ``host:port`` at ``[prefix][/SESSION]/streamrec/...`` (the layouts of
    :mod:`streamrec.live.sinks.osc`; no session part for the session ``default``)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 9001,
        prefix: str = "",
        *,
        symbol_names: dict[int, str] | None = None,
        layout: str = "compact",
        events: tuple[str, ...] | frozenset[str] = DEFAULT_EVENTS,
        label_ids: Mapping[str, int] | None = None,
    ) -> None:
        super().__init__(host, port, symbol_names, layout, events, label_ids)
        if prefix:
            check_address(prefix, "prefix")
        self.prefix = prefix
        self._prefixes: dict[str, str] = {}

    def __repr__(self) -> str:
        return f"SessionOscSink({self.host!r}, {self.port}, prefix={self.prefix!r})"

    def _prefix(self, session: str) -> str:
        prefix = self._prefixes.get(session)
        if prefix is None:
            tail = "" if session == DEFAULT_SESSION else "/" + check_session(session)
            prefix = self._prefixes[session] = self.prefix + tail
        return prefix

    async def _send(self, event: Event, session: str) -> None:
        data = osc_message(event, self._prefix(session), self.symbol_names, self.layout,
                           self.label_ids)  # fmt: skip
        await self._sender.send(data)
