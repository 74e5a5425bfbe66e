"""The sink contract (streamrec.testing.check_sink) over every sink, against real
receivers (a file, a UDP socket, a Mosquitto broker, a NATS server), and a sink that
breaks it failing it."""

# ruff: noqa: F811  (pytest fixtures imported from mqtt_broker / nats_server shadow their names)
from __future__ import annotations

import asyncio
import socket
import uuid
from pathlib import Path

import aiomqtt
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from nats_server import NatsServer, nats_server  # noqa: F401

from streamrec.live.sinks.base import Sink
from streamrec.live.urls import make_sink
from streamrec.testing import ListSink, acheck_sink, check_sink


def lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


@pytest.mark.parametrize("events", ["", "?events=motion,cancel"])
def test_the_jsonl_sink_keeps_the_contract(tmp_path: Path, events: str) -> None:
    path = tmp_path / "events.jsonl"
    check_sink(lambda: make_sink(f"jsonl:{path}{events}"), received=lambda: lines(path))


def test_the_osc_sink_keeps_the_contract() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    port = rx.getsockname()[1]
    got = [0]

    def received() -> int:
        while True:
            try:
                rx.recv(65536)
            except BlockingIOError:
                return got[0]
            got[0] += 1

    try:
        check_sink(lambda: make_sink(f"osc://127.0.0.1:{port}"), received=received)
    finally:
        rx.close()


def test_the_mqtt_sink_keeps_the_contract(mosquitto: MosquittoBroker) -> None:
    prefix = f"contract-{uuid.uuid4().hex[:6]}"

    async def main() -> None:
        got = [0]
        ready = asyncio.Event()

        async def subscriber() -> None:
            async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
                await client.subscribe(f"{prefix}/+/+", qos=1)
                ready.set()
                async for _ in client.messages:
                    got[0] += 1

        task = asyncio.create_task(subscriber())
        await asyncio.wait_for(ready.wait(), 10)
        try:
            url = f"mqtt://{mosquitto.host}:{mosquitto.port}?prefix={prefix}"
            await acheck_sink(lambda: make_sink(url), received=lambda: got[0], settle_s=5.0)
        finally:
            task.cancel()

    asyncio.run(asyncio.wait_for(main(), 60))


def test_the_nats_sink_keeps_the_contract(nats_server: NatsServer) -> None:
    import nats

    prefix = f"contract{uuid.uuid4().hex[:6]}"

    async def main() -> None:
        got = [0]
        nc = await nats.connect(f"nats://{nats_server.url}")

        async def count(_msg: object) -> None:
            got[0] += 1

        await nc.subscribe(f"{prefix}.>", cb=count)
        await nc.flush()
        try:
            url = f"nats://{nats_server.url}?prefix={prefix}"
            await acheck_sink(lambda: make_sink(url), received=lambda: got[0], settle_s=5.0)
        finally:
            await nc.drain()

    asyncio.run(asyncio.wait_for(main(), 60))


def test_a_sink_of_your_own_is_checked_too() -> None:
    check_sink(ListSink)


def test_a_sink_that_loses_events_fails_the_check(tmp_path: Path) -> None:
    """A sink that counts every event as sent but writes every second one only."""
    path = tmp_path / "half.jsonl"

    class Half(Sink):
        def __init__(self) -> None:
            super().__init__()
            self.n = 0

        async def _send(self, event: object, session: str) -> None:
            from streamrec.live.sinks.base import event_json

            event_json(event)  # (refuses what is no event)
            self.n += 1
            if self.n % 2:
                with path.open("a") as fh:
                    fh.write("{}\n")

    with pytest.raises(AssertionError, match="Half: the receiver got 5 of 10"):
        check_sink(Half, received=lambda: lines(path), settle_s=0.1)


def test_a_sink_that_accepts_anything_fails_the_check() -> None:
    class Lenient(ListSink):
        async def send(self, event: object, session: str = "default") -> None:
            self.items.append((session, event))

    with pytest.raises(AssertionError, match="Lenient: send\\(\\) after aclose\\(\\)"):
        check_sink(Lenient)
