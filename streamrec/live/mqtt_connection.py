"""The MQTT connection loop that :class:`~streamrec.live.sources.mqtt.MqttSource` and
:class:`~streamrec.live.sinks.mqtt.MqttSink` share.

aiomqtt does not reconnect (it sets paho's ``reconnect_on_failure=False``), so
:meth:`Reconnect.run` runs the documented loop: one connection (a fresh ``Client`` each
time, made by the caller's ``connection``), and on an :class:`aiomqtt.MqttError` wait
``interval`` seconds, doubling up to ``max_interval``, and connect again. It gives up, with
:class:`GaveUp`, on a refusal no retry can mend (:func:`fatal_connect_error`: a bad login,
a peer that does not speak MQTT) and, before the first connection only, when no broker
answered within ``connect_timeout``. Once connected, a lost broker is retried for ever.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import aiomqtt

from streamrec.errors import ConfigError
from streamrec.live.mqtt_security import fatal_connect_error

__all__ = ["GaveUp", "Reconnect", "check_connection_options"]


def check_connection_options(
    *,
    port: object,
    client_id: str | None,
    reconnect_interval: float,
    max_reconnect_interval: float,
    keepalive: int,
    timeout: float,
    connect_timeout: float | None,
) -> None:
    """The connection options the source and the sink share, or :class:`ConfigError`
    naming the one that is wrong."""
    if not isinstance(port, int) or not 0 < port < 65536:
        raise ConfigError(f"port must be an integer in 1..65535, got {port!r}")
    if client_id is not None and not client_id:
        raise ConfigError("client_id must be None or a non-empty string")
    if not 0 < reconnect_interval <= max_reconnect_interval:
        raise ConfigError(
            "need 0 < reconnect_interval <= max_reconnect_interval, got "
            f"{reconnect_interval!r} and {max_reconnect_interval!r}"
        )
    if keepalive < 1 or timeout <= 0:
        raise ConfigError(f"need keepalive >= 1 and timeout > 0, got {keepalive!r}, {timeout!r}")
    if connect_timeout is not None and not connect_timeout > 0:
        raise ConfigError(f"connect_timeout must be None or > 0 s, got {connect_timeout!r}")


class GaveUp(Exception):
    """The loop stopped trying: :attr:`why`, in words; the last MQTT error is the cause."""

    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why


def _mqtt_error(raised: BaseException) -> aiomqtt.MqttError | None:
    """The MQTT error ``raised`` is or holds (a task group's), else None."""
    if isinstance(raised, aiomqtt.MqttError):
        return raised
    if isinstance(raised, BaseExceptionGroup):
        for inner in raised.exceptions:
            found = _mqtt_error(inner)
            if found is not None:
                return found
    return None


@dataclass
class Reconnect:
    """How one client reconnects: ``name`` for the log, the delays in seconds, the
    ``connected`` event the connection sets (cleared here when it is lost)."""

    name: str
    interval: float
    max_interval: float
    connect_timeout: float | None
    connected: asyncio.Event
    log: logging.Logger

    async def run(
        self,
        connection: Callable[[bool], Awaitable[None]],
        *,
        failed: Callable[[], None],
        pending: Callable[[], str] = lambda: "",
        keep_going: Callable[[], bool] = lambda: True,
    ) -> None:
        """Run ``connection(reconnecting)`` until it returns (a clean end) or
        ``keep_going()`` is false before an attempt; ``failed()`` counts each failed or
        lost connection, ``pending()`` adds to the log line (what is queued). Raises
        :class:`GaveUp`; any error that is not MQTT's passes through."""
        delay = self.interval
        attempt = 0
        ever_connected = False
        started = time.monotonic()
        while keep_going():
            attempt += 1
            try:
                await connection(ever_connected)
                return
            except (aiomqtt.MqttError, BaseExceptionGroup) as raised:
                exc = _mqtt_error(raised)
                if exc is None:
                    raise
                failed()
                if (why := fatal_connect_error(exc)) is not None:
                    self.connected.clear()
                    raise GaveUp(why) from exc
                if self.connected.is_set():
                    self.connected.clear()
                    ever_connected = True
                    delay = self.interval
                    attempt = 0
                    self.log.warning(
                        "%s: connection lost (%s)%s; reconnecting in %.2g s",
                        self.name, exc, pending(), delay,
                    )  # fmt: skip
                elif (
                    not ever_connected
                    and self.connect_timeout
                    and time.monotonic() - started > self.connect_timeout
                ):
                    why = f"no broker answered within connect_timeout={self.connect_timeout:g} s"
                    raise GaveUp(why) from exc
                else:
                    self.log.warning(
                        "%s: cannot connect (attempt %d: %s)%s; retrying in %.2g s",
                        self.name, attempt, exc, pending(), delay,
                    )  # fmt: skip
            await asyncio.sleep(delay)
            delay = min(delay * 2, self.max_interval)
