"""The MQTT source's packet reader: packet splitting by hand, then against Mosquitto, where
the reader must give what paho's own reading gives."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from test_mqtt import FAST, MARKERS, make_frame, publisher, run, take, unique

import streamrec.live.sources.mqtt as mqtt_source
from streamrec.events import Frame
from streamrec.live.codecs.frames import encode_binary_frame, encode_json_frame
from streamrec.live.mqtt_reader import PacketReader, ProtocolError, packet_bounds, publish_fields
from streamrec.live.sources.mqtt import MqttSource


def remaining_length(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n % 128, n // 128
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def publish_packet(topic: str, payload: bytes, retain: bool = False) -> bytes:
    """An MQTT 3.1.1 QoS 0 PUBLISH, written out from the standard (section 3.3)."""
    name = topic.encode()
    body = len(name).to_bytes(2, "big") + name + payload
    return bytes([0x30 | retain]) + remaining_length(len(body)) + body


@pytest.mark.parametrize("size", [0, 1, 120, 127, 128, 16_383, 16_384, 2_097_152])
def test_packet_bounds_over_every_length_width(size: int) -> None:
    packet = publish_packet("mocap/a/frame", b"x" * size)
    head = len(packet) - (2 + len("mocap/a/frame") + size)
    before = b"\xc0\x00"  # a PINGRESP ahead of it
    stream = before + packet + b"\x30"  # and the first byte of the next
    assert packet_bounds(stream, 0) == (2, 2)
    assert packet_bounds(stream, 2) == (2 + head, 2 + len(packet))
    body, end = 2 + head, 2 + len(packet)
    assert publish_fields(stream, body, end) == ("mocap/a/frame", b"x" * size)
    assert packet_bounds(stream, end) is None


def test_packet_bounds_none_at_every_cut() -> None:
    packet = publish_packet("t/é/frame", bytes(range(200)))
    for cut in range(len(packet)):
        assert packet_bounds(packet[:cut], 0) is None, cut
    body, end = packet_bounds(packet, 0) or (0, 0)
    assert publish_fields(packet, body, end) == ("t/é/frame", bytes(range(200)))


def test_malformed_lengths_and_topics_are_refused() -> None:
    with pytest.raises(ProtocolError, match="more than 4 bytes"):
        packet_bounds(b"\x30\xff\xff\xff\xff\x01", 0)
    with pytest.raises(ValueError, match="runs past"):
        publish_fields(b"\x30\x03\x00\x09a", 2, 5)
    with pytest.raises(ValueError, match="shorter"):
        publish_fields(b"\x30\x01\x00", 2, 3)
    with pytest.raises(UnicodeDecodeError):
        publish_fields(publish_packet("ok", b"")[:2] + b"\x00\x02\xff\xfe", 2, 6)


class FakePaho:
    """What the reader asks of paho: its socket, protocol and keepalive clock, and a
    ``loop_read`` that here keeps what it could read (``b""``: the connection ended)."""

    protocol = 4  # MQTT 3.1.1

    def __init__(self, sock: socket.socket) -> None:
        self._sock: Any = sock
        self._msgtime_mutex = threading.Lock()
        self._last_bytes_received = 0.0
        self.handed: list[bytes] = []

    def socket(self) -> Any:
        return self._sock

    def loop_read(self) -> None:
        data = b""
        while True:
            try:
                got = self._sock.recv(1 << 20)
            except BlockingIOError:
                break
            if not got:
                self.handed.append(data + b"<end>")
                return
            data += got
        self.handed.append(data)


def test_the_reader_splits_reads_hands_other_packets_to_paho_and_counts_bad_ones() -> None:
    ours, theirs = socket.socketpair()
    ours.setblocking(False)
    paho = FakePaho(ours)
    got: list[tuple[str, bytes, bool]] = []
    bad: list[str] = []
    again: list[Callable[[], None]] = []
    budget = [10]
    reader = PacketReader(paho, lambda t, p, r, _: got.append((t, p, r)), bad.append,
                          lambda: budget[0], again.append)  # fmt: skip
    assert paho.socket() is reader.fed  # paho now reads what the reader feeds it
    pingresp, suback = b"\xd0\x00", b"\x90\x03\x00\x01\x00"
    first, second = publish_packet("a/x/frame", b"one"), publish_packet("a/y/frame", b"2", True)
    broken = b"\x30\x04\x00\x09ab"  # its topic runs past its end
    theirs.sendall(suback + first + pingresp + broken + second[:4])
    reader.read()
    assert got == [("a/x/frame", b"one", False)]
    assert paho.handed == [suback, pingresp]  # each whole, fed alone
    assert len(bad) == 1 and "runs past" in bad[0]
    theirs.sendall(second[4:])
    reader.read()
    assert got[-1] == ("a/y/frame", b"2", True)  # (retained: the source ignores it)
    assert paho._last_bytes_received > 0
    budget[0] = 1  # one packet a call: the rest waits for its turn, scheduled
    theirs.sendall(first * 3)
    reader.read()
    assert len(got) == 3 and len(again) == 1
    again.pop()()
    again.pop()()
    assert len(got) == 5 and not again
    theirs.close()
    reader.read()
    assert paho.handed[-1] == b"<end>"


# -- against Mosquitto -------------------------------------------------------------------


@pytest.fixture
def broker(mosquitto: MosquittoBroker) -> Iterator[MosquittoBroker]:  # noqa: F811
    mosquitto.start()
    yield mosquitto
    mosquitto.start()


def sent_frames(sessions: int, per_session: int) -> list[Frame]:
    return [
        make_frame(i / 120, i, f"s{j}", seed=i * sessions + j)
        for i in range(per_session)
        for j in range(sessions)
    ]


def receive(
    broker: MosquittoBroker, frames: list[Frame], *, qos: int = 0, extra: Sequence[bytes] = ()
) -> tuple[list[Frame], dict[str, int]]:
    """Publish ``frames`` (binary, as fast as the publisher goes; ``extra`` raw payloads on
    session ``x`` after them) and take them from a source."""
    prefix = unique("r")

    async def main() -> tuple[list[Frame], dict[str, int]]:
        source = MqttSource(
            MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", qos=qos,
            queue_size=len(frames) + 16, **FAST,
        )  # fmt: skip
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            for frame in frames:
                await pub.publish(f"{prefix}/{frame.session}/frame", encode_binary_frame(frame),
                                  qos=qos)  # fmt: skip
            for payload in extra:
                await pub.publish(f"{prefix}/x/frame", payload, qos=qos)
            got = await take(source, len(frames) + 1, timeout=15.0)
        return got, source.stats.as_dict()

    return run(main(), timeout=30.0)


@pytest.mark.parametrize("fast", [True, False], ids=["reader", "paho"])
def test_the_reader_and_paho_give_the_same_frames(
    broker: MosquittoBroker, monkeypatch: pytest.MonkeyPatch, fast: bool
) -> None:
    readers: list[PacketReader] = []

    class Counted(PacketReader):
        def __init__(self, *args: Any) -> None:
            super().__init__(*args)
            readers.append(self)

    monkeypatch.setattr(mqtt_source, "PacketReader", Counted)
    if not fast:
        monkeypatch.setattr(mqtt_source, "can_read", lambda paho: False)
    frames = sent_frames(20, 150)  # 3,000 frames, 0.9 MB: many reads, packets cut between
    big = {"time": 0.5, "markers": {m: [0.1, 0.2, 0.3] for m in MARKERS}, "pad": "p" * 200_000}
    got, stats = receive(broker, frames, extra=[b"not a frame", json.dumps(big).encode()])
    assert (stats["received"], stats["accepted"], stats["malformed"]) == (3002, 3001, 1)
    assert [(f.session, f.frame) for f in got[:-1]] == [(f.session, f.frame) for f in frames]
    for g, f in zip(got, frames, strict=False):
        np.testing.assert_array_equal(g.positions, f.positions.astype(np.float32))
    assert got[-1].session == "x" and got[-1].time == 0.5
    assert all(g.received > 0 for g in got)
    assert len(readers) == (1 if fast else 0)


def test_qos1_deliveries_still_go_through_paho(broker: MosquittoBroker) -> None:
    frames = sent_frames(3, 40)
    got, stats = receive(broker, frames[:-1], qos=1, extra=[encode_binary_frame(frames[-1])])
    assert stats["accepted"] == len(frames)
    assert [f.frame for f in got] == [f.frame for f in frames]


def test_keepalive_holds_while_the_reader_reads(broker: MosquittoBroker) -> None:
    """paho still pings and reads the answers (they come through the reader), with frames
    flowing and with none: a connection whose keepalive failed would be reconnected."""
    prefix = unique("k")

    async def main() -> dict[str, int]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame",
                            keepalive=1, **FAST)  # fmt: skip
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            for i in range(120):  # 2.4 s of frames
                await pub.publish(f"{prefix}/a/frame", encode_binary_frame(make_frame(i / 50, i)))
                await asyncio.sleep(0.02)
            await asyncio.sleep(3.0)  # then 3 s of nothing: three keepalive periods
            last = make_frame(120 / 50, 120)  # (the frame's time goes on: no new take)
            await pub.publish(f"{prefix}/a/frame", encode_json_frame(last, MARKERS))
            got = await take(source, 121)
            assert got[-1].frame == 120 and source.connected
        return source.stats.as_dict()

    stats = run(main(), timeout=20.0)
    assert (stats["reconnects"], stats["accepted"]) == (0, 121)
