"""``streamrec run --workers N``: worker processes on one OSC port (SO_REUSEPORT), their
events one stream to the sinks; real UDP sockets and real processes."""

from __future__ import annotations

import asyncio
import dataclasses
import socket
from collections.abc import Awaitable, Callable

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from test_pipeline import Data, ListSink, batch, key, make_data, over_osc

from streamrec.cli import main
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import PipelineStats, SessionStats
from streamrec.live.workers import merge_stats, run_workers


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def run_fleet(
    n: int,
    model_path: str,
    url: str,
    feed: Callable[[int], Awaitable[None]],
    *,
    settle: float = 1.5,
    timeout: float = 240,
) -> tuple[PipelineStats, ListSink]:
    """``n`` workers on ``url``: once all listen, ``feed(port)`` sends the frames; after
    ``settle`` seconds the run is stopped. Its merged stats and what its sink got."""
    sink = ListSink()

    async def go() -> PipelineStats:
        stop = asyncio.Event()
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(
            run_workers(n, model_path, url, [sink], stop, on_ready=ready.set_result)
        )
        await feed(await asyncio.wait_for(ready, timeout / 2))
        await asyncio.sleep(settle)
        stop.set()
        return await task

    return asyncio.run(asyncio.wait_for(go(), timeout)), sink


def assert_each_session_as_one(
    stats: PipelineStats, sink: ListSink, data: Data, rec, names, positions: np.ndarray
) -> None:
    """Every frame of every session taken once, nothing lost, and each session's events
    what one recognizer gives on ``positions`` at ``rec``'s times."""
    n = len(names) * rec.n_frames
    assert stats.frames == n and stats.source.received == n and stats.lost == 0, stats.summary()
    once = batch(data.model, positions, rec.times)
    assert any(type(e).__name__ == "Detection" for e in once)
    for name in names:
        assert [key(e) for s, e in sink.items if s == name] == [key(e) for e in once]


@pytest.mark.slow
def test_two_workers_give_each_session_what_one_recognizer_gives(data: Data) -> None:
    rec = data.take.frames(0, 1200)
    names = [f"p{k}" for k in range(6)]

    async def feed(port: int) -> None:
        codec = FlatCodec(len(data.model.markers))
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in names]
        try:
            for s in senders:  # one sender socket per session: the kernel keeps it on a worker
                s.connect(("127.0.0.1", port))
            for i in range(rec.n_frames):
                for name, s in zip(names, senders, strict=True):
                    s.send(codec.encode(float(rec.times[i]), rec.positions[i], session=name))
                if i % 5 == 0:  # paced: about 6 x 1000 frames/s
                    await asyncio.sleep(0.005)
        finally:
            for s in senders:
                s.close()

    stats, sink = run_fleet(2, str(data.model_path), "osc://127.0.0.1:0", feed, settle=1.0)
    assert_each_session_as_one(stats, sink, data, rec, names, over_osc(rec))
    assert sorted(stats.sessions) == names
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
    # every int counter adds up (a new one needs no line in merge_stats), max_batch is a max
    ints = [f.name for f in dataclasses.fields(PipelineStats) if f.type in ("int", int)]
    one = [PipelineStats(**{n: k + 1 for k, n in enumerate(ints)}) for _ in range(3)]
    merged = merge_stats(one)
    for k, n in enumerate(ints):
        assert getattr(merged, n) == (k + 1) * (1 if n == "max_batch" else 3), n


@pytest.mark.slow
def test_two_workers_split_mqtt_sessions_by_their_hash(
    data: Data,
    mosquitto: MosquittoBroker,  # noqa: F811
) -> None:
    import aiomqtt

    from streamrec.events import Frame
    from streamrec.live.codecs.frames import encode_binary_frame
    from streamrec.live.sessions import shard_of

    rec = data.take.frames(0, 900)
    names = [f"m{k}" for k in range(6)]
    assert {shard_of(n, 2) for n in names} == {0, 1}  # both workers get sessions

    async def feed(_: int) -> None:
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as pub:
            for i in range(rec.n_frames):
                for name in names:
                    f = Frame(name, float(rec.times[i]), rec.positions[i], i)
                    await pub.publish(f"test-workers/{name}/frame", encode_binary_frame(f), qos=1)

    url = f"mqtt://{mosquitto.host}:{mosquitto.port}/test-workers/+/frame?payload=binary"
    stats, sink = run_fleet(2, str(data.model_path), url, feed)
    f32 = rec.positions.astype(np.float32).astype(np.float64)
    assert_each_session_as_one(stats, sink, data, rec, names, f32)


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


@pytest.mark.slow
def test_killing_the_parent_ends_its_workers(data: Data, tmp_path) -> None:
    """``run --workers 2`` killed with SIGKILL: its workers see the parent gone and end
    (they would otherwise go on, a fleet member nobody reads, holding the port)."""
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "run.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec", "run", str(data.model_path), "--source",
             "osc://127.0.0.1:0", "--workers", "2"],
            stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
    deadline = time.monotonic() + 120
    while b"2 workers reading" not in log.read_bytes():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.1)
    children = [int(p) for p in subprocess.run(
        ["pgrep", "-P", str(proc.pid)], capture_output=True, text=True
    ).stdout.split()]  # fmt: skip
    assert len(children) >= 2, children  # (the workers, and multiprocessing's tracker)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    deadline = time.monotonic() + 15
    alive = children
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [c for c in alive if _running(c)]
    assert not alive, f"workers {alive} outlived their parent"


def _running(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone too (nobody waits for it once the parent died)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
