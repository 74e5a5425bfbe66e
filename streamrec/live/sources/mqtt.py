"""Frames from an MQTT broker, one topic level naming the session, reconnecting.

``MqttSource`` subscribes ``topic`` (default ``mocap/+/frame``); the level matched by the
first ``+`` names the session (``mocap/alice/frame`` -> ``Frame.session == "alice"``), so
one source serves many performers. Payloads are the JSON or binary frames of
:mod:`streamrec.live.codecs.frames` (``payload="auto"``: binary if the payload starts with
``BINARY_MAGIC``, JSON otherwise).

How it sits on aiomqtt 2.5 (``aiomqtt/client.py``):

* aiomqtt does not reconnect (it sets paho's ``reconnect_on_failure=False``); when the
  connection drops, ``client.messages`` raises ``MqttError``. A background task therefore
  runs the documented loop (:class:`~streamrec.live.mqtt_connection.Reconnect`, the sink's
  too): connect, subscribe, iterate; on ``MqttError`` wait (0.5 s, doubling up to 10 s)
  and connect again with a *fresh* ``Client``. Reusing one
  ``Client`` is allowed by aiomqtt, but after an unexpected disconnection its
  ``_connected`` future stays done, so the next ``async with`` returns before the broker
  has answered CONNECT; a new client per connection has no such state.
* aiomqtt's ``_on_message`` callback puts each message on its queue with ``put_nowait``
  and, when a bounded queue is full, discards it with only a log line. We pass a
  ``queue_type`` whose ``put_nowait`` decodes the message on the spot and offers the frame
  to this source's own bounded queue (:class:`~streamrec.live.sources.base.QueueSource`), where
  every discard is counted. So a frame is decoded (and time-stamped ``received``) in the
  network callback, which never blocks, and there is one queue, not two.

Malformed payloads, unknown markers, duplicate or out-of-order frames and a full queue are
counted in :attr:`MqttSource.stats` and logged (rate-limited); none ends the stream, nor
does the broker going away: every connection attempt is logged and
``stats.reconnects`` counts the connections after the first. A broker refusing the
subscription ends the stream with :class:`~streamrec.errors.SourceError`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import aiomqtt
from paho.mqtt.reasoncodes import ReasonCode

from streamrec.errors import ConfigError, SourceError
from streamrec.limits import BACK_GAP_S, MAX_GAP_S, MAX_PAYLOAD_BYTES
from streamrec.live.mqtt_connection import (
    GaveUp,
    Reconnect,
    check_connection_options,
    new_client,
)
from streamrec.live.mqtt_reader import PacketReader, can_read
from streamrec.live.mqtt_security import MqttSecurity
from streamrec.live.sessions import session_problem
from streamrec.live.sources.base import TRACKED_SESSIONS
from streamrec.live.sources.payload import PayloadSource
from streamrec.live.sources.stats import SourceStats
from streamrec.marker_names import MarkerIndex

__all__ = ["MqttSource", "MqttSourceStats"]

log = logging.getLogger(__name__)

PayloadFormat = Literal["auto", "json", "binary"]
_PAYLOADS = ("auto", "json", "binary")
#: Packets read at most each time the socket is readable, while the pipeline is behind
#: (then other tasks run; :meth:`~streamrec.live.sources.base.QueueSource._read_budget`).
BURST_PACKETS = 32


class _SubscriptionRefused(Exception):
    """The broker answered SUBACK with a failure code (not allowed to read the topic)."""


@dataclass
class MqttSourceStats(SourceStats):
    """:class:`SourceStats` plus the connection's history.

    ``reconnects``: successful connections after the first; ``connect_failures``: failed
    connection attempts and dropped connections. ``ignored`` counts retained messages
    (a stale frame the broker kept, delivered on subscribing). ``skipped``: frames that
    never arrived, judged by gaps in the senders' frame numbers: what the broker dropped
    (Mosquitto discards QoS 0 messages for a subscriber that falls behind), frames sent
    while the connection was down, or a sender that skips frames on purpose.
    """

    reconnects: int = 0
    connect_failures: int = 0
    skipped: int = 0

    def copy(self) -> MqttSourceStats:
        return MqttSourceStats(**self.as_dict())


class MqttSource(PayloadSource):
    """Frames received from an MQTT broker, as an async context manager and iterator.

    Parameters
    ----------
    markers:
        The model's markers: every frame's ``positions`` is ``(len(markers), 3)`` in that
        order (NaN for a marker the payload lacks or sends as ``null``).
    host, port:
        The broker.
    topic:
        Topic filter to subscribe; its first ``+`` level names the session (a filter
        without ``+`` gives session ``"default"``).
    payload:
        ``"auto"``, ``"json"`` or ``"binary"`` (see :mod:`streamrec.live.codecs.frames`).
    queue_size:
        Frames waiting for the consumer; beyond it frames are dropped (counted, logged).
    reconnect_interval, max_reconnect_interval:
        Seconds before the first reconnection attempt, doubled after each failure up to
        the maximum; reset once connected.
    qos:
        Subscription QoS (0 by default: a late frame is worth less than the next one).
    client_id:
        MQTT client identifier (default ``streamrec-source-PID-RANDOM``).
    keepalive, timeout:
        MQTT keepalive seconds (how fast a silently dead broker is noticed) and seconds
        to wait for the broker's CONNACK / SUBACK.
    max_gap:
        A session's clock going back more than this many seconds is a new take (kept).
    max_payload:
        Longer payloads are refused before parsing (``stats.oversize``).
    security:
        Login and TLS (:class:`~streamrec.live.mqtt_security.MqttSecurity`); a broker that
        refuses them ends the stream with :class:`~streamrec.errors.SourceError`.
    connect_timeout:
        Seconds to keep trying a broker that never answered (then
        :class:`~streamrec.errors.SourceError`); None: for ever. Once connected, a lost
        broker is retried for ever.

    ::

        async with MqttSource(markers, "broker.local") as source:
            async for frame in source:   # ends after `await source.close()`
                ...
    """

    def __init__(
        self,
        markers: Sequence[str],
        host: str = "127.0.0.1",
        port: int = 1883,
        topic: str = "mocap/+/frame",
        payload: PayloadFormat = "auto",
        queue_size: int = 4096,
        reconnect_interval: float = 0.5,
        *,
        max_reconnect_interval: float = 10.0,
        qos: int = 0,
        client_id: str | None = None,
        keepalive: int = 10,
        timeout: float = 5.0,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        max_payload: int = MAX_PAYLOAD_BYTES,
        security: MqttSecurity | None = None,
        connect_timeout: float | None = 30.0,
    ) -> None:
        super().__init__(
            queue_size, logger=log, max_gap=max_gap, back_gap=back_gap, max_payload=max_payload
        )
        self.security = security or MqttSecurity()
        check_connection_options(
            port=port, client_id=client_id, reconnect_interval=reconnect_interval,
            max_reconnect_interval=max_reconnect_interval, keepalive=keepalive,
            timeout=timeout, connect_timeout=connect_timeout,
        )  # fmt: skip
        self.connect_timeout = connect_timeout
        self.markers = tuple(markers)
        self.host = host
        self.port = port
        self.topic = topic
        self.payload = payload
        self.reconnect_interval = reconnect_interval
        self.max_reconnect_interval = max_reconnect_interval
        self.qos = qos
        self.client_id = client_id
        self.keepalive = keepalive
        self.timeout = timeout
        if not self.markers or not all(isinstance(m, str) and m for m in self.markers):
            raise ConfigError(f"markers must be non-empty names, got {markers!r}")
        if len(set(self.markers)) != len(self.markers):
            raise ConfigError(f"markers must be distinct, got {markers!r}")
        if payload not in _PAYLOADS:
            raise ConfigError(f"payload must be one of {_PAYLOADS}, got {payload!r}")
        try:
            aiomqtt.Wildcard(topic)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"topic must be an MQTT topic filter, got {topic!r}: {exc}") from None
        if qos not in (0, 1, 2):
            raise ConfigError(f"qos must be 0, 1 or 2, got {qos!r}")
        levels = topic.split("/")
        self._session_level = levels.index("+") if "+" in levels else None
        self._index = MarkerIndex(self.markers)
        self._identifier = client_id or f"streamrec-source-{os.getpid()}-{secrets.token_hex(3)}"
        self._stats: MqttSourceStats = MqttSourceStats()
        self._task: asyncio.Task[None] | None = None
        self._connected = asyncio.Event()
        self._last_number: dict[str, int] = {}

    # -- public API -----------------------------------------------------------------

    @property
    def name(self) -> str:
        return f"MQTT {self.host}:{self.port} {self.topic}"

    @property
    def stats(self) -> MqttSourceStats:
        """The live counters; ``stats.copy()`` for a snapshot."""
        return self._stats

    @property
    def connected(self) -> bool:
        """True while connected and subscribed."""
        return self._connected.is_set()

    async def wait_connected(self, timeout: float | None = None) -> None:
        """Wait until connected and subscribed (``TimeoutError`` after ``timeout`` s); the
        source's :class:`~streamrec.errors.SourceError` at once if it gave up first (a
        broker that never answered within ``connect_timeout``, a refused login)."""
        async with asyncio.timeout(timeout):
            connected = asyncio.ensure_future(self._connected.wait())
            try:
                waits: set[asyncio.Future[Any]] = {connected}
                if self._task is not None:
                    waits.add(self._task)
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            finally:
                connected.cancel()
        if not self._connected.is_set():
            raise self._error or SourceError(f"{self.name}: the connection task ended")

    def forget(self, session: str) -> None:
        """Forget the last frame time of ``session`` (for a sender that restarted its
        clock): its next frame is accepted whatever its time."""
        self._last_time.pop(session, None)
        self._last_number.pop(session, None)

    # -- QueueSource --------------------------------------------------------------------

    async def _open(self) -> None:
        # Returns at once: a broker that is down at start is retried in the background.
        self._task = asyncio.create_task(self._run(), name=f"mqtt-source {self._identifier}")

    async def _shutdown(self) -> None:
        task, self._task = self._task, None
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._connected.clear()

    # -- the connection task ------------------------------------------------------------

    async def _run(self) -> None:
        reconnect = Reconnect(self.name, self.reconnect_interval, self.max_reconnect_interval,
                              self.connect_timeout, self._connected, log,
                              (self.host, self.port, self.security.tls))  # fmt: skip
        try:
            await reconnect.run(self._connection, failed=self._failed_connection)
        except GaveUp as exc:
            self._fail(exc.__cause__ or exc, exc.why)
        except _SubscriptionRefused as exc:
            self._connected.clear()
            self._fail(exc, "the broker refused the subscription")
        except Exception as exc:  # a bug or an impossible setting: end the stream
            self._connected.clear()
            self._fail(exc, "the MQTT connection task failed")

    def _failed_connection(self) -> None:
        self._stats.connect_failures += 1

    async def _connection(self, reconnecting: bool) -> None:
        source = self

        class Handoff(asyncio.Queue[aiomqtt.Message]):
            """aiomqtt's message queue, replaced: each message is decoded when it arrives."""

            def put_nowait(self, item: aiomqtt.Message) -> None:
                source._message(item)

        client = new_client(
            self.host,
            self.port,
            self.security,
            identifier=self._identifier,
            queue_type=Handoff,
            keepalive=self.keepalive,
            timeout=self.timeout,
        )
        async with client:
            self._read_in_bursts(client)
            granted = await client.subscribe(self.topic, qos=self.qos)
            codes = [c.value if isinstance(c, ReasonCode) else int(c) for c in granted]
            if not codes or any(code >= 0x80 for code in codes):
                raise _SubscriptionRefused(f"SUBACK {codes} for {self.topic!r}")
            self._connected.set()
            if reconnecting:
                self._stats.reconnects += 1
                log.info("%s: reconnected (%d reconnections)", self.name, self._stats.reconnects)
            else:
                log.info("%s: connected as %s", self.name, self._identifier)
            async for _ in client.messages:  # the Handoff keeps it empty: this only raises
                pass
            raise aiomqtt.MqttError("the message stream ended")  # (aiomqtt raises first)

    def _read_in_bursts(self, client: aiomqtt.Client) -> None:
        """Read ``client``'s socket with a :class:`~streamrec.live.mqtt_reader.PacketReader`:
        every packet already waiting when it is readable (up to the read budget, not one
        per turn of the event loop as aiomqtt 2.5 has paho do), QoS 0 PUBLISH decoded here
        and the rest handed to paho. A receiver that falls behind then finds the frames on
        its queue and the pipeline takes each session's together, as the OSC source gives
        them, instead of leaving them to the broker, which drops a slow subscriber's
        messages. This reaches into aiomqtt and paho (``_client``, ``_disconnected``,
        paho's socket; pinned ``<3``): where they are not there, or the connection is TLS
        or MQTT 5, the client keeps its own reader."""
        paho: Any = getattr(client, "_client", None)
        failed = getattr(client, "_disconnected", None)
        if paho is None or failed is None or not can_read(paho):
            return
        loop = asyncio.get_running_loop()
        reader = PacketReader(
            paho, self._publish, self._bad_packet, lambda: self._read_budget(BURST_PACKETS),
            loop.call_soon,
        )  # fmt: skip

        def read() -> None:
            try:
                reader.read()
            except Exception as exc:  # as aiomqtt's own reader: the connection broke
                if not failed.done():
                    failed.set_exception(exc)

        fd = reader.sock.fileno()
        loop.remove_reader(fd)
        loop.add_reader(fd, read)

    # -- the network side ----------------------------------------------------------------

    def _message(self, message: aiomqtt.Message) -> None:
        """One MQTT message from paho (QoS 1 or 2, TLS, MQTT 5) -> :meth:`_publish`."""
        payload = message.payload
        if not isinstance(payload, bytes | bytearray):
            self._stats.received += 1
            self._malformed(f"payload of type {type(payload).__name__}", message.topic.value)
            return
        self._publish(message.topic.value, payload, message.retain, time.perf_counter())

    def _bad_packet(self, why: str) -> None:
        """A PUBLISH the reader could not take apart (its topic): received, malformed."""
        self._stats.received += 1
        self._malformed(f"a malformed PUBLISH: {why}", self.topic)

    def _publish(self, topic: str, data: bytes | bytearray, retain: bool, received: float) -> None:
        """One MQTT message -> a frame offered to the queue. Runs in the network callback:
        never blocks and never raises (aiomqtt would take an exception for a dead socket)."""
        self._stats.received += 1
        try:
            if retain:
                self._ignored(f"retained message on {topic} (a stale frame)")
                return
            session = "default"
            if self._session_level is not None:
                session = topic.split("/")[self._session_level]
            if self._foreign(session):  # (before its name is judged: by one worker alone)
                return
            if session not in self._last_time and (why := session_problem(session)):
                self._malformed(why, topic)
                return
            decoded = self._decode(data, topic, session, received)
            if decoded is None:
                return
            frame = decoded.frame
            if self._offer(frame) and frame.frame >= 0:
                last = self._last_number.get(session)
                if last is not None and frame.frame > last + 1:
                    self._stats.skipped += frame.frame - last - 1
                    self._log(
                        "skipped",
                        logging.INFO,
                        "%s: session %r skipped from frame %d to %d (%d skipped so far)",
                        self.name,
                        session,
                        last,
                        frame.frame,
                        self._stats.skipped,
                    )
                if last is None and len(self._last_number) >= TRACKED_SESSIONS:
                    del self._last_number[next(iter(self._last_number))]
                self._last_number[session] = frame.frame
        except Exception as exc:  # a bug; count the message, keep the connection
            self._stats.malformed += 1
            self._log("error", logging.ERROR, "%s: failed on a message: %r", self.name, exc)
