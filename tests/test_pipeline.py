"""The live pipeline: real files, real UDP sockets and subprocesses, compared with the
batch recognizer on the same recording (streaming equals batch)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import aiomqtt
import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from pythonosc.osc_message import OscMessage

from streamrec.cli import main as cli_main
from streamrec.errors import ConfigError
from streamrec.events import Detection, Frame, Symbol
from streamrec.formats import write_recording
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import (
    LatencyHistogram,
    PipelineStats,
    PipelineStatus,
    run_pipeline,
    udp_drops,
)
from streamrec.live.sinks.base import event_json
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.sinks.osc import SessionOscSink
from streamrec.live.sources import OscSource, SourceStats
from streamrec.live.urls import make_sink, make_source, parse_sink, parse_source
from streamrec.model import Model
from streamrec.recognizer import Recognizer
from streamrec.recording import Recording
from streamrec.synth import synthesize_session
from streamrec.testing import ListSink
from streamrec.training.trainer import train

REPO = Path(__file__).resolve().parents[1]
EXERCISES = ["jumping_jack", "squat", "arm_circle"]
T = TypeVar("T")


def run(coro_fn: Callable[[], Awaitable[T]], timeout: float = 30.0) -> T:
    async def main() -> T:
        async with asyncio.timeout(timeout):
            return await coro_fn()

    return asyncio.run(main())


@dataclass(frozen=True)
class Data:
    model: Model
    model_path: Path
    take: Recording  # held back: a performer the model was not trained on
    take_path: Path
    other: Recording  # a second held-back take, for two sessions at once
    other_path: Path


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def make_data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    """A small model trained once on two short synthetic sessions, and two held-back takes."""
    folder = tmp_path_factory.mktemp("pipeline")
    takes = [synthesize_session(seed, exercises=EXERCISES, reps=(2, 2)) for seed in (1, 2)]
    model = train(takes)
    model_path = folder / "model.npz"
    model.save(model_path)
    take, _ = synthesize_session(3, exercises=EXERCISES, reps=(2, 2))
    other, _ = synthesize_session(4, exercises=EXERCISES[:2], reps=(2, 2))
    take_path, other_path = folder / "take.npz", folder / "other.npz"
    write_recording(take_path, take)
    write_recording(other_path, other)
    return Data(model, model_path, take, take_path, other, other_path)


def batch(model: Model, positions: np.ndarray, times: np.ndarray) -> list[Any]:
    """What the recognizer decides on a whole recording: ``update_block`` + ``flush``."""
    r = Recognizer(model)
    return r.update_block(positions, times) + r.flush()


def over_osc(rec: Recording) -> np.ndarray:
    """The positions as the flat OSC layout carries them (float32)."""
    return rec.positions.astype(np.float32).astype(np.float64)


def key(event: Any) -> tuple[Any, ...]:
    """What must be equal: label / symbol, start, end, score, part."""
    if isinstance(event, Detection):
        return ("motion", event.label, event.start, event.end, event.score, event.part)
    assert isinstance(event, Symbol)
    return ("segment", event.symbol, event.start, event.end, event.part)


def assert_same(got: list[Any], expected: list[Any]) -> None:
    assert [key(e) for e in got] == [key(e) for e in expected]
    assert got == expected  # every field, decision times and frames included
    assert any(isinstance(e, Detection) and e.part == "body" for e in expected)


def without_ids(objs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The JSON objects without their ``id``, after checking that each has its own
    ``RUN-N`` id, numbered in order within one run."""
    ids = [obj["id"] for obj in objs]
    runs = {i.rpartition("-")[0] for i in ids}
    numbers = [int(i.rpartition("-")[2]) for i in ids]
    assert len(runs) <= 1 and numbers == sorted(set(numbers)), ids
    return [{k: v for k, v in obj.items() if k != "id"} for obj in objs]


class ListSource:
    """Frames from a list (no checks, stamped ``received`` as they are taken),
    optionally pausing before some of them."""

    def __init__(self, frames: list[Frame], pauses: dict[int, float] | None = None) -> None:
        self.frames = frames
        self.pauses = pauses or {}
        self.stats = SourceStats()
        self._closed = False

    async def close(self) -> None:
        self._closed = True

    def __aiter__(self) -> AsyncIterator[Frame]:
        return self._gen()

    async def _gen(self) -> AsyncIterator[Frame]:
        for i, frame in enumerate(self.frames):
            if i in self.pauses:
                await asyncio.sleep(self.pauses[i])
            if self._closed:
                return
            self.stats.received += 1
            self.stats.accepted += 1
            await asyncio.sleep(0)
            # stamped on receipt, as a real source does
            yield Frame(
                frame.session, frame.time, frame.positions, frame.frame, time.perf_counter()
            )


def frames_of(rec: Recording, session: str = "default") -> list[Frame]:
    return [
        Frame(session, float(rec.times[i]), rec.positions[i].copy(), i, time.perf_counter())
        for i in range(rec.n_frames)
    ]


async def replay_tool(*args: str, stderr: int = asyncio.subprocess.DEVNULL) -> Any:
    """``python tools/replay ARGS`` as a subprocess (an asyncio Process)."""
    return await asyncio.create_subprocess_exec(
        sys.executable, "tools/replay", *args, cwd=REPO, stderr=stderr
    )


async def wait_received(source: Any, n: int, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while source.stats.received < n and time.monotonic() < deadline:
        await asyncio.sleep(0.01)


# -- streaming equals batch --------------------------------------------------------------


def test_file_source_gives_what_the_recognizer_gives(data: Data) -> None:
    sink = ListSink()

    async def main() -> PipelineStats:
        async with make_source(f"file:{data.take_path}?rate=fast", data.model.markers) as src:
            return await run_pipeline(data.model, src, [sink])

    stats = run(main)
    assert_same(sink.events(), batch(data.model, data.take.positions, data.take.times))
    assert {s for s, _ in sink.items} == {"default"} and sink.closed
    assert stats.frames == data.take.n_frames and stats.rejected == 0
    assert stats.source.received == data.take.n_frames and stats.source.lost == 0
    assert stats.events == len(sink.items) == stats.segments + stats.motions
    assert stats.sessions["default"].frames == data.take.n_frames
    assert stats.latency.count == data.take.n_frames
    assert stats.latency_p50 is not None and stats.latency_p99 is not None
    assert 0 < stats.latency_p50 <= stats.latency_p99 < 0.5
    assert stats.frame_cost is not None and stats.frame_cost < 2e-3
    assert "lost 0" in stats.summary()


def test_osc_from_the_replay_tool_gives_what_the_recognizer_gives(data: Data) -> None:
    sink = ListSink()
    n = data.take.n_frames

    async def main() -> tuple[PipelineStats, int, str]:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0, layout="flat") as source:
            pipeline = asyncio.create_task(run_pipeline(data.model, source, [sink], stop=stop))
            url = f"osc://127.0.0.1:{source.port}?layout=flat"
            proc = await replay_tool(
                str(data.take_path), "--to", url, "--rate", "20", stderr=asyncio.subprocess.PIPE
            )
            _, err = await proc.communicate()
            await wait_received(source, n)
            stop.set()
            stats = await pipeline
        assert proc.returncode is not None
        return stats, proc.returncode, err.decode()

    stats, code, err = run(main)
    assert code == 0, err
    assert stats.source.received == n and stats.source.lost == 0 and stats.frames == n
    assert_same(sink.events(), batch(data.model, over_osc(data.take), data.take.times))


def test_two_sessions_interleaved_over_osc_are_recognised_independently(data: Data) -> None:
    sink = ListSink()
    takes = {"alice": (data.take, data.take_path), "bob": (data.other, data.other_path)}
    n = sum(rec.n_frames for rec, _ in takes.values())

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0) as source:
            pipeline = asyncio.create_task(run_pipeline(data.model, source, [sink], stop=stop))
            url = f"osc://127.0.0.1:{source.port}"
            procs = [
                await replay_tool(str(path), "--to", url, "--rate", "20", "--session", name)
                for name, (_, path) in takes.items()
            ]
            codes = [await p.wait() for p in procs]
            assert codes == [0, 0]
            await wait_received(source, n)
            stop.set()
            return await pipeline

    stats = run(main)
    assert stats.source.received == n and stats.source.lost == 0
    assert set(stats.sessions) == {"alice", "bob"}
    # the frames really were interleaved: both sessions were live at the same time
    sessions = [s for s, e in sink.items if not isinstance(e, Detection)]
    first_bob, last_alice = sessions.index("bob"), len(sessions) - 1 - sessions[::-1].index("alice")
    assert first_bob < last_alice
    for name, (rec, _) in takes.items():
        assert stats.sessions[name].frames == rec.n_frames
        assert_same(sink.events(name), batch(data.model, over_osc(rec), rec.times))


def test_two_sessions_over_mqtt_binary_in_and_mqtt_out(
    data: Data,
    mosquitto: MosquittoBroker,  # noqa: F811
) -> None:
    """Replay tool -> Mosquitto (binary payloads, a topic per session) -> pipeline -> the
    same broker (``PREFIX/SESSION/motion``), as the URLs of ``streamrec run`` build them."""
    broker = f"{mosquitto.host}:{mosquitto.port}"
    takes = {"alice": (data.take, data.take_path), "bob": (data.other, data.other_path)}
    n = sum(rec.n_frames for rec, _ in takes.values())
    sink = ListSink()
    published: list[tuple[str, dict[str, Any]]] = []

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        source = make_source(
            f"mqtt://{broker}/test-pipeline/+/frame?payload=binary&qos=0", data.model.markers
        )
        out = make_sink(f"mqtt://{broker}?prefix=test-pipeline-out")
        to = f"mqtt://{broker}/test-pipeline"
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as watcher, source:
            await watcher.subscribe("test-pipeline-out/+/motion", qos=1)
            await source.wait_connected(5.0)
            pipeline = asyncio.create_task(run_pipeline(data.model, source, [sink, out], stop=stop))
            procs = [
                await replay_tool(
                    str(path), "--to", f"{to}/{name}/frame?payload=binary", "--rate", "20"
                )
                for name, (_, path) in takes.items()
            ]
            assert [await p.wait() for p in procs] == [0, 0]
            await wait_received(source, n)
            stop.set()
            stats = await pipeline  # the MQTT sink is closed: every motion acknowledged
            motions = sum(isinstance(e, Detection) for _, e in sink.items)
            async with asyncio.timeout(5):
                async for message in watcher.messages:
                    assert isinstance(message.payload, bytes)
                    published.append((message.topic.value, json.loads(message.payload)))
                    if len(published) == motions:
                        break
        return stats

    stats = run(main)
    assert stats.source.received == n and stats.source.lost == 0
    for name, (rec, _) in takes.items():
        expected = batch(data.model, rec.positions.astype(np.float32), rec.times)
        assert_same(sink.events(name), expected)
        mine = [obj for topic, obj in published if topic == f"test-pipeline-out/{name}/motion"]
        assert without_ids(mine) == [event_json(e) for e in expected if isinstance(e, Detection)]


def test_malformed_and_out_of_order_packets_mid_stream_are_counted_and_skipped(
    data: Data,
) -> None:
    """Garbage, a wrong-size frame, a duplicate and a late frame between real frames: the
    source counts and drops them, recognition goes on as if they never came."""
    rec = data.take
    codec = FlatCodec(len(data.model.markers))
    sent = [codec.encode(float(rec.times[i]), rec.positions[i]) for i in range(rec.n_frames)]
    junk = {
        400: [b"\x00garbage", b"/streamrec/frame\x00\x00\x00\x00,f\x00\x00\x00\x00\x00\x00"],
        900: [sent[899]],  # the same frame again: a duplicate
        1500: [sent[1490], codec.encode(0.5, rec.positions[0])[:-4]],  # late; truncated
    }
    sink = ListSink()

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0) as source:
            pipeline = asyncio.create_task(run_pipeline(data.model, source, [sink], stop=stop))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", source.port))
                t0 = time.perf_counter()
                for i, datagram in enumerate(sent):
                    for bad in junk.get(i, ()):
                        sock.send(bad)
                    sock.send(datagram)
                    if i % 20 == 19:  # about 20x real time
                        due = t0 + i / (rec.fps * 20)
                        await asyncio.sleep(max(0.0, due - time.perf_counter()))
            await wait_received(source, len(sent) + 5)
            stop.set()
            return await pipeline

    stats = run(main)
    src = stats.source
    assert (src.malformed, src.duplicate, src.out_of_order) == (3, 1, 1), src
    assert src.accepted == rec.n_frames and src.dropped == 0
    assert stats.frames == rec.n_frames and stats.rejected == 0
    assert_same(sink.events(), batch(data.model, over_osc(rec), rec.times))


def test_datagrams_the_kernel_drops_are_counted(data: Data) -> None:
    """A burst the event loop cannot read in time overflows a small socket buffer: the
    source never sees those datagrams, the pipeline reads the kernel's count (Linux)."""
    if udp_drops(0) is None and not Path("/proc/net/udp").exists():
        pytest.skip("the kernel's UDP drop counter is read from Linux's /proc/net/udp")
    rec = data.take.frames(0, 2000)
    codec = FlatCodec(len(data.model.markers))
    sent = [codec.encode(float(rec.times[i]), rec.positions[i]) for i in range(rec.n_frames)]

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0, receive_buffer=8192) as source:
            pipeline = asyncio.create_task(run_pipeline(data.model, source, [], stop=stop))
            await asyncio.sleep(0.05)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", source.port))
                for datagram in sent:  # without yielding: nobody reads meanwhile
                    sock.send(datagram)
            await asyncio.sleep(0.3)
            stop.set()
            return await pipeline

    stats = run(main)
    assert stats.kernel_drops is not None and stats.kernel_drops > 0
    assert stats.source.received + stats.kernel_drops == len(sent)
    assert stats.lost == stats.kernel_drops and f"kernel {stats.kernel_drops}" in stats.summary()


def test_frames_the_recognizer_cannot_take_are_rejected_and_recognition_resumes(
    data: Data, caplog: pytest.LogCaptureFixture
) -> None:
    rec = data.take
    frames = frames_of(rec)
    bad_time = Frame("default", float(rec.times[590]), rec.positions[591].copy())  # goes back
    bad_pos = Frame("default", float(rec.times[700]) + 1e-4, np.full((24, 3), np.inf))
    bad_shape = Frame("default", float(rec.times[800]) + 1e-4, np.zeros((3, 3)))
    far = rec.positions[900].copy()
    far[3] = [0.0, 3e4, 0.0]  # 30 km away: a corrupt packet or a unit mix-up
    bad_far = Frame("default", float(rec.times[900]) + 1e-4, far)
    stream = [*frames[:600], bad_time, *frames[600:701], bad_pos, *frames[701:801]]
    stream += [bad_shape, *frames[801:901], bad_far, *frames[901:]]
    sink = ListSink()

    async def main() -> PipelineStats:
        return await run_pipeline(data.model, ListSource(stream), [sink])

    stats = run(main)
    assert stats.rejected == 4 and stats.sessions["default"].rejected == 4
    assert stats.frames == rec.n_frames
    assert "does not increase" in caplog.text  # (the next ones: rate-limited)
    assert_same(sink.events(), batch(data.model, rec.positions, rec.times))


# -- end of stream, stop, idle sessions, failing sinks, status -------------------------------


def test_stop_flushes_pending_decisions_and_closes_the_sinks(data: Data) -> None:
    sink = ListSink()
    statuses: list[PipelineStatus] = []

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with make_source(f"file:{data.take_path}?rate=4", data.model.markers) as src:
            task = asyncio.create_task(
                run_pipeline(
                    data.model, src, [sink], stop=stop, status=statuses.append, status_interval=0.1
                )
            )
            await asyncio.sleep(1.5)  # about 6 s of the take
            stop.set()
            return await task

    stats = run(main)
    k = stats.frames
    assert 0 < k < data.take.n_frames and sink.closed
    expected = batch(data.model, data.take.positions[:k], data.take.times[:k])
    assert sink.events() == expected
    assert len(statuses) >= 5 and statuses[-1].frames <= k
    assert all(s.fps >= 0 for s in statuses) and max(s.fps for s in statuses) > 200
    assert "frames/s" in statuses[-1].line() and statuses[-1].sessions == 1


def test_a_silent_source_flushes_its_sessions_and_they_start_afresh(data: Data) -> None:
    rec = data.take
    frames = frames_of(rec.frames(0, 1200), "alice")
    later = [
        Frame("alice", f.time + 3.0, f.positions, f.frame, f.received)
        for f in frames_of(rec.frames(0, 1200))
    ]
    sink = ListSink()

    async def main() -> PipelineStats:
        source = ListSource(frames + later, pauses={len(frames): 0.6})
        return await run_pipeline(
            data.model, source, [sink], silence_flush=0.2, status_interval=0.05
        )

    stats = run(main)
    assert stats.sessions["alice"].recognizers == 2 and stats.restarts == 0
    first = batch(data.model, rec.positions[:1200], rec.times[:1200])
    second = batch(data.model, rec.positions[:1200], rec.times[:1200] + 3.0)
    assert [key(e) for e in sink.events()] == [key(e) for e in first + second]


def test_a_stall_of_the_whole_stream_flushes_nothing(data: Data) -> None:
    """A frozen broker: nothing arrives for a while, then the frames that waited, their
    times continuous. Shorter than ``silence_flush``, it changes nothing (an 8 s stall
    used to reset the recognizer mid-motion: 15 motions against 13 offline)."""
    rec = data.take
    frames = frames_of(rec, "alice")
    sink = ListSink()

    async def main() -> PipelineStats:
        source = ListSource(frames, pauses={1500: 0.8, 3000: 0.8})
        return await run_pipeline(
            data.model, source, [sink], idle_flush=0.2, silence_flush=5.0, status_interval=0.05
        )

    stats = run(main)
    assert stats.sessions["alice"].recognizers == 1
    assert_same(sink.events(), batch(data.model, rec.positions, rec.times))


def test_a_session_silent_while_others_go_on_is_flushed(data: Data) -> None:
    rec = data.take
    alice = frames_of(rec.frames(0, 1000), "alice")
    bob = frames_of(rec, "bob")
    # alice stops after 1000 frames; bob goes on for about half a second more
    mixed = [f for pair in zip(alice, bob[:1000], strict=True) for f in pair] + bob[1000:]
    pauses = {2000 + k: 0.02 for k in range(0, len(bob) - 1000, 60)}
    sink = ListSink()

    async def main() -> PipelineStats:
        source = ListSource(mixed, pauses=pauses)
        return await run_pipeline(data.model, source, [sink], idle_flush=0.2, status_interval=0.05)

    stats = run(main)
    assert stats.sessions["alice"].recognizers == 1
    # alice was flushed while bob went on: her last events were decided before his end
    alice_events = sink.events("alice")
    assert alice_events == batch(data.model, rec.positions[:1000], rec.times[:1000])
    order = [s for s, _ in sink.items]
    last_alice = max(i for i, s in enumerate(order) if s == "alice")
    assert any(s == "bob" for s in order[last_alice + 1 :])


def test_a_failing_sink_is_counted_and_the_others_get_everything(data: Data) -> None:
    class Broken:
        async def send(self, event: Any) -> None:  # takes no session
            raise OSError("disk full")

        async def aclose(self) -> None:
            pass

    good = ListSink()
    rec = data.take.frames(0, 1500)

    async def main() -> PipelineStats:
        return await run_pipeline(data.model, ListSource(frames_of(rec)), [Broken(), good])

    stats = run(main)
    assert stats.events == len(good.items) > 0
    assert stats.sink_failures == stats.events


def test_latency_histogram_quantiles_are_within_two_percent_above() -> None:
    rng = np.random.default_rng(0)
    values = np.exp(rng.normal(math.log(3e-4), 1.0, 20000))
    hist = LatencyHistogram()
    for v in values:
        hist.add(float(v))
    for q in (0.5, 0.9, 0.99):
        exact = float(np.quantile(values, q, method="inverted_cdf"))
        got = hist.quantile(q)
        assert got is not None and exact <= got <= exact * 1.0201
    assert hist.quantile(1.0) == hist.max == float(values.max())
    assert LatencyHistogram().quantile(0.5) is None
    with pytest.raises(ConfigError):
        hist.quantile(1.5)


# -- session-aware sinks ------------------------------------------------------------------


def test_jsonl_sink_lines_carry_the_session(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    d = Detection("squat", "body", 1.0, 2.5, 0.125, 3.0)

    async def main() -> None:
        async with SessionJsonlSink(path) as sink:
            await sink.send(d, "alice")
            await sink.send(d)

    run(main)
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines == [{**event_json(d), "session": "alice"}, {**event_json(d), "session": "default"}]


def test_osc_sink_addresses_carry_prefix_and_session() -> None:
    d = Detection("squat", "body", 1.0, 2.5, 0.125, 3.0)
    s = Symbol("l_wrist", 4, 0, 10, 0.0, 0.25, 0.1, False, 12)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        port = rx.getsockname()[1]

        async def main() -> None:
            sink = SessionOscSink("127.0.0.1", port, "/unity", events=("motion", "segment"))
            await sink.send(d, "alice")
            await sink.send(s)
            await sink.aclose()

        run(main)
        got = [OscMessage(rx.recv(1024)) for _ in range(2)]
    assert got[0].address == "/unity/alice/streamrec/motion"
    assert got[0].params[0] == "squat" and got[0].params[1:] == [1.0, 2.5, 0.125]
    assert got[1].address == "/unity/streamrec/segment"
    assert got[1].params == ["l_wrist", "l_wrist:4", 0.0, 0.25]


# -- URLs -----------------------------------------------------------------------------------


def test_source_urls() -> None:
    osc = parse_source("osc://127.0.0.1:9000?layout=qtm")
    assert (osc.scheme, osc.host, osc.port) == ("osc", "127.0.0.1", 9000)
    assert osc.options["layout"] == "qtm"
    assert parse_source("osc://0.0.0.0:0").options == {
        "layout": "flat", "address": "/streamrec/frame", "queue": "4096", "max_payload": "1048576",
    }  # fmt: skip
    assert parse_source("mqtt://h?max_payload=500").options["max_payload"] == "500"
    with pytest.raises(ConfigError, match="max_payload='0' is not a positive integer"):
        parse_source("osc://127.0.0.1:9000?max_payload=0")
    mqtt = parse_source("mqtt://broker.local/mocap/+/frame?payload=binary&queue=100")
    assert (mqtt.port, mqtt.path, mqtt.options["payload"], mqtt.options["queue"]) == (
        1883, "mocap/+/frame", "binary", "100",
    )  # fmt: skip
    assert parse_source("mqtt://h:1884").path == "mocap/+/frame"
    f = parse_source("file:takes/a b.csv?rate=fast&loop=1&session=p1&units=mm")
    assert (f.path, f.options["rate"], f.options["loop"], f.options["session"]) == (
        "takes/a b.csv", "fast", "1", "p1",
    )  # fmt: skip
    assert parse_source("file:///data/x.npz").path == "/data/x.npz"
    assert parse_source("file:x.npz").options["rate"] == "1"


def test_sink_urls() -> None:
    assert parse_sink("jsonl:-").path == "-"
    assert parse_sink("jsonl:out/e.jsonl?append=1").options["append"] == "1"
    assert parse_sink("osc://127.0.0.1:9001?prefix=/unity/events").options["prefix"] == (
        "/unity/events"
    )
    mqtt = parse_sink("mqtt://127.0.0.1?prefix=gym/floor1")
    assert (mqtt.port, mqtt.options["prefix"]) == (1883, "gym/floor1")


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("udp://127.0.0.1:9000", "unknown scheme 'udp'"),
        ("127.0.0.1:9000", "unknown scheme"),
        ("osc://127.0.0.1", "needs a port"),
        ("osc://:9000", "no host"),
        ("osc://127.0.0.1:x", "port 'x' is not a number"),
        ("osc://127.0.0.1:70000", "port '70000'"),
        ("osc://127.0.0.1:9000?layout=json", "layout='json' is not one of flat, markers, qtm"),
        ("osc://127.0.0.1:9000?payload=json", "unknown option 'payload'"),
        ("osc://127.0.0.1:9000?address=frame", "address='frame' is not a literal OSC address"),
        ("osc://127.0.0.1:9000?layout=qtm&address=/a", "fixed /qtm"),
        ("osc://127.0.0.1:9000/frames", "no path '/frames'"),
        ("osc://127.0.0.1:9000?queue=0", "queue='0' is not a positive integer"),
        ("osc://127.0.0.1:9000?layout=flat&layout=qtm", "'layout' given 2 times"),
        ("mqtt://127.0.0.1/mocap/a+/frame", "'+' must be a whole level"),
        ("mqtt://127.0.0.1/mocap/#/frame", "'#' must be a whole level, the last one"),
        ("mqtt://127.0.0.1?payload=xml", "payload='xml'"),
        ("file:", "no file"),
        ("file://take.csv", "'take.csv' would be a host; write file:take.csv"),
        ("file:take.csv?rate=-2", "rate='-2' is not a number >= 0 or 'fast'"),
        ("file:take.csv?loop=yes", "loop='yes' is not one of 0, 1"),
        ("file:take.csv?session=a/b", "session='a/b'"),
    ],
)
def test_bad_source_urls_name_the_bad_part(url: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_source(url)
    assert str(info.value).startswith(f"source URL {url!r}: ")
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("stdout", "unknown scheme '(none)'"),
        ("jsonl:", "no file"),
        ("jsonl:-?append=2", "append='2'"),
        ("osc://127.0.0.1:0", "port 0 is not a number in 1..65535"),
        ("osc://127.0.0.1", "needs a port"),
        ("osc://127.0.0.1:9001?prefix=unity", "prefix='unity' is not a literal OSC address"),
        ("osc://127.0.0.1:9001?session=1", "unknown option 'session'"),
        ("mqtt://127.0.0.1/events", "no path '/events'; use ?prefix="),
        ("mqtt://127.0.0.1?prefix=a/+", "prefix='a/+' is not MQTT topic levels"),
    ],
)
def test_bad_sink_urls_name_the_bad_part(url: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_sink(url)
    assert str(info.value).startswith(f"sink URL {url!r}: ")
    assert message in str(info.value)


def test_a_file_source_lacking_the_models_markers_names_the_file(
    data: Data, tmp_path: Path
) -> None:
    path = tmp_path / "few.npz"
    write_recording(path, data.take.select(data.model.markers[:3]))
    with pytest.raises(Exception, match=r"few\.npz.*has no marker"):
        make_source(f"file:{path}", data.model.markers)


# -- streamrec run ----------------------------------------------------------------------


def test_run_errors_exit_2_naming_the_problem(
    data: Data, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["run", str(tmp_path / "none.npz"), "--source", "osc://127.0.0.1:0"]) == 2
    assert "none.npz: no such model file" in capsys.readouterr().err
    model = str(data.model_path)
    assert cli_main(["run", model, "--source", "osc://127.0.0.1:x"]) == 2
    assert "port 'x' is not a number" in capsys.readouterr().err
    assert cli_main(["run", model, "--source", "osc://127.0.0.1:0", "--sink", "tcp://x:1"]) == 2
    assert "sink URL 'tcp://x:1': unknown scheme 'tcp'" in capsys.readouterr().err
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        assert cli_main(["run", model, "--source", f"osc://127.0.0.1:{port}"]) == 2
    assert "Address already in use" in capsys.readouterr().err
    assert cli_main(["run", model, "--source", f"file:{tmp_path / 'no.npz'}"]) == 2
    assert "no.npz" in capsys.readouterr().err
    bad_sink = f"jsonl:{tmp_path / 'no' / 'dir' / 'e.jsonl'}"
    src = f"file:{data.take_path}"
    assert cli_main(["run", model, "--source", src, "--sink", bad_sink]) == 2
    assert "e.jsonl: cannot write" in capsys.readouterr().err


def test_run_on_a_file_writes_every_event_as_json_lines(
    data: Data, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "events.jsonl"
    src = f"file:{data.take_path}?rate=0&session=p1"
    assert cli_main(["run", str(data.model_path), "--source", src, "--sink", f"jsonl:{out}"]) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    expected = batch(data.model, data.take.positions, data.take.times)
    assert without_ids(lines) == [{**event_json(e), "session": "p1"} for e in expected]
    err = capsys.readouterr().err
    assert f"{data.take.n_frames} frames from 1 session(s)" in err and "lost 0" in err


@pytest.mark.slow
def test_sigint_flushes_pending_decisions_and_exits_0(data: Data, tmp_path: Path) -> None:
    """``streamrec run`` on a file at real-time pace, interrupted after a few seconds: its
    JSON lines are what the recognizer decides on the frames it saw, flush included."""
    err_path, out_path = tmp_path / "err.txt", tmp_path / "out.jsonl"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with err_path.open("w") as err, out_path.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec.cli", "run", str(data.model_path),
             "--source", f"file:{data.take_path}?rate=2"],
            stdout=out, stderr=err, env=env,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 15
            while not out_path.stat().st_size and time.monotonic() < deadline:
                time.sleep(0.02)  # until the first event: the pipeline is running
            time.sleep(2.0)
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err_path.read_text()
    stderr = err_path.read_text()
    match = re.search(r"run: (\d+) frames from 1 session", stderr)
    assert match, stderr
    k = int(match.group(1))
    assert 0 < k < data.take.n_frames
    lines = [json.loads(x) for x in out_path.read_text().splitlines()]
    expected = batch(data.model, data.take.positions[:k], data.take.times[:k])
    assert without_ids(lines) == [{**event_json(e), "session": "default"} for e in expected]
    # the flush decided something the stream alone had not: the last lines come from it
    r = Recognizer(data.model)
    unflushed = r.update_block(data.take.positions[:k], data.take.times[:k])
    assert len(lines) > len(unflushed)


def test_record_sink_writes_the_frames_of_each_session_and_a_label_template(
    data: Data, tmp_path: Path
) -> None:
    from streamrec.formats import read_labels, read_recording, sidecar_path
    from streamrec.live.sinks.record import RecordSink

    rec, other = data.take, data.other
    stream = [f for pair in zip(frames_of(rec), frames_of(other, "p2"), strict=False)
              for f in pair]  # fmt: skip
    sink = RecordSink(tmp_path / "take.npz", data.model.markers, data.model.fps)

    async def main() -> PipelineStats:
        return await run_pipeline(data.model, ListSource(stream), [sink])

    stats = run(main)
    assert stats.frames == len(stream) == sink.frames
    assert set(sink.written) == {"default", "p2"}
    back = read_recording(tmp_path / "take.npz")
    np.testing.assert_array_equal(back.positions, rec.positions[: len(stream) // 2])
    np.testing.assert_array_equal(back.times, rec.times[: len(stream) // 2])
    assert back.markers == data.model.markers
    p2 = read_recording(tmp_path / "take.p2.npz")
    assert p2.n_frames == len(stream) // 2
    assert read_labels(sidecar_path(tmp_path / "take.npz")) == []


def test_run_records_a_live_take_that_trains_later(data: Data, tmp_path: Path) -> None:
    from streamrec.formats import read_recording, sidecar_path, write_labels
    from streamrec.synth import synthesize_session

    out = tmp_path / "live.csv"
    src = f"file:{data.take_path}?rate=0"
    assert cli_main(["run", str(data.model_path), "--source", src, "--sink", f"record:{out}",
                     "--sink", f"jsonl:{tmp_path / 'e.jsonl'}"]) == 0  # fmt: skip
    live = read_recording(out)
    np.testing.assert_allclose(live.positions, data.take.positions, atol=1e-9, equal_nan=True)
    _, labels = synthesize_session(3, exercises=EXERCISES, reps=(2, 2))  # the take's labels
    write_labels(sidecar_path(out), labels)
    assert cli_main(["train", str(out), "-o", str(tmp_path / "m.npz")]) == 0
    with pytest.raises(ConfigError, match=r"must end in \.npz or \.csv"):
        parse_sink("record:take.txt")


def test_no_segments_are_made_where_no_sink_wants_them(data: Data, tmp_path: Path) -> None:
    """A pipeline whose sinks want motions only runs its recognizers without the symbol
    chain: the same motions as with it, no segment made."""
    from streamrec.live.sinks import JsonlSink

    async def go(events: Any) -> tuple[PipelineStats, list[str]]:
        path = tmp_path / f"events-{events}.jsonl"
        sink = JsonlSink(path, events=events)
        stats = await run_pipeline(data.model, ListSource(frames_of(data.take)), [sink])
        return stats, path.read_text().splitlines()

    some, lines = run(lambda: go(("motion",)))
    every, _ = run(lambda: go(None))
    assert some.segments == 0 and every.segments > 0
    assert some.motions == every.motions > 0 and len(lines) == some.motions
