"""Reading a subscriber's MQTT 3.1.1 packets in bulk, QoS 0 PUBLISH without paho.

paho 2.2 reads each packet with three or more ``recv`` calls and builds a message, a
callback and a log line for it: 26 µs of a receiver's 39 µs per frame on a 2-core EPYC
(a profile of 60,000 frames from Mosquitto), more than the recognizer costs. A
receiver of 150 performers at 120 Hz cannot pay it, and a worker that reads every
session to keep its own pays it for all of them.

:class:`PacketReader` reads what the socket holds in one ``recv``, splits it into packets
(:func:`packet_bounds`), hands each QoS 0 PUBLISH to ``on_publish`` as ``(topic, payload,
retain, received)`` and every other packet (CONNACK, SUBACK, PINGRESP, QoS 1 and 2 PUBLISH, a
DISCONNECT) to paho, by feeding its bytes through :class:`FedSocket`, the socket paho
holds: paho's ``recv`` gets only bytes fed to it, so it sees whole packets and is never
left in the middle of one. paho keeps everything else (sending, keepalive, acks,
reconnecting through aiomqtt); the reader tells it when bytes arrived
(``_last_bytes_received``, what its keepalive watches), and acknowledges what it read at
once (``TCP_QUICKACK``).

MQTT 5 (properties, topic aliases) and TLS are left to paho (:func:`can_read`).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

from paho.mqtt.client import MQTTv5, time_func

__all__ = ["RECV_BYTES", "FedSocket", "PacketReader", "can_read", "packet_bounds"]

#: Bytes read from the socket at most per wake: about 200 frames of 24 markers.
RECV_BYTES = 1 << 16
_TYPE_AND_QOS = 0xF6  # a fixed header's packet type and QoS bits (DUP, RETAIN cleared)
_PUBLISH_QOS0 = 0x30
_RETAIN = 0x01
#: Acknowledge at once, not up to 40 ms later (Linux): a broker that keeps Nagle's
#: algorithm on (Mosquitto's default, ``set_tcp_nodelay false``) holds its next small
#: packet until the last is acknowledged. 50 x 120 Hz into one process, send -> event
#: p50 / p99 26 / 46 ms without, 1.9 / 13 ms with (OSC: 2.0 / 13 ms).
_QUICKACK: int | None = getattr(socket, "TCP_QUICKACK", None)


class ProtocolError(Exception):
    """Bytes that are not an MQTT packet (a remaining length of more than four bytes)."""


def packet_bounds(buf: bytes | bytearray, pos: int) -> tuple[int, int] | None:
    """Where the packet at ``buf[pos:]`` has its variable header and where it ends, or
    None while it is incomplete. :class:`ProtocolError` for a malformed length."""
    length, mult, i, end = 0, 1, pos + 1, len(buf)
    while True:
        if i >= end:
            return None
        byte = buf[i]
        length += (byte & 0x7F) * mult
        i += 1
        if not byte & 0x80:
            break
        mult *= 128
        if i - pos > 4:
            raise ProtocolError(f"a remaining length of more than 4 bytes at byte {pos}")
    return (i, i + length) if i + length <= end else None


def publish_fields(buf: bytes | bytearray, body: int, end: int) -> tuple[str, bytes]:
    """The topic and payload of the MQTT 3.1.1 QoS 0 PUBLISH whose variable header starts
    at ``body``; ValueError where the topic does not fit or is not UTF-8."""
    if end - body < 2:
        raise ValueError("a PUBLISH shorter than its topic length")
    topic_end = body + 2 + ((buf[body] << 8) | buf[body + 1])
    if topic_end > end:
        raise ValueError("a PUBLISH whose topic runs past its end")
    return bytes(buf[body + 2 : topic_end]).decode("utf-8"), bytes(buf[topic_end:end])


class FedSocket:
    """paho's socket while :class:`PacketReader` reads: ``recv`` returns only the bytes
    :meth:`feed` gave it (then would block, or says the connection ended as the real socket
    did); everything else is the real socket's."""

    def __init__(self, sock: socket.socket) -> None:
        self.real = sock
        self._fed = bytearray()
        self.ended = False
        self.error: OSError | None = None

    def feed(self, data: bytes | bytearray) -> None:
        self._fed += data

    def recv(self, bufsize: int) -> bytes:
        if self._fed:
            out = bytes(self._fed[:bufsize])
            del self._fed[:bufsize]
            return out
        if self.error is not None:
            raise self.error
        if self.ended:
            return b""
        raise BlockingIOError

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


def can_read(paho: Any) -> bool:
    """Whether ``paho``'s connection suits the reader: a plain socket, MQTT 3.1 or 3.1.1."""
    sock = paho.socket()
    return (
        isinstance(sock, socket.socket)
        and not hasattr(sock, "pending")
        and (paho.protocol != MQTTv5)
    )


class PacketReader:
    """Reads ``paho``'s socket for it (see the module's text).

    :meth:`read` is the socket's reader callback; ``budget()`` says how many packets one
    call may take. Packets already read beyond the budget wait in the buffer and
    ``again`` (the event loop's ``call_soon``) schedules their turn, since the socket will
    not say it is readable for them. A frame's receipt time is when it is taken from the
    buffer, as the OSC source's is when it takes a datagram from the socket's."""

    def __init__(
        self,
        paho: Any,
        on_publish: Callable[[str, bytes, bool, float], None],
        on_malformed: Callable[[str], None],
        budget: Callable[[], int],
        again: Callable[[Callable[[], None]], object],
    ) -> None:
        self.paho = paho
        self.sock: socket.socket = paho.socket()
        self.fed = FedSocket(self.sock)
        paho._sock = self.fed
        self._on_publish = on_publish
        self._on_malformed = on_malformed
        self._budget = budget
        self._again = again
        self._buf = bytearray()
        self._scheduled = False
        tcp = self.sock.family in (socket.AF_INET, socket.AF_INET6)  # (paho also has Unix)
        self._quickack = _QUICKACK if tcp else None

    def read(self) -> None:
        """Read what the socket holds and handle up to ``budget()`` packets."""
        self._fill()
        self._handle()

    def _handle(self) -> None:
        self._scheduled = False
        if self.paho.socket() is not self.fed:  # paho closed it, or connected anew
            return
        buf, pos, left = self._buf, 0, self._budget()
        try:
            while left > 0 and (bounds := packet_bounds(buf, pos)) is not None:
                body, end = bounds
                if buf[pos] & _TYPE_AND_QOS == _PUBLISH_QOS0:
                    self._publish(buf, pos, body, end)
                else:
                    self.fed.feed(buf[pos:end])
                    self.paho.loop_read()
                pos, left = end, left - 1
        except ProtocolError:  # paho reads it, fails and closes the connection
            self.fed.feed(buf[pos:])
            pos = len(buf)
            self.paho.loop_read()
        del buf[:pos]
        if self.fed.ended or self.fed.error is not None:
            self.fed.feed(buf)
            buf.clear()
            self.paho.loop_read()  # paho sees the end: the connection is lost
        elif left == 0 and buf and not self._scheduled and packet_bounds(buf, 0) is not None:
            self._scheduled = True
            self._again(self._handle)

    def _fill(self) -> None:
        if self.fed.ended or self.fed.error is not None:
            return
        try:
            chunk = self.sock.recv(RECV_BYTES)
            if self._quickack is not None:  # (again after each read: Linux drops it)
                self.sock.setsockopt(socket.IPPROTO_TCP, self._quickack, 1)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self.fed.error = exc
            return
        if not chunk:
            self.fed.ended = True
            return
        self._buf += chunk
        with self.paho._msgtime_mutex:
            self.paho._last_bytes_received = time_func()

    def _publish(self, buf: bytearray, pos: int, body: int, end: int) -> None:
        try:
            topic, payload = publish_fields(buf, body, end)
        except (ValueError, UnicodeDecodeError) as exc:
            self._on_malformed(str(exc))
            return
        self._on_publish(topic, payload, bool(buf[pos] & _RETAIN), time.perf_counter())
