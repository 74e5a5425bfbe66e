"""Publish recognized motions and segments to an MQTT broker.

``MqttSink`` publishes each :class:`~streamrec.events.Detection` to
``PREFIX/SESSION/motion`` and each :class:`~streamrec.events.Symbol` to
``PREFIX/SESSION/segment`` as the event's ``to_json()`` (QoS 1, not retained; any other
event :func:`~streamrec.live.sinks.base.event_json` takes goes to ``PREFIX/SESSION/TYPE``),
and keeps
a retained status on ``PREFIX/status``: ``{"status": "online", ...}`` once connected, and
``{"status": "offline", ...}`` on a clean close or, through the MQTT last will, when the
process or its connection dies. Every status carries ``client_id``, ``started`` (Unix
time the sink was made) and ``seq`` (its connection attempt's number, from 1): a receiver keeps,
per ``(client_id, started)``, the status of the highest ``seq``, so an old connection's
will that the broker publishes late never overrides a newer ``online``. While running,
``online`` is republished (at most once a second) with ``losses``, every loss by cause
that :meth:`MqttSink.report` was given (``streamrec run`` gives the pipeline's), and
``events``, this sink's own counters.

aiomqtt 2.5 does not reconnect by itself (its ``Client`` raises ``MqttError`` when the
connection drops), so a background task owns the connection: it connects with a fresh
``aiomqtt.Client`` each time, with exponential backoff between attempts. ``send()`` never
waits for the network: it puts the event on a bounded queue, and the task publishes the
queue in order, removing an event only once the broker acknowledged it (PUBACK). Events
sent while the broker is away wait in the queue and go out after reconnection (an event
whose PUBACK was lost with the connection is published again: QoS 1 is at-least-once). A
full queue refuses the new event; refused events, and events still queued when the sink
closes, are counted in :attr:`MqttSink.stats` and logged. Nothing accepted is lost silently.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import secrets
import time
from collections import deque
from collections.abc import Collection
from typing import Any

import aiomqtt

from streamrec.errors import ConfigError, InputError, SinkError, StreamrecError
from streamrec.live.logs import RateLimitedLog
from streamrec.live.mqtt_connection import (
    GaveUp,
    Reconnect,
    check_connection_options,
    new_client,
)
from streamrec.live.mqtt_security import MqttSecurity
from streamrec.live.sessions import session_problem
from streamrec.live.sinks.base import Event, Sink, event_json
from streamrec.live.sinks.mqtt_messages import (
    MqttSinkStats,
    check_topic_level,
    compact_json,
    package_version,
)

__all__ = ["MqttSink", "MqttSinkStats"]

log = logging.getLogger(__name__)

#: Events refused because the queue was full are logged at most once per this many seconds.
_LOG_EVERY = 5.0


class MqttSink(Sink):
    """Publishes events to an MQTT broker, reconnecting; an async context manager.

    ``await sink.send(event, session)`` publishes ``event`` (a
    :class:`~streamrec.events.Detection`, :class:`~streamrec.events.Symbol`, or anything
    :func:`~streamrec.live.sinks.base.event_json` takes) to ``PREFIX/SESSION/TYPE``, ``TYPE``
    being the JSON's ``"type"``: ``motion`` for detections, ``segment`` for symbols.

    Parameters
    ----------
    host, port:
        The broker.
    client_id:
        MQTT client identifier; default ``streamrec-sink-PID-RANDOM`` (kept across
        reconnections, so a reconnection takes over a half-dead previous connection).
    topic_prefix:
        First topic level(s) of everything published (default ``"streamrec"``).
    symbol_names:
        Names of the symbols of Symbol events (see :meth:`Symbol.to_json`).
    queue_size:
        Events kept while the broker is slow or away; beyond it ``send`` refuses events.
    reconnect_interval, max_reconnect_interval:
        Seconds before the first reconnection attempt, doubled after each failure up to
        the maximum; reset once a connection succeeds.
    keepalive:
        MQTT keepalive (seconds): how fast a silently dead connection is noticed.
    timeout:
        Seconds to wait for the broker's answer to CONNECT / PUBLISH before giving up on
        the connection and reconnecting.
    close_timeout:
        On close, how long to keep trying to deliver queued events and the offline status.
    security:
        Login and TLS (:class:`~streamrec.live.mqtt_security.MqttSecurity`); a broker that
        refuses them fails the sink (later sends raise
        :class:`~streamrec.errors.SinkError`).
    connect_timeout:
        Seconds to keep trying a broker that never answered before the sink fails the
        same way (its queued events count as unsent); None: for ever.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 1883,
        client_id: str | None = None,
        *,
        topic_prefix: str = "streamrec",
        symbol_names: dict[int, str] | None = None,
        queue_size: int = 1024,
        reconnect_interval: float = 0.5,
        max_reconnect_interval: float = 10.0,
        keepalive: int = 10,
        timeout: float = 5.0,
        close_timeout: float = 5.0,
        security: MqttSecurity | None = None,
        connect_timeout: float | None = 30.0,
        events: Collection[str] | None = None,
    ) -> None:
        super().__init__(events)
        self.host = host
        self.port = port
        self.client_id = client_id
        self.topic_prefix = topic_prefix
        self.symbol_names = symbol_names
        self.queue_size = queue_size
        self.reconnect_interval = reconnect_interval
        self.max_reconnect_interval = max_reconnect_interval
        self.keepalive = keepalive
        self.timeout = timeout
        self.close_timeout = close_timeout
        self.security = security or MqttSecurity()
        check_connection_options(
            port=port, client_id=client_id, reconnect_interval=reconnect_interval,
            max_reconnect_interval=max_reconnect_interval, keepalive=keepalive,
            timeout=timeout, connect_timeout=connect_timeout,
        )  # fmt: skip
        self.connect_timeout = connect_timeout
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"queue_size must be a positive integer, got {queue_size!r}")
        if close_timeout < 0:
            raise ConfigError(f"close_timeout must be >= 0 s, got {close_timeout!r}")
        for level in topic_prefix.split("/"):
            try:
                check_topic_level(level, "topic_prefix level")
            except InputError as exc:
                raise ConfigError(str(exc)) from None
        self._identifier = client_id or f"streamrec-sink-{os.getpid()}-{secrets.token_hex(3)}"
        self.status_topic = f"{topic_prefix}/status"
        self._stats: MqttSinkStats = MqttSinkStats()
        self._log = RateLimitedLog(log, _LOG_EVERY)
        self._queue: deque[tuple[str, str]] = deque()
        self._wakeup = asyncio.Event()
        self._idle = asyncio.Event()
        self._idle.set()
        self._connected = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._failure: BaseException | None = None
        self._seq = 0  # connection attempts made
        self._started = round(time.time(), 3)
        self._losses: dict[str, int] = {}
        self._report_due = False
        self._reported = -math.inf  # monotonic time of the last status with losses

    def __repr__(self) -> str:
        return f"MqttSink({self.host!r}, {self.port}, topic_prefix={self.topic_prefix!r})"

    # -- public API -----------------------------------------------------------------

    @property
    def stats(self) -> MqttSinkStats:
        return self._stats

    @property
    def connected(self) -> bool:
        """True while connected to the broker (status ``online`` published)."""
        return self._connected.is_set()

    @property
    def pending(self) -> int:
        """Events accepted but not yet acknowledged by the broker."""
        return len(self._queue)

    def topic(self, kind: str, session: str = "default") -> str:
        """The topic events of ``kind`` (``"motion"``, ``"segment"``) of ``session`` go to."""
        problem = session_problem(session)
        if problem is not None:
            raise InputError(problem)
        return f"{self.topic_prefix}/{session}/{check_topic_level(kind, 'type')}"

    async def send(self, event: Event, session: str = "default") -> None:
        """Queue ``event`` for publication (refused, counted and logged if the queue is full).

        Returns at once: publication happens in the background, in order, and
        ``stats.sent`` counts events once the broker acknowledged them. An event that is
        not one (:class:`~streamrec.errors.InputError`) counts as ``failed``; a
        :class:`~streamrec.errors.SinkError` means the connection task failed for a
        reason other than the broker being away.
        """
        if self.closed:
            raise StreamrecError("MqttSink: closed; send() after aclose()")
        self._raise_failure()
        if self._left_out(event):
            return
        try:
            obj = event_json(event, self.symbol_names)
            topic = self.topic(str(obj.get("type")), session)
            payload = compact_json(obj)
        except (InputError, TypeError, ValueError) as exc:
            self._stats.failed += 1
            if isinstance(exc, InputError):
                raise
            raise InputError(f"MqttSink cannot encode {event!r}: {exc}") from exc
        await self.open()
        if len(self._queue) >= self.queue_size:
            self._stats.dropped += 1
            self._log(
                "dropped",
                logging.WARNING,
                "MQTT sink queue full (%d events, broker %s:%d %s): refused an event for %s "
                "(%d refused in total)",
                self.queue_size,
                self.host,
                self.port,
                "connected" if self.connected else "unreachable",
                topic,
                self._stats.dropped,
            )
            return
        self._queue.append((topic, payload))
        self._idle.clear()
        self._wakeup.set()

    async def wait_connected(self, timeout: float | None = None) -> None:
        """Wait until the sink is connected (``TimeoutError`` after ``timeout`` seconds)."""
        self._raise_failure()
        async with asyncio.timeout(timeout):
            await self._connected.wait()

    async def flush(self, timeout: float | None = None) -> None:
        """Wait until every accepted event was acknowledged by the broker."""
        self._raise_failure()
        async with asyncio.timeout(timeout):
            await self._idle.wait()

    # -- Sink ---------------------------------------------------------------------------

    async def _open(self) -> None:
        # Returns at once: a broker that is down is retried in the background.
        self._task = asyncio.create_task(self._run(), name=f"mqtt-sink {self._identifier}")

    async def _close(self) -> None:
        """Deliver what is queued and the offline status (within ``close_timeout``), stop."""
        task, self._task = self._task, None
        if task is not None:
            self._wakeup.set()
            try:
                await asyncio.wait_for(asyncio.shield(task), self.close_timeout)
            except TimeoutError:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            except asyncio.CancelledError:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
                raise
        self._connected.clear()
        if self._queue:
            self._stats.unsent += len(self._queue)
            log.error(
                "MQTT sink %s closed with %d event(s) never acknowledged by %s:%d",
                self._identifier,
                len(self._queue),
                self.host,
                self.port,
            )
            self._queue.clear()
            self._idle.set()
        log.info("MQTT sink %s closed: %s", self._identifier, self._stats)
        self._raise_failure()

    # -- the connection task ----------------------------------------------------------

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise SinkError(
                f"MQTT sink {self._identifier} to {self.host}:{self.port} failed: {self._failure}"
            ) from self._failure

    def report(self, losses: dict[str, int]) -> None:
        """Losses by cause to publish with the next ``online`` status (at most 1/s)."""
        if losses != self._losses:
            self._losses = dict(losses)
            self._report_due = True
            self._wakeup.set()

    def _status(self, status: str) -> str:
        obj: dict[str, Any] = {
            "status": status,
            "seq": self._seq,
            "started": self._started,
            "pid": os.getpid(),
            "client_id": self._identifier,
            "version": package_version(),
            "events": self._stats.as_dict(),
        }
        if self._losses:
            obj["losses"] = self._losses
        return compact_json(obj)

    async def _run(self) -> None:
        name = f"MQTT sink to {self.host}:{self.port}"
        reconnect = Reconnect(name, self.reconnect_interval, self.max_reconnect_interval,
                              self.connect_timeout, self._connected, log,
                              (self.host, self.port, self.security.tls))  # fmt: skip
        try:
            # Closing with an empty queue ends the task; while disconnected that is fine
            # too: the broker published our will (offline) when the connection dropped.
            await reconnect.run(
                self._connection,
                failed=self._failed_connection,
                pending=lambda: f"; {len(self._queue)} event(s) queued",
                keep_going=lambda: not (self.closed and not self._queue),
            )
        except GaveUp as exc:
            log.error("%s: %s", name, exc.why)
            self._failure = SinkError(exc.why)
            self._failure.__cause__ = exc.__cause__
        except Exception as exc:  # not the broker being away: a bug or a bad setting
            log.exception("MQTT sink %s failed", self._identifier)
            self._failure = exc
        finally:
            self._connected.clear()

    def _failed_connection(self) -> None:
        self._stats.connect_failures += 1

    async def _connection(self, reconnecting: bool) -> None:
        """One connection: publish online, then the queue; on close publish offline."""
        self._seq += 1
        will = aiomqtt.Will(self.status_topic, self._status("offline"), qos=1, retain=True)
        client = new_client(
            self.host,
            self.port,
            self.security,
            identifier=self._identifier,
            will=will,
            keepalive=self.keepalive,
            timeout=self.timeout,
        )
        async with client:
            await client.publish(self.status_topic, self._status("online"), qos=1, retain=True)
            if reconnecting:
                self._stats.reconnects += 1
                log.info(
                    "MQTT sink reconnected to %s:%d; publishing %d queued event(s)",
                    self.host,
                    self.port,
                    len(self._queue),
                )
            else:
                log.info("MQTT sink connected to %s:%d", self.host, self.port)
            self._connected.set()
            try:
                async with asyncio.TaskGroup() as tg:
                    # aiomqtt wakes nobody waiting for a PUBACK when the connection drops
                    # (the publish just times out), but its message iterator raises
                    # MqttError at once: watching it cancels a publish on a dead connection.
                    watcher = tg.create_task(self._watch(client))
                    await self._publish_queue(client)
                    watcher.cancel()
            except asyncio.CancelledError:
                # Cancelled while connected: aiomqtt's exit sends DISCONNECT, which makes the
                # broker discard the will, so say offline ourselves (briefly) first.
                with contextlib.suppress(aiomqtt.MqttError):
                    await client.publish(
                        self.status_topic, self._status("offline"), qos=1, retain=True, timeout=1.0
                    )
                raise
            self._connected.clear()
            await client.publish(self.status_topic, self._status("offline"), qos=1, retain=True)

    @staticmethod
    async def _watch(client: aiomqtt.Client) -> None:
        async for _ in client.messages:  # nothing subscribed: returns only by raising
            pass

    async def _publish_queue(self, client: aiomqtt.Client) -> None:
        while True:
            if self._report_due and time.monotonic() - self._reported >= 1.0:
                self._report_due = False
                self._reported = time.monotonic()
                await client.publish(self.status_topic, self._status("online"), qos=1, retain=True)
            if not self._queue:
                self._idle.set()
                if self.closed:
                    return
                self._wakeup.clear()
                if self._report_due:  # not yet a second since the last: come back then
                    wait = 1.0 - (time.monotonic() - self._reported)
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._wakeup.wait(), max(wait, 0.01))
                else:
                    await self._wakeup.wait()
                continue
            topic, payload = self._queue[0]
            await client.publish(topic, payload, qos=1, retain=False)
            self._queue.popleft()
            self._stats.sent += 1
