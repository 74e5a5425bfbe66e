"""MQTT source and sink against a real Mosquitto broker (see ``mqtt_broker.py``)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import uuid
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any, TypedDict, TypeVar

import aiomqtt
import numpy as np
import pytest
from mqtt_broker import INSTALL_HINT, MosquittoBroker, free_port, mosquitto  # noqa: F401

from streamrec.errors import ConfigError, InputError, StreamrecError
from streamrec.events import Detection, Frame, Symbol
from streamrec.live.codecs.frames import encode_binary_frame, encode_json_frame
from streamrec.live.sinks.mqtt import MqttSink
from streamrec.live.sources.mqtt import MqttSource

T = TypeVar("T")


class Fast(TypedDict):
    reconnect_interval: float
    max_reconnect_interval: float


#: Reconnection settings that keep the tests quick.
FAST: Fast = {"reconnect_interval": 0.05, "max_reconnect_interval": 0.2}


def run(coro: Coroutine[Any, Any, T], timeout: float = 10.0) -> T:
    """Run ``coro`` on a fresh event loop, failing the test after ``timeout`` seconds."""

    async def bounded() -> T:
        async with asyncio.timeout(timeout):
            return await coro

    return asyncio.run(bounded())


@pytest.fixture
def broker(mosquitto: MosquittoBroker) -> Iterator[MosquittoBroker]:  # noqa: F811
    """The shared broker, running at the start and (whatever the test did) at the end."""
    mosquitto.start()
    yield mosquitto
    mosquitto.start()


def unique(prefix: str) -> str:
    return f"{prefix}{uuid.uuid4().hex[:8]}"


async def eventually(
    predicate: Callable[[], bool], timeout: float = 5.0, what: str = "condition"
) -> None:
    try:
        async with asyncio.timeout(timeout):
            while not predicate():
                await asyncio.sleep(0.01)
    except TimeoutError:
        raise AssertionError(f"{what} not reached within {timeout} s") from None


@contextlib.asynccontextmanager
async def subscriber(
    broker: MosquittoBroker, *topics: str, qos: int = 1
) -> AsyncIterator[asyncio.Queue[aiomqtt.Message]]:
    """A plain aiomqtt client subscribed to ``topics``; yields the queue of its messages."""
    queue: asyncio.Queue[aiomqtt.Message] = asyncio.Queue()
    async with aiomqtt.Client(broker.host, broker.port) as client:
        for topic in topics:
            await client.subscribe(topic, qos=qos)

        async def pump() -> None:
            async for message in client.messages:
                queue.put_nowait(message)

        task = asyncio.create_task(pump())
        try:
            yield queue
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


async def next_message(
    queue: asyncio.Queue[aiomqtt.Message], timeout: float = 5.0
) -> aiomqtt.Message:
    return await asyncio.wait_for(queue.get(), timeout)


async def retained(broker: MosquittoBroker, topic: str) -> dict[str, Any]:
    """The retained message on ``topic`` as a fresh subscriber sees it."""
    async with subscriber(broker, topic) as queue:
        message = await next_message(queue, 3.0)
        assert message.retain
        return json.loads(bytes(message.payload))


class TcpProxy:
    """A loopback TCP relay to the broker that a test can cut like a network failure.

    ``drop()`` aborts every relayed connection: the broker sees the client's socket close
    without an MQTT DISCONNECT (so it publishes the client's will), and the client sees
    its connection die. Between ``pause()`` and ``resume()`` connections are refused.
    """

    def __init__(self, target: MosquittoBroker) -> None:
        self.target = target
        self.host = "127.0.0.1"
        self.port = free_port()
        self._server: asyncio.Server | None = None
        self._transports: list[asyncio.WriteTransport] = []
        self._tasks: set[asyncio.Task[None]] = set()

    async def __aenter__(self) -> TcpProxy:
        await self.resume()
        return self

    async def __aexit__(self, *exc: object) -> None:
        server = self._server
        await self.pause()
        self.drop()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if server is not None:
            await server.wait_closed()

    async def pause(self) -> None:
        """Stop listening (new connections are refused); relayed ones carry on."""
        if self._server is not None:
            self._server.close()
            self._server = None

    async def resume(self) -> None:
        if self._server is None:
            self._server = await asyncio.start_server(self._handle, self.host, self.port)

    def drop(self) -> None:
        for transport in self._transports:
            transport.abort()
        self._transports.clear()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(self.target.host, self.target.port)
        except OSError:
            writer.transport.abort()
            return
        self._transports += [writer.transport, up_writer.transport]

        async def pump(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
            with contextlib.suppress(OSError, asyncio.CancelledError):
                while data := await src.read(65536):
                    dst.write(data)
                    await dst.drain()
            dst.transport.abort()

        for src, dst in ((reader, up_writer), (up_reader, writer)):
            task = asyncio.create_task(pump(src, dst))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)


# -- sink ---------------------------------------------------------------------------------

DETECTION = Detection("wave", "body", 1.25, 2.5, 0.125, 2.75, 75, 150)
SYMBOL = Symbol("l_wrist", 3, 10, 40, 0.1, 0.6666666, 1.5, False, 41)


def test_sink_publishes_motion_and_segment_qos1(broker: MosquittoBroker) -> None:
    prefix = unique("t")

    async def main() -> None:
        topics = (f"{prefix}/+/motion", f"{prefix}/+/segment", f"{prefix}/+/note")
        async with subscriber(broker, *topics) as queue:
            async with MqttSink(broker.host, broker.port, topic_prefix=prefix, **FAST) as sink:
                await sink.send(DETECTION, session="alice")
                await sink.send(SYMBOL, session="bob")
                await sink.send({"type": "note", "text": "dict events go to their type"})
                await sink.flush(5.0)
                assert (sink.stats.sent, sink.pending) == (3, 0)
            got = [await next_message(queue) for _ in range(3)]
        by_topic = {m.topic.value: m for m in got}
        assert set(by_topic) == {
            f"{prefix}/alice/motion",
            f"{prefix}/bob/segment",
            f"{prefix}/default/note",
        }
        motion, segment = by_topic[f"{prefix}/alice/motion"], by_topic[f"{prefix}/bob/segment"]
        assert json.loads(bytes(motion.payload)) == DETECTION.to_json()
        assert json.loads(bytes(segment.payload)) == SYMBOL.to_json()
        assert motion.qos == 1 and segment.qos == 1
        assert not motion.retain and not segment.retain

    run(main())


def test_sink_publishes_candidate_and_cancel_to_their_topics(broker: MosquittoBroker) -> None:
    from streamrec.events import Cancel, Candidate

    prefix = unique("t")
    events = [Candidate("wave", 1.25, 0.125, 0.5, 2.0), Cancel("wave", 1.25, 2.5)]

    async def main() -> None:
        async with subscriber(broker, f"{prefix}/+/candidate", f"{prefix}/+/cancel") as queue:
            async with MqttSink(broker.host, broker.port, topic_prefix=prefix, **FAST) as sink:
                for event in events:
                    await sink.send(event, session="alice")
                await sink.flush(5.0)
            got = [await next_message(queue) for _ in range(2)]
        by_topic = {m.topic.value: json.loads(bytes(m.payload)) for m in got}
        assert by_topic == {
            f"{prefix}/alice/candidate": events[0].to_json(),
            f"{prefix}/alice/cancel": events[1].to_json(),
        }

    run(main())


def test_sink_rejects_bad_session_and_event(broker: MosquittoBroker) -> None:
    async def main() -> None:
        async with MqttSink(broker.host, broker.port, topic_prefix=unique("t"), **FAST) as sink:
            with pytest.raises(InputError, match="session"):
                await sink.send(DETECTION, session="a/b")
            with pytest.raises(InputError, match="session"):
                await sink.send(DETECTION, session="+")
            with pytest.raises(InputError, match="cannot send str"):
                await sink.send("wave", session="a")  # type: ignore[arg-type]
            assert (sink.stats.failed, sink.pending) == (3, 0)
        with pytest.raises(StreamrecError, match="closed"):
            await sink.send(DETECTION)

    run(main())


def test_sink_status_online_while_running_offline_after_close(broker: MosquittoBroker) -> None:
    prefix = unique("t")

    async def main() -> None:
        async with MqttSink(broker.host, broker.port, topic_prefix=prefix, **FAST) as sink:
            await sink.wait_connected(5.0)
            status = await retained(broker, f"{prefix}/status")
            assert status["status"] == "online"
            assert status["pid"] == os.getpid()
            assert isinstance(status["version"], str)
        status = await retained(broker, f"{prefix}/status")
        assert status["status"] == "offline"

    run(main())


def test_sink_status_carries_the_losses_it_is_given(broker: MosquittoBroker) -> None:
    prefix = unique("t")

    async def main() -> None:
        async with (
            subscriber(broker, f"{prefix}/status") as queue,
            MqttSink(broker.host, broker.port, topic_prefix=prefix, **FAST) as sink,
        ):
            await sink.wait_connected(5.0)
            assert "losses" not in json.loads(bytes((await next_message(queue)).payload))
            sink.report({"malformed": 3, "unacknowledged": 0})
            sink.report({"malformed": 4, "unacknowledged": 0})  # within a second: one publish
            status = json.loads(bytes((await next_message(queue, 3.0)).payload))
            assert status["status"] == "online" and status["losses"]["malformed"] in (3, 4)
            if status["losses"]["malformed"] == 3:
                status = json.loads(bytes((await next_message(queue, 3.0)).payload))
            assert status["losses"] == {"malformed": 4, "unacknowledged": 0}
            assert status["events"]["sent"] == 0
        status = await retained(broker, f"{prefix}/status")
        assert status["status"] == "offline" and status["losses"]["malformed"] == 4

    run(main())


def test_sink_last_will_and_queued_events_when_connection_is_cut(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    """Cut the sink's TCP connection under it: the broker publishes the will (offline);
    events sent while it cannot reconnect are published once it can."""
    prefix = unique("t")
    caplog.set_level(logging.INFO, "streamrec.live.sinks.mqtt")

    async def main() -> None:
        async with (
            TcpProxy(broker) as proxy,
            subscriber(broker, f"{prefix}/#") as queue,
            MqttSink(proxy.host, proxy.port, topic_prefix=prefix, **FAST) as sink,
        ):
            await sink.wait_connected(5.0)
            first = json.loads(bytes((await next_message(queue)).payload))
            assert (first["status"], first["seq"]) == ("online", 1)

            await proxy.pause()
            proxy.drop()  # the socket closes without DISCONNECT
            will = await next_message(queue)
            assert will.topic.value == f"{prefix}/status"
            will_status = json.loads(bytes(will.payload))
            assert (will_status["status"], will_status["seq"]) == ("offline", 1)
            assert will_status["started"] == first["started"]
            await eventually(lambda: not sink.connected)
            await sink.send(DETECTION, session="s")  # queued while disconnected
            await eventually(lambda: sink.stats.connect_failures >= 2)  # it keeps trying
            assert sink.pending == 1

            await proxy.resume()
            online = json.loads(bytes((await next_message(queue)).payload))
            assert online["status"] == "online" and online["seq"] > will_status["seq"]
            motion = await next_message(queue)
            assert motion.topic.value == f"{prefix}/s/motion"
            assert json.loads(bytes(motion.payload)) == DETECTION.to_json()
            assert sink.stats.reconnects == 1
            await sink.flush(2.0)  # its PUBACK may reach the sink after the subscriber got it
            assert (sink.pending, sink.stats.sent) == (0, 1)

    run(main())
    assert any("connection lost" in r.message for r in caplog.records)
    assert any("reconnected" in r.message for r in caplog.records)


def test_sink_queue_overflow_is_counted_and_logged(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    async def main() -> MqttSink:
        port = free_port()  # nobody listens: the sink cannot connect
        async with MqttSink(
            "127.0.0.1", port, topic_prefix=unique("t"), queue_size=3, close_timeout=0.2, **FAST
        ) as sink:
            for i in range(5):
                await sink.send(DETECTION)
                assert (sink.pending, sink.stats.dropped) == (min(i + 1, 3), max(0, i - 2))
        return sink

    with caplog.at_level(logging.WARNING, "streamrec.live.sinks.mqtt"):
        sink = run(main())
    assert (sink.stats.dropped, sink.stats.unsent, sink.stats.sent) == (2, 3, 0)
    assert any("queue full" in r.message for r in caplog.records)
    assert any("never acknowledged" in r.message for r in caplog.records)


SINK_CHILD = """
import asyncio, sys
from streamrec.live.sinks.mqtt import MqttSink

async def main():
    async with MqttSink(sys.argv[1], int(sys.argv[2]), topic_prefix=sys.argv[3]) as sink:
        await sink.wait_connected(10)
        print("online", flush=True)
        await asyncio.sleep(60)

asyncio.run(main())
"""


def test_sink_last_will_when_process_is_killed(broker: MosquittoBroker) -> None:
    prefix = unique("t")

    async def main() -> None:
        async with subscriber(broker, f"{prefix}/status") as queue:
            child = await asyncio.create_subprocess_exec(
                sys.executable,
                "-c",
                SINK_CHILD,
                broker.host,
                str(broker.port),
                prefix,
                stdout=subprocess.PIPE,
            )
            try:
                assert child.stdout is not None
                assert await asyncio.wait_for(child.stdout.readline(), 10) == b"online\n"
                online = json.loads(bytes((await next_message(queue)).payload))
                assert online == {**online, "status": "online", "pid": child.pid}
                child.send_signal(signal.SIGKILL)
                offline = await next_message(queue)
                assert offline.retain is False  # delivered live, not as the retained copy
                assert json.loads(bytes(offline.payload))["status"] == "offline"
            finally:
                if child.returncode is None:
                    child.kill()
                await child.wait()
        assert (await retained(broker, f"{prefix}/status"))["status"] == "offline"

    run(main(), timeout=20)


def _client_binary(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} not found: {INSTALL_HINT}", pytrace=False)
    return found


def test_sink_events_received_by_mosquitto_sub(broker: MosquittoBroker) -> None:
    prefix = unique("t")
    mosquitto_sub = _client_binary("mosquitto_sub")

    async def main() -> list[str]:
        async with MqttSink(broker.host, broker.port, topic_prefix=prefix, **FAST) as sink:
            await sink.wait_connected(5.0)
            sub = await asyncio.create_subprocess_exec(
                mosquitto_sub,
                *("-h", broker.host, "-p", str(broker.port), "-q", "1", "-v"),
                *("-t", f"{prefix}/#", "-C", "3", "-W", "10"),
                stdout=subprocess.PIPE,
            )
            assert sub.stdout is not None
            # The retained status arrives first: from then on mosquitto_sub is subscribed.
            lines = [(await sub.stdout.readline()).decode()]
            await sink.send(DETECTION, session="s1")
            await sink.send(SYMBOL, session="s1")
            out, _ = await sub.communicate()
            assert sub.returncode == 0
            return lines + out.decode().splitlines()

    lines = run(main(), timeout=15)
    topics = [line.split(" ", 1)[0] for line in lines]
    payloads = [json.loads(line.split(" ", 1)[1]) for line in lines]
    assert topics == [f"{prefix}/status", f"{prefix}/s1/motion", f"{prefix}/s1/segment"]
    assert payloads[0]["status"] == "online"
    assert payloads[1:] == [DETECTION.to_json(), SYMBOL.to_json()]


# -- source -------------------------------------------------------------------------------

MARKERS = ("LASI", "RASI", "LWRI", "RWRI")


def make_frame(t: float, n: int = -1, session: str = "default", seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    pos = rng.normal(0.0, 0.5, (len(MARKERS), 3))
    pos[2] = np.nan  # LWRI missing
    return Frame(session, t, pos, n)


def assert_same_frame(got: Frame, sent: Frame, session: str, binary: bool = False) -> None:
    want = sent.positions.astype(np.float32).astype(np.float64) if binary else sent.positions
    assert got.session == session
    assert got.time == sent.time
    assert got.frame == sent.frame
    assert got.positions.shape == (len(MARKERS), 3)
    np.testing.assert_array_equal(got.positions, want)  # NaN == NaN here
    assert got.received > 0


@contextlib.asynccontextmanager
async def publisher(broker: MosquittoBroker) -> AsyncIterator[aiomqtt.Client]:
    async with aiomqtt.Client(broker.host, broker.port) as client:
        yield client


async def take(source: MqttSource, n: int, timeout: float = 5.0) -> list[Frame]:
    frames: list[Frame] = []
    async with asyncio.timeout(timeout):
        async for frame in source:
            frames.append(frame)
            if len(frames) == n:
                break
    return frames


def test_source_json_and_binary_frames_arrive_with_session_from_topic(
    broker: MosquittoBroker,
) -> None:
    prefix = unique("m")
    sent_json = make_frame(0.5, 30, seed=1)
    sent_binary = make_frame(0.5 + 1 / 60, 31, seed=2)
    sent_no_number = make_frame(0.55, seed=3)

    async def main() -> list[Frame]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            topic = f"{prefix}/alice/frame"
            await pub.publish(topic, encode_json_frame(sent_json, MARKERS), qos=1)
            await pub.publish(topic, encode_binary_frame(sent_binary), qos=1)
            await pub.publish(topic, encode_binary_frame(sent_no_number), qos=1)
            frames = await take(source, 3)
        assert source.stats.as_dict() == {
            **source.stats.as_dict(),
            "received": 3,
            "accepted": 3,
            "malformed": 0,
            "dropped": 0,
        }
        return frames

    got = run(main())
    assert_same_frame(got[0], sent_json, "alice")
    assert_same_frame(got[1], sent_binary, "alice", binary=True)
    assert_same_frame(got[2], sent_no_number, "alice", binary=True)
    assert got[2].frame == -1


def test_source_forced_payload_format(broker: MosquittoBroker) -> None:
    prefix = unique("m")

    async def main() -> MqttSource:
        source = MqttSource(
            MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", payload="json", **FAST
        )
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            await pub.publish(f"{prefix}/a/frame", encode_binary_frame(make_frame(1.0)), qos=1)
            await pub.publish(f"{prefix}/a/frame", encode_json_frame(make_frame(2.0), MARKERS))
            (frame,) = await take(source, 1)
            assert frame.time == 2.0
        return source

    source = run(main())
    assert (source.stats.malformed, source.stats.accepted) == (1, 1)


def test_source_keeps_interleaved_sessions_apart(broker: MosquittoBroker) -> None:
    prefix = unique("m")
    n = 25

    async def main() -> list[Frame]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            for i in range(n):
                for session in ("alice", "bob"):  # same times in both sessions
                    frame = make_frame(i / 100, i, seed=i + (1000 if session == "bob" else 0))
                    payload = encode_json_frame(frame, MARKERS)
                    await pub.publish(f"{prefix}/{session}/frame", payload, qos=1)
            frames = await take(source, 2 * n)
        stats = source.stats
        assert (stats.accepted, stats.duplicate, stats.out_of_order, stats.skipped) == (
            2 * n,
            0,
            0,
            0,
        )
        return frames

    frames = run(main())
    for session, offset in (("alice", 0), ("bob", 1000)):
        mine = [f for f in frames if f.session == session]
        assert [f.frame for f in mine] == list(range(n))
        for i, f in enumerate(mine):
            assert_same_frame(f, make_frame(i / 100, i, seed=i + offset), session)


def test_source_counts_malformed_unknown_duplicate_out_of_order_and_goes_on(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    prefix = unique("m")
    good = make_frame(1.0, 60)
    later = make_frame(2.0, 120)
    good_json = json.loads(encode_json_frame(good, MARKERS))
    bad_payloads = [
        b"not json at all",
        b"[1, 2, 3]",
        json.dumps({"frame": 1, "markers": {}}).encode(),  # no time
        b'{"time": NaN, "markers": {}}',
        json.dumps({"time": 0.5, "markers": {"LASI": [1.0, 2.0]}}).encode(),  # 2 coordinates
        json.dumps({"time": 0.5, "markers": {"LASI": "here"}}).encode(),
        json.dumps({"time": 0.5, "markers": [1, 2, 3]}).encode(),
        b"\xff\xfe\x00garbage",
        encode_binary_frame(Frame("x", 0.5, np.zeros((3, 3))))[:-1],  # truncated
        encode_binary_frame(Frame("x", 0.5, np.zeros((7, 3)))),  # 7 markers, model has 4
        encode_binary_frame(Frame("x", float("nan"), np.zeros((4, 3)))),  # NaN time
    ]
    with_unknown = {**good_json, "markers": {**good_json["markers"], "HEAD": [0, 0, 1.7]}}

    async def main() -> tuple[MqttSource, list[Frame]]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            topic = f"{prefix}/s/frame"
            for payload in bad_payloads:
                await pub.publish(topic, payload, qos=1)
            await pub.publish(topic, json.dumps(with_unknown), qos=1)
            await pub.publish(topic, encode_binary_frame(good), qos=1)  # duplicate time
            await pub.publish(topic, encode_json_frame(make_frame(0.9, 59), MARKERS), qos=1)
            await pub.publish(topic, encode_json_frame(later, MARKERS), qos=1)
            frames = await take(source, 2)
        return source, frames

    with caplog.at_level(logging.WARNING, "streamrec.live.sources.mqtt"):
        source, frames = run(main())
    assert_same_frame(frames[0], good, "s")
    assert_same_frame(frames[1], later, "s")
    stats = source.stats
    assert stats.malformed == len(bad_payloads)
    assert (stats.unknown_marker, stats.duplicate, stats.out_of_order) == (1, 1, 1)
    assert (stats.accepted, stats.dropped) == (2, 0)
    assert stats.skipped == 120 - 60 - 1  # frame numbers jumped from 60 to 120
    assert stats.received == len(bad_payloads) + 4
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "malformed" in messages and "HEAD" in messages
    assert "duplicate" in messages and "out-of-order" in messages
    # rate-limited: far fewer lines than malformed payloads
    assert sum("malformed" in r.getMessage() for r in caplog.records) < len(bad_payloads)


def test_source_ignores_retained_frames(broker: MosquittoBroker) -> None:
    prefix = unique("m")

    async def main() -> MqttSource:
        async with publisher(broker) as pub:
            stale = encode_json_frame(make_frame(5.0), MARKERS)
            await pub.publish(f"{prefix}/a/frame", stale, qos=1, retain=True)
            source = MqttSource(
                MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST
            )
            async with source:
                await source.wait_connected(5.0)
                await pub.publish(f"{prefix}/a/frame", encode_json_frame(make_frame(1.0), MARKERS))
                (frame,) = await take(source, 1)
                assert frame.time == 1.0
            await pub.publish(f"{prefix}/a/frame", b"", qos=1, retain=True)  # clear it
        return source

    source = run(main())
    assert (source.stats.ignored, source.stats.accepted) == (1, 1)


def test_source_reconnects_after_broker_restart(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    prefix = unique("m")
    caplog.set_level(logging.INFO, "streamrec.live.sources.mqtt")

    async def main() -> tuple[MqttSource, list[Frame]]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source:
            await source.wait_connected(5.0)
            async with publisher(broker) as pub:
                await pub.publish(f"{prefix}/a/frame", encode_json_frame(make_frame(1.0), MARKERS))
                before = await take(source, 1)
            await asyncio.to_thread(broker.restart)
            await eventually(lambda: source.stats.reconnects >= 1 and source.connected)
            async with publisher(broker) as pub:
                for i in range(3):
                    frame = make_frame(2.0 + i / 10, seed=i)
                    await pub.publish(f"{prefix}/a/frame", encode_json_frame(frame, MARKERS))
                after = await take(source, 3)
        return source, before + after

    source, frames = run(main())
    assert [f.time for f in frames] == [1.0, 2.0, 2.1, 2.2]
    assert source.stats.reconnects >= 1
    assert source.stats.connect_failures >= 1
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "connection lost" in messages and "reconnected" in messages


def test_source_waits_for_a_broker_that_is_down_at_start(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    prefix = unique("m")

    async def main() -> tuple[MqttSource, list[Frame]]:
        await asyncio.to_thread(broker.stop)
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source:
            await eventually(lambda: source.stats.connect_failures >= 3)
            assert not source.connected
            await asyncio.to_thread(broker.start)
            await source.wait_connected(5.0)
            async with publisher(broker) as pub:
                await pub.publish(f"{prefix}/a/frame", encode_json_frame(make_frame(1.0), MARKERS))
                frames = await take(source, 1)
        return source, frames

    with caplog.at_level(logging.WARNING, "streamrec.live.sources.mqtt"):
        source, frames = run(main())
    assert [f.time for f in frames] == [1.0]
    assert source.stats.reconnects == 0  # the first connection is not a reconnection
    attempts = [r.getMessage() for r in caplog.records if "cannot connect" in r.getMessage()]
    assert len(attempts) >= 3 and "attempt 1" in attempts[0] and "attempt 3" in attempts[2]


def test_source_queue_overflow_is_counted_and_logged(
    broker: MosquittoBroker, caplog: pytest.LogCaptureFixture
) -> None:
    prefix = unique("m")

    async def main() -> tuple[MqttSource, list[Frame]]:
        source = MqttSource(
            MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", queue_size=5, **FAST
        )
        async with source, publisher(broker) as pub:
            await source.wait_connected(5.0)
            for i in range(20):  # nobody consumes meanwhile
                frame = make_frame(i / 10, i)
                await pub.publish(f"{prefix}/a/frame", encode_json_frame(frame, MARKERS), qos=1)
            await eventually(lambda: source.stats.received == 20)
            await source.close()
            frames = [frame async for frame in source]  # the queued ones, then the end
        return source, frames

    with caplog.at_level(logging.WARNING, "streamrec.live.sources.mqtt"):
        source, frames = run(main())
    assert [f.frame for f in frames] == [0, 1, 2, 3, 4]
    assert (source.stats.accepted, source.stats.dropped) == (5, 15)
    assert any("queue full" in r.getMessage() for r in caplog.records)


def test_source_close_ends_iteration_and_cleans_up_tasks(broker: MosquittoBroker) -> None:
    async def main() -> None:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=unique("m") + "/+/f", **FAST)
        async with source:
            await source.wait_connected(5.0)

            async def consume() -> int:
                return len([frame async for frame in source])

            consumer = asyncio.create_task(consume())
            await asyncio.sleep(0.05)
            assert not consumer.done()
            await source.close()
            assert await asyncio.wait_for(consumer, 2.0) == 0
            assert not source.connected
        # a cancelled consumer leaves nothing behind either
        source = MqttSource(MARKERS, broker.host, broker.port, topic=unique("m") + "/+/f", **FAST)

        async def consume_forever() -> None:
            async with source:
                async for _ in source:
                    pass

        task = asyncio.create_task(consume_forever())
        await source.wait_connected(5.0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert source.closed
        await asyncio.sleep(0)
        assert asyncio.all_tasks() == {asyncio.current_task()}

    run(main())


def test_source_rejects_bad_settings() -> None:
    with pytest.raises(ConfigError, match="payload"):
        MqttSource(MARKERS, payload="xml")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="topic"):
        MqttSource(MARKERS, topic="mocap/#/frame")
    with pytest.raises(ConfigError, match="markers"):
        MqttSource([])
    with pytest.raises(ConfigError, match="reconnect_interval"):
        MqttSource(MARKERS, reconnect_interval=20.0)
    with pytest.raises(ConfigError, match="port"):
        MqttSource(MARKERS, port=70000)


def test_source_receives_frames_from_mosquitto_pub(broker: MosquittoBroker, tmp_path: Path) -> None:
    prefix = unique("m")
    mosquitto_pub = _client_binary("mosquitto_pub")
    sent_json = make_frame(3.0, 180, seed=7)
    sent_binary = make_frame(3.5, 210, seed=8)
    binary_file = tmp_path / "frame.bin"
    binary_file.write_bytes(encode_binary_frame(sent_binary))

    async def pub(*args: str) -> None:
        proc = await asyncio.create_subprocess_exec(
            mosquitto_pub, "-h", broker.host, "-p", str(broker.port), "-q", "1", *args
        )
        assert await proc.wait() == 0

    async def main() -> list[Frame]:
        source = MqttSource(MARKERS, broker.host, broker.port, topic=f"{prefix}/+/frame", **FAST)
        async with source:
            await source.wait_connected(5.0)
            await pub(
                "-t", f"{prefix}/cli/frame", "-m", encode_json_frame(sent_json, MARKERS).decode()
            )
            await pub("-t", f"{prefix}/cli/frame", "-f", str(binary_file))
            return await take(source, 2)

    got = run(main())
    assert_same_frame(got[0], sent_json, "cli")
    assert_same_frame(got[1], sent_binary, "cli", binary=True)
