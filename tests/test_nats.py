"""NATS in and out: ``nats://`` sources and sinks against a real ``nats-server``, sessions
split by ``?partition=K/N``."""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest
from nats_server import NatsServer, free_port, nats_cluster, nats_server  # noqa: F401
from test_pipeline import Data, ListSink, batch, key, make_data
from test_workers import assert_each_session_as_one, run_fleet

from streamrec.errors import SourceError
from streamrec.events import Frame
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sessions import shard_of
from streamrec.live.urls import make_sink, make_source

NAMES = ["n0", "n1", "n2", "n3", "n4"]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


async def publish(server: NatsServer, rec, names: list[str]) -> None:
    await publish_frames(server, rec, names, 0, rec.n_frames)


async def publish_frames(
    server: NatsServer,
    rec,
    names: list[str],
    a: int,
    b: int,
    rate: float | None = None,
    prefix: str = "test",
) -> None:
    """Frames ``a`` to ``b`` of every session on ``PREFIX.NAME.frame``: as fast as they
    go, or at ``rate`` times the recording's own pace."""
    import nats

    nc = await nats.connect(f"nats://{server.url}")
    t0, c0 = time.monotonic(), float(rec.times[a])
    for i in range(a, b):
        for name in names:
            f = Frame(name, float(rec.times[i]), rec.positions[i], i)
            await nc.publish(f"{prefix}.{name}.frame", encode_binary_frame(f))
        if rate is not None:
            await nc.flush()
            ahead = (float(rec.times[i]) - c0) / rate - (time.monotonic() - t0)
            if ahead > 0:
                await asyncio.sleep(ahead)
        elif i % 50 == 0:
            await nc.flush()
    await nc.flush()
    await nc.close()


def f32(rec) -> np.ndarray:
    return rec.positions.astype(np.float32).astype(np.float64)


def test_a_pipeline_reads_and_publishes_over_nats(data: Data, nats_server: NatsServer) -> None:  # noqa: F811
    import nats

    rec = data.take.frames(0, 900)
    sink = ListSink()
    got: list[tuple[str, dict]] = []

    async def go() -> PipelineStats:
        watcher = await nats.connect(f"nats://{nats_server.url}")

        async def keep(msg) -> None:
            got.append((msg.subject, json.loads(msg.data)))

        await watcher.subscribe("test-out.*.motion", cb=keep)
        out = make_sink(f"nats://{nats_server.url}?prefix=test-out")
        stop = asyncio.Event()
        source = make_source(f"nats://{nats_server.url}/test.*.frame", data.model.markers)
        async with source:
            task = asyncio.create_task(run_pipeline(data.model, source, [sink, out], stop=stop))
            await publish(nats_server, rec, NAMES[:2])
            while source.stats.received < 2 * rec.n_frames:
                await asyncio.sleep(0.05)
            stop.set()
            stats = await task
        await watcher.flush()
        await asyncio.sleep(0.2)
        await watcher.close()
        return stats

    stats = asyncio.run(asyncio.wait_for(go(), 120))
    assert stats.frames == 2 * rec.n_frames and stats.lost == 0
    once = batch(data.model, f32(rec), rec.times)
    for name in NAMES[:2]:
        assert [key(e) for s, e in sink.items if s == name] == [key(e) for e in once]
    motions = [e for s, e in sink.items if type(e).__name__ == "Detection"]
    assert motions and len(got) == len(motions)
    assert {subject for subject, _ in got} == {f"test-out.{n}.motion" for n in NAMES[:2]}
    assert all(obj["type"] == "motion" and obj["session"] in NAMES for _, obj in got)


def test_partitions_split_the_sessions_deterministically(
    data: Data,
    nats_server: NatsServer,  # noqa: F811
) -> None:
    rec = data.take.frames(0, 300)
    assert {shard_of(n, 2) for n in NAMES} == {0, 1}

    async def go() -> list:
        sources = [
            make_source(
                f"nats://{nats_server.url}/test.*.frame?partition={k}/2", data.model.markers
            )
            for k in range(2)
        ]
        async with sources[0], sources[1]:
            await publish(nats_server, rec, NAMES)
            total = len(NAMES) * rec.n_frames
            while sum(s.stats.accepted for s in sources) < total:
                await asyncio.sleep(0.05)
            frames = [[], []]
            for k, s in enumerate(sources):
                while s.pending:
                    frames[k].append(await anext(s))
        return [(s.stats, f) for s, f in zip(sources, frames, strict=True)]

    (a, fa), (b, fb) = asyncio.run(asyncio.wait_for(go(), 60))
    mine = [{f.session for f in fa}, {f.session for f in fb}]
    assert mine == [{n for n in NAMES if shard_of(n, 2) == k} for k in range(2)]
    assert a.foreign == b.accepted and b.foreign == a.accepted and a.lost == b.lost == 0


@pytest.mark.slow
def test_no_nats_server_is_a_clear_error(data: Data) -> None:
    pytest.importorskip("nats")
    port = free_port()

    async def go() -> None:
        async with make_source(f"nats://127.0.0.1:{port}/a.*.b?connect_timeout=2",
                               data.model.markers):  # fmt: skip
            pass

    with pytest.raises(SourceError, match="no NATS server answered"):
        asyncio.run(asyncio.wait_for(go(), 30))


@pytest.mark.slow
def test_workers_on_a_nats_source_take_a_partition_each(
    data: Data,
    nats_server: NatsServer,  # noqa: F811
) -> None:
    rec = data.take.frames(0, 600)

    async def feed(_: int) -> None:
        await publish(nats_server, rec, NAMES)

    url = f"nats://{nats_server.url}/test.*.frame?queue=65536"  # (holds every frame)
    stats, sink = run_fleet(2, str(data.model_path), url, feed)
    assert_each_session_as_one(stats, sink, data, rec, NAMES, f32(rec))


async def routed(cluster: list[NatsServer]) -> None:
    """Wait until a message published on the first node reaches a subscriber on the last."""
    import nats

    a = await nats.connect(f"nats://{cluster[0].url}")
    b = await nats.connect(f"nats://{cluster[-1].url}")
    got = asyncio.Event()

    async def mark(msg) -> None:
        got.set()

    await b.subscribe("route.check", cb=mark)
    await b.flush()
    for _ in range(100):
        await a.publish("route.check", b"x")
        await a.flush()
        try:
            await asyncio.wait_for(got.wait(), 0.1)
            break
        except TimeoutError:
            continue
    await a.close()
    await b.close()
    assert got.is_set(), "the cluster's routes did not form"


@pytest.mark.slow
def test_three_workers_on_a_three_node_cluster_give_one_process_events(
    data: Data,
    nats_cluster: list[NatsServer],  # noqa: F811
) -> None:
    """30 sessions published on one node of a 3-node cluster, read by 3 workers (each on
    any node of the URL's list, partition i/3): every session's events equal one
    recognizer's on the same frames."""
    rec = data.take.frames(0, 600)  # (300 frames held no motion: nothing was compared)
    names = [f"c{k:02d}" for k in range(30)]

    async def feed(_: int) -> None:
        await routed(nats_cluster)
        await asyncio.sleep(0.5)  # the workers' subscriptions reach every node
        await publish(nats_cluster[0], rec, names)

    # (published as fast as it goes: a queue that holds every frame, so that a slow or
    # busy machine delays the workers but never makes them drop)
    url = f"nats://{','.join(s.url for s in nats_cluster)}/test.*.frame?queue=65536"
    stats, sink = run_fleet(3, str(data.model_path), url, feed, settle=2.0, timeout=300)
    assert_each_session_as_one(stats, sink, data, rec, names, f32(rec))
