"""Soak: a live stream with hostile input interleaved, a broker killed and stopped, and a
flood of sessions; prints what held and what was lost, by cause.

    python bench/soak.py [--fuzz-every 4] [--rate 10] [--flood 5000] [--json OUT]

1. **OSC**: a held-back synthetic take (24 markers, 120 Hz) over UDP at ``--rate`` times
   real time, a fuzzed datagram (random bytes or a valid one mutated) after every
   ``--fuzz-every`` frames, one frame 1e5 s ahead a third of the way in and the sender's
   clock restarting from 0 at two thirds. Reported: packets by cause, restarts, the
   event loop's worst stall (a 10 ms ticker's overshoot), and whether the events equal
   the offline recognizer's on the frames that were accepted.
2. **MQTT**: the same stream as binary payloads through a Mosquitto started here, fuzzed
   payloads interleaved; the broker is killed (SIGKILL) and restarted after a third of
   the stream and frozen (SIGSTOP) for 3 s after two thirds. Events go to an MQTT sink on
   the same broker; a subscriber counts what arrives and drops duplicates by ``id``.
3. **Flood**: two waves of ``--flood`` sessions of one frame each over OSC into one
   pipeline (default ``max_sessions``): RSS before, after each wave, peak and after;
   sessions evicted. Flat memory: the second wave adds nothing.
4. **Workers** (``bench/soak_workers.py``): ``streamrec run`` itself, with one worker and
   with two side by side, through broker gaps, bad messages, sinks nobody reads, a broker
   killed, Ctrl-C to the group, a worker killed, a flood of sessions and an exposed port.

``--sections flood,osc,mqtt,workers`` picks some (default: all).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import aiomqtt
from bench_pipeline import start_mosquitto

from streamrec.events import Detection, Frame
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sinks.mqtt import MqttSink
from streamrec.live.sources import OscSource
from streamrec.live.sources.mqtt import MqttSource
from streamrec.model import Model
from streamrec.recognizer import Recognizer
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

EXERCISES = ["jumping_jack", "squat", "left_punch", "arm_circle"]


class Tap:
    """A source as the pipeline sees it, keeping every frame it hands over."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.frames: list[Frame] = []

    @property
    def stats(self) -> Any:
        return self.source.stats

    @property
    def pending(self) -> int:
        return int(self.source.pending)

    async def close(self) -> None:
        await self.source.close()

    def __aiter__(self) -> Tap:
        return self

    async def __anext__(self) -> Frame:
        frame = await anext(self.source)
        self.frames.append(frame)
        return frame


def accepted_offline(model: Model, frames: list[Frame]) -> list[Any]:
    """The offline recognizer on the frames the pipeline was given."""
    pos = np.stack([f.positions for f in frames])
    return offline(model, pos, np.array([f.time for f in frames]))


class ListSink:
    def __init__(self) -> None:
        self.events: list[Any] = []

    async def send(self, event: Any, session: str = "default") -> None:
        self.events.append(event)

    async def aclose(self) -> None:
        pass


def hostile_stream(take: Any) -> tuple[np.ndarray, np.ndarray]:
    """The take, one frame +1e5 s ahead at a third, the clock from 0 again at two thirds."""
    n = take.n_frames
    a, b = n // 3, 2 * n // 3
    times = take.times.copy()
    times[a] += 1e5
    times[b:] = take.times[b:] - take.times[b]
    return take.positions, times


def fuzz(rng: np.random.Generator, valid: bytes) -> bytes:
    if rng.random() < 0.5:
        return rng.bytes(int(rng.integers(0, 200)))
    data = bytearray(valid)
    for _ in range(int(rng.integers(1, 5))):
        i = int(rng.integers(0, len(data)))
        data[i] ^= 1 << int(rng.integers(0, 8))
    if rng.random() < 0.3:
        del data[int(rng.integers(0, len(data))) :]
    return bytes(data)


def offline(model: Model, positions: np.ndarray, times: np.ndarray) -> list[Any]:
    r = Recognizer(model)
    return [e for e in r.update_block(positions, times) + r.flush() if isinstance(e, Detection)]


async def ticker_lag(stop: asyncio.Event, out: list[float]) -> None:
    """The event loop's worst overshoot of a 10 ms sleep."""
    while not stop.is_set():
        t = time.perf_counter()
        await asyncio.sleep(0.01)
        out.append(time.perf_counter() - t - 0.01)


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


async def osc_soak(model: Model, take: Any, every: int, rate: float) -> dict[str, Any]:
    pos, times = hostile_stream(take)
    codec = FlatCodec(len(model.markers))
    rng = np.random.default_rng(0)
    sink, lag, done = ListSink(), [0.0], asyncio.Event()
    t0 = time.perf_counter()
    async with OscSource(model.markers, port=0) as source:
        stop = asyncio.Event()
        tap = Tap(source)
        task = asyncio.create_task(run_pipeline(model, tap, [sink], stop=stop))
        lag_task = asyncio.create_task(ticker_lag(done, lag))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.connect(("127.0.0.1", source.port))
            sent = fuzzed = 0
            start = time.perf_counter()
            for i in range(pos.shape[0]):
                valid = codec.encode(float(times[i]), pos[i])
                sock.send(valid)
                sent += 1
                if i % every == every - 1:
                    sock.send(fuzz(rng, valid))
                    fuzzed += 1
                if i % 20 == 19:
                    due = start + (take.times[i] - take.times[0]) / rate
                    await asyncio.sleep(max(0.0, due - time.perf_counter()))
        while source.stats.received < sent + fuzzed and time.perf_counter() - t0 < 60:
            await asyncio.sleep(0.01)
        stop.set()
        stats: PipelineStats = await task
        done.set()
        await lag_task
    intended = offline(model, pos.astype(np.float32).astype(np.float64), times)
    expected = accepted_offline(model, tap.frames)
    got = [e for e in sink.events if isinstance(e, Detection)]
    return {
        "frames_sent": sent, "fuzzed_sent": fuzzed, "source": stats.source.as_dict(),
        "frames": stats.frames, "rejected": stats.rejected, "restarts": stats.restarts,
        "motions": len(got), "equal_offline_on_accepted_frames": got == expected,
        "motions_of_the_clean_stream_offline": len(intended),
        "worst_loop_stall_ms": 1e3 * max(lag), "seconds": time.perf_counter() - t0,
    }  # fmt: skip


async def publish(port: int, payloads: list[tuple[str, bytes]], rate_s: float) -> int:
    """Publish QoS 0 (reconnecting on failure); the number handed to the broker."""
    n = 0
    while n < len(payloads):
        try:
            async with aiomqtt.Client("127.0.0.1", port, timeout=2) as pub:
                while n < len(payloads):
                    topic, data = payloads[n]
                    await pub.publish(topic, data, qos=0)
                    n += 1
                    if n % 20 == 0:
                        await asyncio.sleep(rate_s * 20)
        except aiomqtt.MqttError:
            await asyncio.sleep(0.2)
    return n


async def mqtt_soak(model: Model, take: Any, every: int, rate: float) -> dict[str, Any]:
    pos, times = hostile_stream(take)
    rng = np.random.default_rng(1)
    frames = [encode_binary_frame(Frame("p1", float(times[i]), pos[i], i))
              for i in range(pos.shape[0])]  # fmt: skip
    payloads: list[tuple[str, bytes]] = []
    for i, f in enumerate(frames):
        payloads.append(("mocap/p1/frame", f))
        if i % every == every - 1:
            payloads.append(("mocap/p1/frame", fuzz(rng, f)))
    third = len(payloads) // 3
    folder = Path(tempfile.mkdtemp(prefix="soak-"))
    broker, port = start_mosquitto(folder)
    received: dict[str, int] = {}
    listen = asyncio.Event()
    fast = {"reconnect_interval": 0.1, "max_reconnect_interval": 0.5}

    async def subscriber() -> None:
        while True:
            try:
                async with aiomqtt.Client("127.0.0.1", port, timeout=2) as sub:
                    await sub.subscribe("streamrec/+/motion", qos=1)
                    listen.set()
                    async for m in sub.messages:
                        key = json.loads(bytes(m.payload))["id"]  # type: ignore[arg-type]
                        received[key] = received.get(key, 0) + 1
            except aiomqtt.MqttError:
                await asyncio.sleep(0.2)

    sub_task = asyncio.create_task(subscriber())
    await asyncio.wait_for(listen.wait(), 10)
    t0 = time.perf_counter()
    source = MqttSource(model.markers, "127.0.0.1", port, **fast)  # type: ignore[arg-type]
    sink = MqttSink("127.0.0.1", port, **fast)  # type: ignore[arg-type]
    step = 1.0 / (120.0 * rate)
    try:
        async with source:
            await source.wait_connected(10)
            stop = asyncio.Event()
            tap = Tap(source)
            task = asyncio.create_task(run_pipeline(model, tap, [sink], stop=stop))
            n = await publish(port, payloads[:third], step)
            await asyncio.sleep(0.3)
            broker.send_signal(signal.SIGKILL)
            broker.wait()
            broker, _ = start_mosquitto(folder, port)
            await source.wait_connected(20)
            n += await publish(port, payloads[third : 2 * third], step)
            await asyncio.sleep(0.3)
            os.kill(broker.pid, signal.SIGSTOP)
            stall = asyncio.create_task(publish(port, payloads[2 * third :], step))
            await asyncio.sleep(3.0)
            os.kill(broker.pid, signal.SIGCONT)
            n += await stall
            await asyncio.sleep(1.5)
            stop.set()
            stats: PipelineStats = await task
        await asyncio.sleep(1.0)  # the subscriber takes the last events
    finally:
        sub_task.cancel()
        broker.kill()
    src = source.stats
    expected = accepted_offline(model, tap.frames)
    return {
        "payloads_published": n, "source": src.as_dict(), "frames": stats.frames,
        "restarts": stats.restarts, "recognizers": stats.sessions["p1"].recognizers,
        "motions": stats.motions, "offline_motions_on_accepted_frames": len(expected),
        "sink": sink.stats.as_dict(), "undelivered": stats.undelivered,
        "received_by_subscriber": len(received),
        "duplicates_dropped_by_id": sum(v - 1 for v in received.values()),
        "seconds": time.perf_counter() - t0,
    }  # fmt: skip


async def flood(model: Model, n: int) -> dict[str, Any]:
    """Two waves of ``n`` one-frame sessions: the second must not grow memory."""
    codec = FlatCodec(len(model.markers))
    still = np.zeros((len(model.markers), 3))
    before = rss_mb()
    peak = [before]
    done = asyncio.Event()

    async def sample() -> None:
        while not done.is_set():
            peak.append(rss_mb())
            await asyncio.sleep(0.05)

    waves = []
    async with OscSource(model.markers, port=0) as source:
        stop = asyncio.Event()
        task = asyncio.create_task(run_pipeline(model, source, [ListSink()], stop=stop))
        sampler = asyncio.create_task(sample())
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.connect(("127.0.0.1", source.port))
            for wave in range(2):
                for i in range(n):
                    sock.send(codec.encode(1.0, still, session=f"w{wave}s{i:05d}"))
                    if i % 50 == 49:
                        await asyncio.sleep(0.001)
                while source.stats.received < (wave + 1) * n or source.pending:
                    await asyncio.sleep(0.01)
                await asyncio.sleep(0.1)
                waves.append(rss_mb())
        stop.set()
        stats: PipelineStats = await task
        done.set()
        await sampler
    return {
        "sessions_sent": 2 * n, "frames": stats.frames, "evicted": stats.evicted,
        "session_counters_kept": len(stats.sessions), "rss_before_mb": before,
        "rss_after_wave_1_mb": waves[0], "rss_after_wave_2_mb": waves[1],
        "rss_peak_mb": max(peak), "rss_after_mb": rss_mb(), "lost": stats.lost,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--fuzz-every", type=int, default=4)
    ap.add_argument("--rate", type=float, default=10.0, help="times real time (default 10)")
    ap.add_argument("--flood", type=int, default=5000)
    ap.add_argument("--json", metavar="OUT")
    ap.add_argument("--sections", default="flood,osc,mqtt,workers")
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    print("training a model on 3 synthetic performers ...", flush=True)
    model = train([synthesize_session(s, exercises=EXERCISES, reps=(2, 3)) for s in range(3)])
    take, _ = synthesize_session(50, exercises=EXERCISES, reps=(2, 3))
    Recognizer(model).update_block(take.positions[:200], take.times[:200])  # compile first
    out: dict[str, Any] = {}
    if "flood" in sections:
        out["flood"] = asyncio.run(flood(model, args.flood))
        show("flood", out["flood"])
    if "osc" in sections:
        out["osc"] = asyncio.run(osc_soak(model, take, args.fuzz_every, args.rate))
        show("OSC", out["osc"])
    if "mqtt" in sections:
        out["mqtt"] = asyncio.run(mqtt_soak(model, take, args.fuzz_every, args.rate))
        show("MQTT", out["mqtt"])
    if "workers" in sections:
        from soak_workers import soak_workers

        out["workers"] = soak_workers()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=float) + "\n")


def show(name: str, r: dict[str, Any]) -> None:
    print(f"\n{name}:")
    for k, v in r.items():
        print(f"  {k:28s} {v:.1f}" if isinstance(v, float) else f"  {k:28s} {v}")


if __name__ == "__main__":
    main()
