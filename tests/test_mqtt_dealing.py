"""``run --workers`` over MQTT: the parent's dealer and a worker's source reading what it
deals, on real loopback UDP sockets (the run itself, on Mosquitto: tests/test_workers.py)."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Iterator

import numpy as np
import pytest

from streamrec.events import Frame
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.mqtt_dealing import MAX_RECORD, MqttDealer, decode_record, encode_record
from streamrec.live.sessions import shard_of
from streamrec.live.sources.mqtt import MqttSource

MARKERS = ("a", "b", "c")


@pytest.fixture
def sockets() -> Iterator[list[socket.socket]]:
    out = []
    for _ in range(2):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
        out.append(s)
    yield out
    for s in out:
        s.close()


def frame(session: str, i: int) -> Frame:
    pos = np.arange(9, dtype=np.float64).reshape(3, 3) / 10 + i
    return Frame(session, 0.01 * i, pos, i)


def test_a_record_holds_the_message_and_bad_ones_say_what_is_wrong() -> None:
    payload = bytes(range(256)) * 3
    rec = encode_record("mocap/ünï/frame", payload, True, 1234.5678901)
    assert decode_record(rec) == ("mocap/ünï/frame", payload, True, 1234.5678901)
    assert decode_record(encode_record("t", b"", False, 0.0)) == ("t", b"", False, 0.0)
    with pytest.raises(ValueError, match="5 bytes, shorter than a record's 11-byte head"):
        decode_record(rec[:5])
    with pytest.raises(ValueError, match="its topic of 17 bytes runs past its end \\(20 bytes\\)"):
        decode_record(rec[:20])
    bad = bytearray(encode_record("ab", b"x", False, 0.0))
    bad[11] = 0xFF
    with pytest.raises(ValueError, match="its topic is not UTF-8"):
        decode_record(bytes(bad))


def test_the_dealer_sends_each_session_to_its_worker_and_refuses_what_is_too_long(
    sockets: list[socket.socket],
) -> None:
    dealer = MqttDealer([s.getsockname() for s in sockets], 1, "MQTT test")
    names = [f"p{k}" for k in range(8)]
    assert {shard_of(n, 2) for n in names} == {0, 1}
    for n in names:
        dealer(f"mocap/{n}/frame", n.encode(), False, 1.0)
    got: list[set[str]] = [set(), set()]
    for k, s in enumerate(sockets):
        for _ in range(dealer.dealt[k]):
            topic, payload, _, _ = decode_record(s.recv(65536))
            assert payload.decode() in topic
            got[k].add(payload.decode())
    assert got == [{n for n in names if shard_of(n, 2) == k} for k in (0, 1)]
    assert sum(dealer.dealt) == len(names)
    # a topic without the session's level is the default session's
    assert dealer.worker_of("mocap") == shard_of("default", 2)
    # one datagram carries at most MAX_RECORD bytes: a longer message is refused, counted
    dealer("mocap/p0/frame", b"x" * MAX_RECORD, False, 1.0)
    assert dealer.too_long == 1 and sum(dealer.dealt) == len(names)
    dealer.close()


def test_a_worker_takes_dealt_records_as_the_messages_they_were(
    sockets: list[socket.socket],
) -> None:
    """Frames with the parent's receipt times; retained, malformed and badly named ones
    counted as the broker's would be; a gap in the frame numbers counted as skipped; and
    what waits in the socket at the stop is taken."""
    worker, parent = sockets
    sent: list[tuple[bytes, float]] = []
    for i in range(5):
        if i == 2:
            continue  # (a gap: frame 2 never dealt)
        sent.append((encode_record("mocap/s1/frame", encode_binary_frame(frame("s1", i)),
                                   False, 100.0 + i), 100.0 + i))  # fmt: skip
    sent.append((encode_record("mocap/s1/frame", encode_binary_frame(frame("s1", 9)), True,
                               200.0), 0.0))  # fmt: skip
    sent.append((b"\x01\x02", 0.0))
    sent.append((encode_record("mocap/bad name/frame", b"x", False, 0.0), 0.0))
    sent.append((encode_record("mocap/s1/frame", b"garbage", False, 0.0), 0.0))

    async def go() -> tuple[list[Frame], MqttSource]:
        src = MqttSource(MARKERS, topic="mocap/+/frame", payload="binary")
        src.use_socket(worker)
        frames: list[Frame] = []
        async with src:
            await src.wait_connected(2.0)
            for data, _ in sent[:2]:
                parent.sendto(data, worker.getsockname())
            for _ in range(2):
                frames.append(await asyncio.wait_for(anext(src), 2.0))
            for data, _ in sent[2:]:  # (these wait in the socket: the stop takes them)
                parent.sendto(data, worker.getsockname())
            await src.close()
            frames.extend([f async for f in src])
        return frames, src

    frames, src = asyncio.run(go())
    assert [f.frame for f in frames] == [0, 1, 3, 4]
    assert [f.received for f in frames] == [100.0, 101.0, 103.0, 104.0]
    np.testing.assert_allclose(frames[-1].positions, frame("s1", 4).positions, rtol=1e-6)
    st = src.stats
    assert (st.received, st.accepted, st.ignored, st.malformed) == (8, 4, 1, 3)
    assert st.skipped == 1
    assert st.reconnects == 0 and st.connect_failures == 0
    worker.settimeout(0.0)
    with pytest.raises(BlockingIOError):  # the parent owns it: still open, and drained
        worker.recv(65536)
