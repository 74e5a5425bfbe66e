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
import socket
import ssl
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import aiomqtt

from streamrec.errors import ConfigError
from streamrec.live.mqtt_security import MqttSecurity, fatal_connect_error

__all__ = ["GaveUp", "Reconnect", "check_connection_options", "diagnose_port", "new_client"]

#: Seconds :func:`diagnose_port` gives a broker's port to show what it speaks.
PROBE_TIMEOUT = 1.0


def new_client(host: str, port: int, security: MqttSecurity, **options: Any) -> aiomqtt.Client:
    """An ``aiomqtt.Client`` for ``host:port`` with ``security``'s login and TLS that gives
    up a connection attempt as soon as the socket closes before the broker's CONNACK.

    (aiomqtt 2 ignores a disconnection before CONNACK and waits its whole ``timeout``:
    what a TLS port answering a plain client, or a broker refusing a TLS client without a
    certificate, looks like. paho's error line, such as ``tlsv13 alert certificate
    required``, becomes the attempt's error.)"""
    client = aiomqtt.Client(host, port, **security.client_options(), **options)
    paho = client._client
    on_disconnect = paho.on_disconnect
    errors: list[str] = []

    def on_log(_client: Any, _userdata: Any, level: int, text: str) -> None:
        if level == aiomqtt.client.mqtt.MQTT_LOG_ERR:
            errors.append(text)

    def lost_before_connack(*args: Any) -> None:
        if on_disconnect is not None:
            on_disconnect(*args)
        pending = client._connected
        if not pending.done():
            why = errors[-1] if errors else "closed"
            pending.set_exception(
                aiomqtt.MqttError(f"the connection closed before the broker answered ({why})")
            )

    paho.on_log = on_log
    paho.on_disconnect = lost_before_connack
    return client


def diagnose_port(host: str, port: int, tls: bool) -> str | None:
    """What a port that closed on us speaks, if it is not what we spoke: with ``tls``
    false, whether it completes a TLS handshake; with ``tls``, whether it answers a plain
    MQTT CONNECT. The mismatch in words (naming the scheme to use), or None."""
    try:
        with socket.create_connection((host, port), timeout=PROBE_TIMEOUT) as raw:
            raw.settimeout(PROBE_TIMEOUT)
            if not tls:
                probe = ssl.create_default_context()
                probe.check_hostname = False
                probe.verify_mode = ssl.CERT_NONE
                with probe.wrap_socket(raw, server_hostname=host):
                    return f"{host}:{port} speaks TLS, not plain MQTT: use mqtts://"
            # CONNECT, MQTT 3.1.1, clean session, keepalive 5 s, client id "probe"
            raw.sendall(b"\x10\x11\x00\x04MQTT\x04\x02\x00\x05\x00\x05probe")
            if raw.recv(1)[:1] == b"\x20":  # CONNACK
                return f"{host}:{port} speaks plain MQTT, not TLS: use mqtt://"
    except (OSError, ssl.SSLError):
        return None
    return None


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
    #: the broker's address and whether we speak TLS to it, to name a TLS mismatch
    address: tuple[str, int, bool] | None = None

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
                why = fatal_connect_error(exc)
                if why is None and not ever_connected and self.address is not None:
                    why = await asyncio.to_thread(diagnose_port, *self.address)
                if why is not None:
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
