"""``streamrec run --workers N`` over MQTT: one subscription, its messages dealt by session.

The parent subscribes once (its own :class:`~streamrec.live.sources.mqtt.MqttSource`,
given an :class:`MqttDealer`) and sends each message as a *record* to the loopback UDP
socket of the worker its session hashes to (:func:`~streamrec.live.sessions.shard_of`),
as it deals OSC datagrams. Each worker's source reads its socket
(:meth:`~streamrec.live.sources.mqtt.MqttSource.use_socket`) and takes the records as
the messages they were: the same checks, counters and frames as one process. So the
broker sends each message once, not once to every worker, and a worker reads only its
own sessions' (each worker subscribing to everything cost the broker 25 % of a core at
150 x 120 Hz on two cores, and every worker read every message).

A record holds the receipt time (``time.perf_counter``: CLOCK_MONOTONIC, one clock for
every process of the machine, so a worker's latencies count the parent's hop), the
retain flag, the topic and the payload (:func:`encode_record`). A payload too long for
one datagram (:data:`MAX_RECORD`) is refused by the dealer, counted and logged
(``too_long``; one process takes payloads up to ``max_payload``). A record the worker's
socket cannot take (it is far behind) is lost there: the worker counts it, by the gap
in its session's frame numbers, with the broker's gaps (``skipped``), and the dealer
logs each send that failed (``unsent``).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
from collections.abc import Sequence

from streamrec.live.logs import RateLimitedLog
from streamrec.live.sessions import DEFAULT_SESSION, shard_of

__all__ = ["MAX_RECORD", "MqttDealer", "decode_record", "encode_record"]

log = logging.getLogger("streamrec.live.pipeline")

#: receipt time, retain flag, topic length (then the topic and the payload)
_HEAD = struct.Struct("<d?H")
#: The longest record a loopback datagram carries (IPv4's largest UDP payload).
MAX_RECORD = 65_507
#: Sessions whose worker is remembered (beyond it, each is hashed again).
_CACHE = 65_536


def encode_record(topic: str, payload: bytes | bytearray, retain: bool, received: float) -> bytes:
    """One message as the dealer sends it to a worker."""
    name = topic.encode("utf-8")
    return _HEAD.pack(received, retain, len(name)) + name + payload


def decode_record(data: bytes) -> tuple[str, bytes, bool, float]:
    """``(topic, payload, retain, received)`` of a record; ValueError, saying what is
    wrong, for bytes that are not one."""
    if len(data) < _HEAD.size:
        raise ValueError(f"{len(data)} bytes, shorter than a record's {_HEAD.size}-byte head")
    received, retain, n = _HEAD.unpack_from(data)
    end = _HEAD.size + n
    if end > len(data):
        raise ValueError(f"its topic of {n} bytes runs past its end ({len(data)} bytes)")
    try:
        topic = data[_HEAD.size : end].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"its topic is not UTF-8: {exc}") from None
    return topic, data[end:], retain, received


class MqttDealer:
    """The parent's side: each message of the run's subscription to the loopback socket
    (``targets``) of its session's worker; ``session_level``: the topic level naming the
    session (None: every message is ``default``'s)."""

    def __init__(
        self, targets: Sequence[tuple[str, int]], session_level: int | None, name: str
    ) -> None:
        from streamrec.live.sources.osc import RECEIVE_BUFFER

        self.targets = list(targets)
        self.session_level = session_level
        self.name = name
        self.dealt = [0] * len(self.targets)
        self.too_long = 0
        self.unsent = 0
        self._worker: dict[str, int] = {}
        self._log = RateLimitedLog(log)
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._out.setblocking(False)
        with contextlib.suppress(OSError):
            self._out.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, RECEIVE_BUFFER)

    def worker_of(self, topic: str) -> int:
        """The worker of a message's session."""
        session = DEFAULT_SESSION
        if self.session_level is not None:
            levels = topic.split("/")
            if self.session_level < len(levels):
                session = levels[self.session_level]
        k = self._worker.get(session)
        if k is None:
            k = shard_of(session, len(self.targets))
            if len(self._worker) < _CACHE:
                self._worker[session] = k
        return k

    def __call__(
        self, topic: str, payload: bytes | bytearray, retain: bool, received: float
    ) -> None:
        """Deal one message (never raises: it runs in the network callback)."""
        record = encode_record(topic, payload, retain, received)
        if len(record) > MAX_RECORD:
            self.too_long += 1
            self._log("too_long", logging.WARNING,
                      "%s: a payload of %d bytes on %s is too long to deal to a worker (at "
                      "most %d bytes with its topic; --workers 1 takes it): refused, %d so far",
                      self.name, len(payload), topic, MAX_RECORD - _HEAD.size,
                      self.too_long)  # fmt: skip
            return
        k = self.worker_of(topic)
        try:
            self._out.sendto(record, self.targets[k])
        except OSError as exc:  # (its socket full: the worker counts the gap)
            self.unsent += 1
            self._log("unsent", logging.WARNING,
                      "%s: worker %d's socket took no more (%s): %d messages lost so far, "
                      "counted by the worker as never arrived", self.name, k, exc,
                      self.unsent)  # fmt: skip
            return
        self.dealt[k] += 1

    def close(self) -> None:
        self._out.close()
