"""``streamrec run --workers N``: worker processes on one OSC port (SO_REUSEPORT), their
events one stream to the sinks; real UDP sockets and real processes."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from test_pipeline import Data, ListSink, batch, key, make_data, over_osc

from streamrec.cli import main
from streamrec.osc_codec import FlatCodec
from streamrec.pipeline import PipelineStats, SessionStats
from streamrec.workers import merge_stats, run_workers


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def test_two_workers_give_each_session_what_one_recognizer_gives(data: Data) -> None:
    rec = data.take.frames(0, 1200)
    sink = ListSink()
    n_sessions = 6

    async def go() -> PipelineStats:
        stop = asyncio.Event()
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(run_workers(
            2, str(data.model_path), "osc://127.0.0.1:0", [sink], stop,
            on_ready=ready.set_result,
        ))  # fmt: skip
        port = await asyncio.wait_for(ready, 120)
        codec = FlatCodec(len(data.model.markers))
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n_sessions)]
        try:
            for s in senders:  # one sender socket per session: the kernel keeps it on a worker
                s.connect(("127.0.0.1", port))
            for i in range(rec.n_frames):
                for k, s in enumerate(senders):
                    s.send(codec.encode(float(rec.times[i]), rec.positions[i], session=f"p{k}"))
                if i % 5 == 0:  # paced: about 6 x 1000 frames/s
                    await asyncio.sleep(0.005)
        finally:
            for s in senders:
                s.close()
        await asyncio.sleep(1.0)
        stop.set()
        return await task

    stats = asyncio.run(asyncio.wait_for(go(), 240))
    assert stats.frames == n_sessions * rec.n_frames and stats.lost == 0, stats.summary()
    assert sorted(stats.sessions) == [f"p{k}" for k in range(n_sessions)]
    once = batch(data.model, over_osc(rec), rec.times)
    assert any(type(e).__name__ == "Detection" for e in once)
    for k in range(n_sessions):
        got = [e for s, e in sink.items if s == f"p{k}"]
        assert [key(e) for e in got] == [key(e) for e in once]
    ids = [e.id for _, e in sink.items if getattr(e, "id", "")]
    assert len(ids) == len(set(ids))  # the workers' event ids do not collide


def test_merged_stats_add_up() -> None:
    a, b = PipelineStats(frames=10, motions=2, busy=1.0), PipelineStats(frames=5, shed=3)
    a.sessions["x"] = SessionStats(frames=10, motions=2)
    b.sessions["y"] = SessionStats(frames=5, shed=3)
    a.source.received, b.source.received = 10, 8
    a.latency.add(0.001)
    b.latency.add(0.003)
    m = merge_stats([a, b])
    assert (m.frames, m.motions, m.shed, m.source.received) == (15, 2, 3, 18)
    assert sorted(m.sessions) == ["x", "y"] and m.sessions["y"].shed == 3
    assert m.latency.count == 2 and m.latency.max == pytest.approx(0.003)


def test_two_workers_split_mqtt_sessions_by_their_hash(
    data: Data,
    mosquitto: MosquittoBroker,  # noqa: F811
) -> None:
    import aiomqtt

    from streamrec.events import Frame
    from streamrec.frame_codec import encode_binary_frame
    from streamrec.sessions import shard_of

    rec = data.take.frames(0, 900)
    names = [f"m{k}" for k in range(6)]
    assert {shard_of(n, 2) for n in names} == {0, 1}  # both workers get sessions
    sink = ListSink()

    async def go() -> PipelineStats:
        stop = asyncio.Event()
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        url = f"mqtt://{mosquitto.host}:{mosquitto.port}/test-workers/+/frame?payload=binary"
        task = asyncio.create_task(
            run_workers(2, str(data.model_path), url, [sink], stop, on_ready=ready.set_result)
        )
        await asyncio.wait_for(ready, 120)
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as pub:
            for i in range(rec.n_frames):
                for name in names:
                    f = Frame(name, float(rec.times[i]), rec.positions[i], i)
                    await pub.publish(f"test-workers/{name}/frame", encode_binary_frame(f), qos=1)
        await asyncio.sleep(1.5)
        stop.set()
        return await task

    stats = asyncio.run(asyncio.wait_for(go(), 240))
    n = len(names) * rec.n_frames
    assert stats.frames == n and stats.source.received == n and stats.lost == 0
    once = batch(data.model, rec.positions.astype(np.float32).astype(np.float64), rec.times)
    for name in names:
        got = [e for s, e in sink.items if s == name]
        assert [key(e) for e in got] == [key(e) for e in once]


def test_workers_need_an_osc_source_and_no_record_sink(data: Data, capsys) -> None:
    model = str(data.model_path)
    take = str(data.take_path)
    assert main(["run", model, "--source", f"file:{take}", "--workers", "2"]) == 2
    assert "needs an osc://, mqtt:// or nats:// source" in capsys.readouterr().err
    assert main(["run", model, "--source", "osc://127.0.0.1:0", "--workers", "2",
                 "--sink", "record:/tmp/x.npz"]) == 2  # fmt: skip
    assert "record: sink" in capsys.readouterr().err
    assert main(["run", model, "--source", "osc://127.0.0.1:0", "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err
