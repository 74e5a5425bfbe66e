"""The source contract (streamrec.testing.check_source) over the network sources, fed
through their real transports (UDP sockets, a Mosquitto broker, a NATS server, a fake
Motive speaking NatNet), and a source that breaks it failing it."""

# ruff: noqa: F811  (pytest fixtures imported from mqtt_broker / nats_server shadow their names)
from __future__ import annotations

import asyncio
import socket
import uuid
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from nats_server import NatsServer, nats_server  # noqa: F401

from streamrec.events import Frame
from streamrec.live.codecs.frames import encode_binary_frame, encode_json_frame
from streamrec.live.codecs.osc import make_codec
from streamrec.live.sources.base import QueueSource
from streamrec.live.urls import make_source
from streamrec.testing import check_source

MARKERS = ("a", "b", "c")


def udp_feed(layout: str) -> Any:
    codec = make_codec(layout, MARKERS)

    async def feed(source: Any, frames: Sequence[Frame]) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            for f in frames:
                session = None if f.session == "default" else f.session
                data = (
                    codec.encode(f.time, f.positions, session=session)  # type: ignore[call-arg]
                    if layout == "flat"
                    else codec.encode(f.time, f.positions, frame=f.frame, session=session)  # type: ignore[call-arg]
                )
                out.sendto(data, ("127.0.0.1", source.port))
                await asyncio.sleep(0.001)

    return feed


async def udp_garbage(source: Any) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        out.sendto(b"not osc", ("127.0.0.1", source.port))


@pytest.mark.parametrize("layout", ["flat", "markers", "qtm"])
def test_the_osc_source_keeps_the_contract(layout: str) -> None:
    check_source(lambda: make_source(f"osc://127.0.0.1:0?layout={layout}", MARKERS),
                 udp_feed(layout), len(MARKERS), garbage=udp_garbage,
                 atol=1e-6 if layout == "qtm" else 0.0)  # fmt: skip


@pytest.mark.parametrize("payload", ["json", "binary"])
def test_the_mqtt_source_keeps_the_contract(mosquitto: MosquittoBroker, payload: str) -> None:
    import aiomqtt

    root = f"contract{uuid.uuid4().hex[:6]}"

    async def feed(source: Any, frames: Sequence[Frame]) -> None:
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            for f in frames:
                body = (
                    encode_json_frame(f, MARKERS) if payload == "json" else encode_binary_frame(f)
                )
                await client.publish(f"{root}/{f.session}/frame", body, qos=1)

    async def garbage(source: Any) -> None:
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            await client.publish(f"{root}/p1/frame", b"\x00garbage", qos=1)

    url = f"mqtt://{mosquitto.host}:{mosquitto.port}/{root}/+/frame?qos=1"
    check_source(lambda: make_source(url, MARKERS), feed, len(MARKERS), garbage=garbage)


def test_the_nats_source_keeps_the_contract(nats_server: NatsServer) -> None:
    import nats

    root = f"contract{uuid.uuid4().hex[:6]}"

    async def feed(source: Any, frames: Sequence[Frame]) -> None:
        nc = await nats.connect(f"nats://{nats_server.url}")
        for f in frames:
            await nc.publish(f"{root}.{f.session}.frame", encode_binary_frame(f))
        await nc.flush()
        await nc.close()

    async def garbage(source: Any) -> None:
        nc = await nats.connect(f"nats://{nats_server.url}")
        await nc.publish(f"{root}.p1.frame", b"\x00garbage")
        await nc.flush()
        await nc.close()

    url = f"nats://{nats_server.url}/{root}.*.frame"
    check_source(lambda: make_source(url, MARKERS), feed, len(MARKERS), garbage=garbage)


def test_the_natnet_source_keeps_the_contract() -> None:
    """Through a fake Motive (``tests/fake_natnet.py``) over loopback UDP: each session a
    marker set, a frame of data per frame fed."""
    pytest.importorskip(
        "natnet", reason="natnet is not installed (pip install 'streamrec[natnet]')"
    )
    from fake_natnet import FakeMotive

    from streamrec.live.sources.natnet import NatNetSource

    class WithMotive(NatNetSource):
        """A NatNet source whose fake Motive starts and stops with it."""

        def __init__(self) -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", 0))
                data_port = int(s.getsockname()[1])
            blank = np.zeros((1, len(MARKERS), 3))
            self.motive = FakeMotive({"p1": (MARKERS, blank), "p2": (MARKERS, blank)}, 0.0,
                                     ("127.0.0.1", data_port))  # fmt: skip
            super().__init__(MARKERS, "127.0.0.1", 0, data_port=data_port, multicast=None,
                             local="127.0.0.1", connect_timeout=5.0)  # fmt: skip

        async def _open(self) -> None:
            self.port = await self.motive.start()
            await super()._open()

        async def _shutdown(self) -> None:
            await super()._shutdown()
            await self.motive.stop()

    async def feed(source: Any, frames: Sequence[Frame]) -> None:
        for f in frames:
            data = source.motive.frame_of(max(f.frame, 0), f.time, {f.session: f.positions})
            source.motive.send_raw(data)
            await asyncio.sleep(0.001)

    async def garbage(source: Any) -> None:
        source.motive.send_raw(b"\x07\x00\x10\x00" + b"\xff" * 16)

    check_source(WithMotive, feed, len(MARKERS), garbage=garbage)


def test_a_source_that_passes_late_frames_on_fails_the_check() -> None:
    """A source that hands on every frame, late ones too (no order checks)."""

    class Careless(QueueSource):
        port = 0

        async def _open(self) -> None:
            pass

        def _offer(self, frame: Frame, *, replay: bool = False) -> bool:
            self._stats.received += 1
            self._stats.accepted += 1
            assert self._queue is not None
            self._queue.put_nowait(frame)
            return True

    async def feed(source: Any, frames: Sequence[Frame]) -> None:
        for f in frames:
            source._offer(f)

    with pytest.raises(AssertionError, match="Careless: after a repeated and a late frame"):
        check_source(Careless, feed, len(MARKERS))
