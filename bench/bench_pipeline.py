"""The live pipeline under sustained load: many performers over OSC and MQTT, a real model.

    python bench/bench_pipeline.py [--sessions 50] [--hz 120] [--seconds 10] [--workers N]
                                   [--workers-transport osc,mqtt]
                                   [--model MODEL | --exercises a,b,c] [--transport osc,mqtt]
                                   [--json OUT]

1. A model: ``--model`` or one trained here on 4 synthetic sessions (all 17 exercises, or
   ``--exercises``). Its cost per frame is measured offline first, the peer of the
   pipeline's: ``Recognizer.update`` on the very frames the load will send, in its order,
   one recognizer per performer (mean, p99, max µs per frame).
2. Load: ``--sessions`` performers at ``--hz`` each (50 x 120 Hz = 6,000 frames/s), for
   ``--seconds``, from a sender in another process. Each performer plays a held-back
   synthetic session (24 markers; real motion, so the recognizer does real work) from
   its own offset. The receiving side is what ``streamrec run`` runs: one source, one
   :func:`~streamrec.live.pipeline.run_pipeline` with a recognizer per session, events as JSON
   lines to ``/dev/null``.

   * ``osc``: ``flat`` frames, one datagram each, the session as address prefix
     (``/p07/streamrec/frame``), into an :class:`~streamrec.live.sources.OscSource`;
   * ``mqtt``: binary payloads (``frame_codec``) on ``mocap/p07/frame`` (QoS 0) through a
     Mosquitto started here on a free port, into an ``MqttSource``.

   Reported: frames sent, received, processed, lost (sent - processed; where: source
   queue full, kernel socket drops, broker), throughput, latency from receipt to events
   out (``Frame.received`` -> events handed to the sinks) p50 / p99 / max, recognizer
   cost per frame, CPU of the receiver (and sender, broker) as a share of one core.
   Nothing is dropped silently: a source whose queue is full counts each frame it drops.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.events import Detection, Frame
from streamrec.formats import read_recording, write_recording
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import PipelineStats, PipelineStatus, run_pipeline
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.urls import make_source
from streamrec.model import Model
from streamrec.recognizer import Recognizer
from streamrec.synth import session_seed, synthesize_session
from streamrec.training.trainer import train

N_TAKES = 5  # distinct held-back recordings the performers play (from different offsets)


# -- the sender (a separate process) ----------------------------------------------------


def _streams(
    folder: Path, sessions: int, hz: float, seconds: float
) -> list[tuple[str, list[float], np.ndarray]]:
    """Per performer: session name, frame times (from 0), positions ``(n, 24, 3)``."""
    takes = [read_recording(folder / f"take_{k}.npz") for k in range(N_TAKES)]
    n = round(hz * seconds)
    out = []
    for i in range(sessions):
        rec = takes[i % len(takes)]
        start = (i * 397) % max(rec.n_frames - n, 1)
        idx = np.arange(start, start + n) % rec.n_frames
        times = [k / hz for k in range(n)]  # the capture clock: every frame, evenly spaced
        out.append((f"p{i:02d}", times, rec.positions[idx]))
    return out


def _remaining_length(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n % 128, n // 128
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _publish(topic: bytes, payload: bytes) -> bytes:
    """An MQTT 3.1.1 PUBLISH, QoS 0, as written on the wire."""
    body = len(topic).to_bytes(2, "big") + topic + payload
    return b"\x30" + _remaining_length(len(body)) + body


def sender_main(
    transport: str, target: str, folder: str, sessions: int, hz: float, s: float
) -> None:
    streams = _streams(Path(folder), sessions, hz, s)
    n = len(streams[0][1])
    if transport == "osc":
        codec = FlatCodec(streams[0][2].shape[1])
        packets = [
            [codec.encode(t[k], pos[k], session=name) for name, t, pos in streams] for k in range(n)
        ]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        host, port = target.rsplit(":", 1)
        sock.connect((host, int(port)))

        def send(k: int, j: int) -> None:
            sock.send(packets[k][j])

        def flush() -> None:
            pass

        def close() -> None:
            sock.close()

    else:
        # A capture system's bridge writes its frames as they come, without a client library
        # in between: each PUBLISH (QoS 0) is built here beforehand and written on a plain
        # socket, as the OSC sender writes its packets (paho's publish costs 30 µs of CPU a
        # message on the 2-core EPYC: 55 % of a core at 18,000 frames/s).
        topics = [f"mocap/{name}/frame".encode() for name, _, _ in streams]
        packets = [
            [_publish(topics[j], encode_binary_frame(Frame(name, t[k], pos[k], k)))
             for j, (name, t, pos) in enumerate(streams)]
            for k in range(n)
        ]  # fmt: skip
        host, port = target.rsplit(":", 1)
        sock = socket.create_connection((host, int(port)))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client_id = f"bench-{os.getpid()}".encode()
        connect = b"\x00\x04MQTT\x04\x02\x00\x3c" + len(client_id).to_bytes(2, "big") + client_id
        sock.sendall(b"\x10" + _remaining_length(len(connect)) + connect)
        if sock.recv(4)[:1] != b"\x20":  # CONNACK
            raise SystemExit("the broker did not answer CONNECT")

        pending: list[bytes] = []

        def send(k: int, j: int) -> None:  # (what is due goes out in one write, as TCP would)
            pending.append(packets[k][j])
            if len(pending) >= 64:
                flush()

        def flush() -> None:
            sock.sendall(b"".join(pending))
            pending.clear()

        def close() -> None:
            sock.sendall(b"\xe0\x00")  # DISCONNECT
            sock.close()

    print("ready", flush=True)
    sys.stdin.readline()  # go
    ready = resource.getrusage(resource.RUSAGE_SELF)  # (what the sending costs, from here)
    sent = 0
    period = 1.0 / hz
    t0 = time.perf_counter() + 0.05
    for k in range(n):
        for j in range(len(streams)):
            due = t0 + (k + j / len(streams)) * period  # performers spread over a period
            wait = due - time.perf_counter()
            if wait > 5e-4:
                flush()
                time.sleep(wait)
            send(k, j)
            sent += 1
    flush()
    close()
    ru = resource.getrusage(resource.RUSAGE_SELF)
    wall = time.perf_counter() - t0
    cpu = ru.ru_utime + ru.ru_stime - ready.ru_utime - ready.ru_stime
    print(json.dumps({"sent": sent, "cpu": cpu, "wall": wall, "t0": t0}), flush=True)


async def start_sender(script: str, *args: str) -> asyncio.subprocess.Process:
    """``script --sender ARGS`` in another process, once it says it is ready."""
    sender = await asyncio.create_subprocess_exec(
        sys.executable, script, "--sender", *args,
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert sender.stdin is not None and sender.stdout is not None
    assert (await sender.stdout.readline()).strip() == b"ready"
    return sender


async def run_sender(sender: asyncio.subprocess.Process) -> dict[str, Any]:
    """Tell a ready sender to go; its report (``sent``, ``cpu``, ``wall``) once it ends."""
    assert sender.stdin is not None
    sender.stdin.write(b"go\n")
    await sender.stdin.drain()
    out, _ = await sender.communicate()
    return dict(json.loads(out.decode().strip().splitlines()[-1]))


# -- a broker -----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_mosquitto(folder: Path, port: int = 0) -> tuple[subprocess.Popen[bytes], int]:
    """A Mosquitto on ``port`` (0: a free one), once it accepts connections."""
    binary = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    if not os.access(binary, os.X_OK):
        raise SystemExit("mosquitto not found (apt-get install mosquitto)")
    port = port or free_port()
    conf = folder / "mosquitto.conf"
    conf.write_text(
        f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
        "log_dest stderr\nlog_type error\nlog_type warning\n"
    )
    proc = subprocess.Popen([binary, "-c", str(conf)], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return proc, port
        except OSError:
            if time.monotonic() > deadline or proc.poll() is not None:
                proc.kill()
                raise SystemExit("mosquitto did not start") from None
            time.sleep(0.02)


def proc_cpu(pid: int) -> float | None:
    """utime + stime of process ``pid`` in seconds (Linux)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def kernel_drops(port: int) -> int | None:
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            return int(fields[-1])
    return None


# -- the receiving side -------------------------------------------------------------------


class ArrivalSink:
    """Keeps when each decided event reached a sink (``perf_counter``, which is the
    sender's clock too: CLOCK_MONOTONIC on Linux), for the send -> event latency."""

    def __init__(self) -> None:
        self.arrivals: list[tuple[str, float, float]] = []

    def wants(self, kind: str) -> bool:  # (as the loads' other sink: no segments unasked)
        return EVENTS is None or kind in EVENTS

    async def send(self, event: Any, session: str = "default") -> None:
        decided = getattr(event, "decided_at", None)
        if decided is not None:
            self.arrivals.append((session, float(decided), time.perf_counter()))

    async def aclose(self) -> None:
        pass


def send_to_event(
    arrivals: list[tuple[str, float, float]], t0: float, sessions: int, hz: float, n: int
) -> dict[str, float | None]:
    """Latency from when the sender was due to send the frame that decided each event
    (performer ``j`` of ``sessions``, frame ``k``: ``t0 + (k + j / sessions) / hz``) to
    when the event reached the sink: everything between, the sender's lateness, the
    kernel's and broker's buffers and the receiver's queue included. Events decided at
    the end of the stream (at its last frame: the flush when the run stops) are left out."""
    waits = []
    for session, decided, arrived in arrivals:
        k = round(decided * hz)
        if not session.startswith("p") or not 0 <= k < n - 1:
            continue
        j = int(session[1:])
        waits.append(arrived - (t0 + (k + j / sessions) / hz))
    if not waits:
        return {"p50": None, "p99": None}
    w = np.asarray(waits) * 1e3
    return {"p50": float(np.median(w)), "p99": float(np.percentile(w, 99))}


def machine_cpu() -> tuple[float, float]:
    """(busy, all) jiffies of every core so far, from ``/proc/stat`` (Linux; zeros elsewhere)."""
    try:
        fields = [float(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return 0.0, 0.0
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle, iowait
    return sum(fields) - idle, sum(fields)


def self_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


#: The kinds of event the loads' sinks send (``--events``; None: every kind).
EVENTS: tuple[str, ...] | None = None


def same_as_offline(
    model: Model, folder: Path, sessions: int, hz: float, seconds: float, events_path: Path
) -> tuple[int, int]:
    """How many sessions' motions (label, start, end to the ms) in the run's JSONL equal
    offline ``recognize`` on the frames each performer sent (float32 on the wire), of all."""
    got: dict[str, list[tuple[str, float, float]]] = {}
    for line in events_path.read_text().splitlines():
        e = json.loads(line)
        if e.get("type") == "motion":
            got.setdefault(e["session"], []).append(
                (e["label"], round(e["start"], 3), round(e["end"], 3))
            )
    same = 0
    streams = _streams(folder, sessions, hz, seconds)
    for name, times, pos in streams:
        r = Recognizer(model, symbols=EVENTS is None or "segment" in EVENTS)
        wire = pos.astype(np.float32).astype(np.float64)
        want = [
            (d.label, round(d.start, 3), round(d.end, 3))
            for d in r.update_block(wire, np.asarray(times)) + r.flush()
            if isinstance(d, Detection)
        ]
        same += sorted(got.get(name, [])) == sorted(want)
    return same, len(streams)


async def load_workers(
    workers: int, model: Model, folder: Path, sessions: int, hz: float, seconds: float,
    transport: str = "osc",
) -> dict[str, Any]:  # fmt: skip
    """The OSC (or MQTT, through a Mosquitto of its own: every worker subscribes and keeps
    its sessions) load into ``streamrec run --workers N``'s engine (run_workers)."""
    from streamrec.live.pipeline import udp_drops
    from streamrec.live.workers import run_workers

    path = folder / "model.npz"
    model.save(path)
    broker: subprocess.Popen[bytes] | None = None
    url = "osc://127.0.0.1:0?layout=flat"
    if transport == "mqtt":
        broker, broker_port = start_mosquitto(folder)
        url = f"mqtt://127.0.0.1:{broker_port}/mocap/+/frame?payload=binary"
    try:
        stop = asyncio.Event()
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        events_path = folder / "workers-events.jsonl"
        sink = SessionJsonlSink(events_path, events=EVENTS)
        arrivals = ArrivalSink()
        task = asyncio.create_task(
            run_workers(workers, str(path), url, [sink, arrivals], stop,
                        on_ready=ready.set_result)
        )  # fmt: skip
        port = await asyncio.wait_for(ready, 300)
        if broker is not None:
            port = broker_port
            await asyncio.sleep(1.0)  # (the workers' subscriptions in place)
        sender = await start_sender(
            __file__, transport, f"127.0.0.1:{port}", str(folder), str(sessions), str(hz),
            str(seconds),
        )  # fmt: skip
        wall0 = time.perf_counter()
        busy0, all0 = machine_cpu()
        broker_cpu0 = proc_cpu(broker.pid) if broker is not None else None
        report = await run_sender(sender)
        busy1, all1 = machine_cpu()
        broker_cpu = proc_cpu(broker.pid) if broker is not None else None
        await asyncio.sleep(3.0)  # drain (the workers' queues are not visible from here)
        drops = udp_drops(port) if broker is None else None
        wall = time.perf_counter() - wall0
        stop.set()
        stats: PipelineStats = await task
    finally:
        if broker is not None:
            broker.terminate()
            broker.wait()
    sent = int(report["sent"])
    return {
        "transport": f"{transport}, {workers} workers",
        "offered_fps": sessions * hz,
        "sent": sent,
        "received": stats.source.received,
        "processed": stats.frames,
        "lost": sent - stats.frames,
        "dropped_queue_full": stats.source.dropped,
        # (the run's own count: the port's and, behind its dealer, every worker's socket)
        "kernel_socket_drops": stats.kernel_drops if stats.kernel_drops is not None else drops,
        "sessions": len(stats.sessions),
        "motions": stats.motions,
        "latency_ms": {k: (v * 1e3 if v is not None else None) for k, v in _lat(stats).items()},
        "recognizer_us_per_frame": (stats.frame_cost or 0.0) * 1e6,
        "wall_s": wall,
        "machine_busy": (busy1 - busy0) / (all1 - all0) if all1 > all0 else None,
        "send_to_event_ms": send_to_event(
            arrivals.arrivals, report["t0"], sessions, hz, round(hz * seconds)
        ),
        "sender_cpu_share": report["cpu"] / report["wall"],
        "broker_cpu_share": (
            (broker_cpu - broker_cpu0) / report["wall"]
            if broker_cpu is not None and broker_cpu0 is not None
            else None
        ),
        "same_as_offline": same_as_offline(model, folder, sessions, hz, seconds, events_path),
    }


def pages_main(url: str, n: int) -> None:
    """``n`` pages on the view's WebSocket (another process, as browsers are): each reads
    every message until the server ends; prints what each got."""
    import aiohttp

    async def page() -> int:
        got = 0
        async with aiohttp.ClientSession() as http, http.ws_connect(url) as ws:
            await ws.send_str(json.dumps({"watch": "p00"}))  # (a page shows one performer)
            async for msg in ws:
                if msg.type != aiohttp.WSMsgType.TEXT:
                    break
                got += len(json.loads(msg.data))  # a frame: an array of messages
        return got

    async def main() -> list[int]:
        return list(await asyncio.gather(*(page() for _ in range(n))))

    print(json.dumps({"messages": asyncio.run(main())}), flush=True)


async def load(
    transport: str,
    model: Model,
    folder: Path,
    sessions: int,
    hz: float,
    seconds: float,
    view_pages: int = 0,
) -> dict[str, Any]:
    broker: subprocess.Popen[bytes] | None = None
    if transport == "osc":
        source = make_source("osc://127.0.0.1:0?layout=flat", model.markers)
    else:
        broker, port = start_mosquitto(folder)
        source = make_source(f"mqtt://127.0.0.1:{port}/mocap/+/frame?payload=binary", model.markers)
    statuses: list[PipelineStatus] = []
    server: Any = None
    pages: Any = None
    extra: list[Any] = []
    if view_pages:
        from streamrec.live.view import start_view

        server = await start_view(model, "127.0.0.1", 0)
        extra.append(server.hub)
        pages = await asyncio.create_subprocess_exec(
            sys.executable, __file__, "--pages", f"ws://127.0.0.1:{server.port}/ws",
            str(view_pages), stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip
        while len(server.hub.pages) < view_pages:
            await asyncio.sleep(0.05)
    try:
        async with source:
            if transport == "osc":
                target = f"127.0.0.1:{source.port}"
            else:
                target = f"127.0.0.1:{port}"
                await source.wait_connected(5.0)
            sender = await start_sender(
                __file__, transport, target, str(folder), str(sessions), str(hz), str(seconds)
            )
            stop = asyncio.Event()
            sink = SessionJsonlSink(os.devnull, events=EVENTS)
            arrivals = ArrivalSink()
            extra.append(arrivals)
            cpu0, wall0 = self_cpu(), time.perf_counter()
            broker_cpu0 = proc_cpu(broker.pid) if broker else None
            pipeline = asyncio.create_task(
                run_pipeline(model, source, [sink, *extra], status=statuses.append, stop=stop)
            )
            report = await run_sender(sender)
            # drain: wait until nothing more arrives and the source's queue is empty
            deadline = time.monotonic() + 30.0
            last = -1
            while time.monotonic() < deadline:
                await asyncio.sleep(0.25)
                if source.pending == 0 and source.stats.received == last:
                    break
                last = source.stats.received
            wall = time.perf_counter() - wall0
            cpu = self_cpu() - cpu0
            broker_cpu = (proc_cpu(broker.pid) or 0.0) - (broker_cpu0 or 0.0) if broker else None
            drops = kernel_drops(source.port) if transport == "osc" else None
            stop.set()
            stats: PipelineStats = await pipeline
    finally:
        if broker is not None:
            broker.terminate()
            broker.wait(5)
        if server is not None:
            await server.close()
    view: dict[str, Any] | None = None
    if pages is not None:
        out_pages, _ = await pages.communicate()
        view = {
            "pages": view_pages,
            "messages": json.loads(out_pages.decode().strip().splitlines()[-1])["messages"],
            "dropped": [p.dropped for p in server.hub.pages] or server.hub.dropped,
            "dropped_all": server.hub.dropped,
        }
    src = stats.source
    sent = int(report["sent"])
    fps = [s.fps for s in statuses[1:-1]] or [0.0]
    return {
        "transport": transport + (f" + view, {view_pages} pages" if view_pages else ""),
        "view": view,
        "offered_fps": sessions * hz,
        "sent": sent,
        "received": src.received,
        "processed": stats.frames,
        "lost": sent - stats.frames,
        "dropped_queue_full": src.dropped,
        "malformed": src.malformed,
        "out_of_order": src.out_of_order + src.duplicate,
        "kernel_socket_drops": drops,
        "never_arrived": sent - src.received,
        "skipped_by_broker": getattr(src, "skipped", None),
        "rejected": stats.rejected,
        "sessions": len(stats.sessions),
        "motions": stats.motions,
        "segments": stats.segments,
        "processed_fps_median": float(np.median(fps)),
        "latency_ms": {k: (v * 1e3 if v is not None else None) for k, v in _lat(stats).items()},
        "recognizer_us_per_frame": (stats.frame_cost or 0.0) * 1e6,
        "max_batch": stats.max_batch,
        "wall_s": wall,
        "receiver_cpu_share": cpu / wall,
        "send_to_event_ms": send_to_event(
            arrivals.arrivals, report["t0"], sessions, hz, round(hz * seconds)
        ),
        "sender_cpu_share": report["cpu"] / report["wall"],
        "broker_cpu_share": broker_cpu / wall if broker_cpu is not None else None,
    }


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} ms"


def _lat(stats: PipelineStats) -> dict[str, float | None]:
    h = stats.latency
    return {"p50": h.quantile(0.5), "p99": h.quantile(0.99), "max": h.max or None}


def offline_cost(
    model: Model, folder: Path, sessions: int, hz: float, seconds: float
) -> dict[str, float]:
    """µs per ``Recognizer.update`` call on the very frames the load sends, in its order
    (one recognizer per performer, frames round-robin), without any pipeline."""
    streams = _streams(folder, sessions, hz, seconds)
    symbols = EVENTS is None or "segment" in EVENTS  # (as the pipeline runs them)
    warm = Recognizer(model, symbols=symbols)
    warm.update_block(streams[0][2][:50], np.asarray(streams[0][1][:50]))  # (numba)
    recognizers = [Recognizer(model, symbols=symbols) for _ in streams]
    n = len(streams[0][1])
    cost = np.empty((n, len(streams)))
    for k in range(n):
        for j, (_, times, pos) in enumerate(streams):
            t = time.perf_counter()
            recognizers[j].update(pos[k], times[k])
            cost[k, j] = time.perf_counter() - t
    cost = cost.ravel() * 1e6
    return {
        "mean": float(cost.mean()),
        "p50": float(np.median(cost)),
        "p99": float(np.percentile(cost, 99)),
        "max": float(cost.max()),
        "capacity_fps": float(1e6 / cost.mean()),
    }


def print_result(r: dict[str, Any], sessions: int, hz: float, offline: float) -> None:
    lat = r["latency_ms"]

    print(
        f"\n{r['transport'].upper()}: {sessions} sessions x {hz:g} Hz = {r['offered_fps']:g} "
        f"frames/s offered for {r['wall_s']:.1f} s (wall, incl. drain)"
    )
    print(
        f"  frames sent {r['sent']}, received {r['received']}, processed {r['processed']}, "
        f"lost {r['lost']} ({r['lost'] / max(r['sent'], 1):.2%})"
    )
    print(
        f"  where: source queue full {r['dropped_queue_full']}, never arrived "
        f"{r['never_arrived']} (kernel socket drops {r['kernel_socket_drops']}, broker gaps "
        f"{r['skipped_by_broker']}), malformed {r['malformed']}, out of order "
        f"{r['out_of_order']}, rejected {r['rejected']}"
    )
    print(
        f"  processed {r['processed_fps_median']:.0f} frames/s (median of 0.5 s windows); "
        f"{r['sessions']} sessions, {r['motions']} motions, {r['segments']} segments"
    )
    print(
        f"  latency receipt -> events out: p50 {_ms(lat['p50'])}  p99 {_ms(lat['p99'])}  "
        f"max {_ms(lat['max'])}   (target p99 < 5 ms)"
    )
    e2e = r["send_to_event_ms"]
    print(
        f"  latency send -> event at the sink (the sender's, kernel's and broker's buffers "
        f"too): p50 {_ms(e2e['p50'])}  p99 {_ms(e2e['p99'])}"
    )
    broker = r["broker_cpu_share"]
    print(
        f"  recognizer {r['recognizer_us_per_frame']:.0f} µs/frame "
        f"({r['recognizer_us_per_frame'] / offline:.2f}x offline on the same frames); "
        f"largest batch {r['max_batch']}; CPU (share of one core): receiver "
        f"{r['receiver_cpu_share']:.0%}, sender {r['sender_cpu_share']:.0%}"
        + (f", broker {broker:.0%}" if broker is not None else "")
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--pages":
        pages_main(sys.argv[2], int(sys.argv[3]))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--sender":
        transport, target, data_dir, sessions, hz, seconds = sys.argv[2:8]
        sender_main(transport, target, data_dir, int(sessions), float(hz), float(seconds))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=50)
    parser.add_argument("--hz", type=float, default=120.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--model", help="a trained model (default: train one here)")
    parser.add_argument("--exercises", help="train on these exercises only (default all)")
    parser.add_argument("--transport", default="osc,mqtt", help="osc, mqtt or osc,mqtt")
    parser.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    parser.add_argument(
        "--view",
        type=int,
        default=0,
        metavar="PAGES",
        help="also each load with the live view and PAGES pages reading it (e.g. 2)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=0,
        help="also the load into N worker processes (run --workers N)",
    )
    parser.add_argument(
        "--workers-transport",
        default="osc",
        help="the transports of the --workers load: osc, mqtt or both (default osc)",
    )
    parser.add_argument(
        "--events",
        metavar="KINDS",
        help="the kinds of event the sinks send (e.g. motion,candidate,cancel; default every "
        "kind): without segment, the recognizers skip the symbol chain, as run does",
    )
    args = parser.parse_args()
    global EVENTS
    EVENTS = tuple(args.events.split(",")) if args.events else None
    exercises = args.exercises.split(",") if args.exercises else None
    results: dict[str, Any] = {"cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="bench-pipeline-") as tmp:
        folder = Path(tmp)
        if args.model:
            model = Model.load(args.model)
            print(f"model {args.model}: ", end="")
        else:
            t = time.perf_counter()
            takes = [synthesize_session(session_seed(0, i), exercises=exercises) for i in range(4)]
            model = train(takes)
            print(
                f"model trained on 4 synthetic sessions in {time.perf_counter() - t:.1f} s: ",
                end="",
            )
        print(
            f"{len(model.labels)} motions, {model.references_text()}, {len(model.markers)} markers"
        )
        held = [
            synthesize_session(session_seed(1, k), exercises=exercises)[0] for k in range(N_TAKES)
        ]
        for k, rec in enumerate(held):
            write_recording(folder / f"take_{k}.npz", rec)
        cost = offline_cost(model, folder, args.sessions, args.hz, args.seconds)
        results["offline_us_per_frame"] = cost
        print(
            f"recognizer offline on the same frames in the same order ({args.sessions} "
            f"recognizers, frame by frame, no pipeline): mean "
            f"{cost['mean']:.0f} µs, p50 {cost['p50']:.0f} µs, p99 {cost['p99']:.0f} µs, max "
            f"{cost['max']:.0f} µs per frame -> at most {cost['capacity_fps']:.0f} frames/s "
            f"on one core (offered: {args.sessions * args.hz:g})"
        )
        for transport in args.transport.split(","):
            r = asyncio.run(load(transport, model, folder, args.sessions, args.hz, args.seconds))
            results[transport] = r
            print_result(r, args.sessions, args.hz, cost["mean"])
            if args.view:
                v = asyncio.run(
                    load(transport, model, folder, args.sessions, args.hz, args.seconds, args.view)
                )
                results[f"{transport}_view"] = v
                print_result(v, args.sessions, args.hz, cost["mean"])
                print(
                    f"  view: {args.view} pages got {v['view']['messages']} messages; the "
                    f"pages' queues dropped {v['view']['dropped_all']}"
                )
        for transport in args.workers_transport.split(",") if args.workers > 1 else ():
            w = asyncio.run(load_workers(args.workers, model, folder, args.sessions, args.hz,
                                         args.seconds, transport))  # fmt: skip
            results[f"{transport}_workers_{args.workers}"] = w
            lat = w["latency_ms"]
            share = 100 * w["lost"] / max(w["sent"], 1)
            print(
                f"\n{transport.upper()} into {args.workers} workers: frames sent {w['sent']}, "
                f"processed {w['processed']}, lost {w['lost']} ({share:.2f} "
                f"%; kernel socket drops {w['kernel_socket_drops']}, queue full "
                f"{w['dropped_queue_full']}); {w['sessions']} sessions, {w['motions']} motions; "
                f"latency receipt -> events out p50 {lat['p50']:.2f} ms p99 {lat['p99']:.2f} ms "
                f"(send -> event at the sink p50 {_ms(w['send_to_event_ms']['p50'])} p99 "
                f"{_ms(w['send_to_event_ms']['p99'])}); "
                f"recognizer {w['recognizer_us_per_frame']:.0f} µs/frame; sessions whose motions "
                f"equal offline recognize on the frames sent: {w['same_as_offline'][0]} of "
                f"{w['same_as_offline'][1]}"
            )
            busy, broker = w["machine_busy"], w["broker_cpu_share"]
            print(
                f"  CPU while sending: every core {busy:.0%} busy ({os.cpu_count()} cores); "
                f"sender {w['sender_cpu_share']:.0%} of one core"
                + (f", broker {broker:.0%}" if broker is not None else "")
                if busy is not None
                else "  CPU: /proc/stat not readable"
            )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
