"""A partitioned fleet on one machine: many performers over NATS into K workers.

    python bench/bench_fleet.py [--sessions 50] [--hz 120] [--seconds 10] [--workers 1,2]
                                [--nodes 3] [--assign hash,partitions] [--model MODEL]
                                [--json OUT]

A ``nats-server`` cluster of ``--nodes`` nodes on loopback ports (Debian's ``nats-server``),
a sender process publishing ``--sessions`` performers at ``--hz`` (binary frames, as
``bench_pipeline.py``'s MQTT load, on ``mocap.SESSION.frame`` via node 0), and for each K
of ``--workers`` the fleet ``streamrec run --workers K`` runs (partition i/K each; K = 1:
one pipeline in this process), its events back to JSON lines on ``/dev/null``. Two ways
to split the sessions (``--assign``): ``hash``, every worker receives every frame and
skips the others' sessions (CRC-32 of the name); ``partitions``, the servers' subject
mapping (of ``pmocap.SESSION.frame``, which the sender then publishes) puts each session
in one of 256 partitions and each worker subscribes to its own only (docs/LIVE.md).

Reported per K and way, side by side in one run: frames sent / processed / lost, frames/s
per worker, each worker's CPU (share of one core), recognizer µs per frame,
receipt-to-event latency p50 / p99, and **the engine hop**: a probe of the frames' size
published every 10 ms on node 0 and received on the last node during the load, its
one-way latency p50 / p99 (one process's clock). That is
the latency the engine adds per frame over a capture system sending straight to one
worker. The figures feed the 1,000-performer projection in docs/LIVE.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pipeline import (
    N_TAKES,
    ArrivalSink,
    _lat,
    _streams,
    proc_cpu,
    run_sender,
    self_cpu,
    send_to_event,
    start_sender,
)

from streamrec.events import Frame
from streamrec.formats import write_recording
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.urls import make_source
from streamrec.model import Model
from streamrec.synth import session_seed, synthesize_session
from streamrec.training.trainer import train

PROBE_BYTES = 306  # a 24-marker binary frame


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


PARTITIONS = 256
MAPPING = (
    'mappings = { "pmocap.*.frame": "part.{{partition(P,1)}}.{{wildcard(1)}}.frame" }'.replace(
        "P", str(PARTITIONS)
    )
)


def start_cluster(n: int, folder: Path) -> list[tuple[subprocess.Popen[bytes], int]]:
    binary = shutil.which("nats-server") or shutil.which("nats-server", path="/usr/sbin")
    if binary is None:
        raise SystemExit("nats-server not found (apt-get install nats-server)")
    ports = [free_port() for _ in range(n)]
    routes = [free_port() for _ in range(n)]
    out = []
    conf = folder / "nats.conf"
    conf.write_text(MAPPING + "\n")
    for i in range(n):
        args = [binary, "-c", str(conf), "-a", "127.0.0.1", "-p", str(ports[i])]
        if n > 1:
            others = ",".join(f"nats://127.0.0.1:{routes[j]}" for j in range(n) if j != i)
            args += ["-n", f"node{i}", "--cluster_name", "bench", "--cluster",
                     f"nats://127.0.0.1:{routes[i]}", "--routes", others]  # fmt: skip
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out.append((proc, ports[i]))
    deadline = time.monotonic() + 10
    for _, port in out:
        while socket.socket().connect_ex(("127.0.0.1", port)) != 0:
            if time.monotonic() > deadline:
                raise SystemExit("nats-server did not start")
            time.sleep(0.05)
    time.sleep(0.5 if n > 1 else 0.0)  # routes form
    return out


# -- the sender (a separate process) ----------------------------------------------------


def sender_main(
    server: str, folder: str, sessions: int, hz: float, seconds: float, prefix: str
) -> None:
    asyncio.run(_send(server, Path(folder), sessions, hz, seconds, prefix))


async def _send(
    server: str, folder: Path, sessions: int, hz: float, seconds: float, prefix: str
) -> None:
    import nats

    streams = _streams(folder, sessions, hz, seconds)
    n = len(streams[0][1])
    payloads = [[encode_binary_frame(Frame(name, t[k], pos[k], k)) for name, t, pos in streams]
                for k in range(n)]  # fmt: skip
    subjects = [f"{prefix}.{name}.frame" for name, _, _ in streams]
    nc = await nats.connect(f"nats://{server}", pending_size=64 << 20)
    print("ready", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)  # go
    sent = 0
    period = 1.0 / hz
    cpu0 = time.process_time()
    t0 = time.perf_counter() + 0.05
    for k in range(n):
        for j in range(len(streams)):
            due = t0 + (k + j / len(streams)) * period
            wait = due - time.perf_counter()
            if wait > 5e-4:
                await asyncio.sleep(wait)
            await nc.publish(subjects[j], payloads[k][j])
            sent += 1
        await asyncio.sleep(0)  # (the client's flusher)
    await nc.flush()
    wall = time.perf_counter() - t0
    await nc.close()
    print(json.dumps({"sent": sent, "cpu": time.process_time() - cpu0, "wall": wall, "t0": t0}),
          flush=True)  # fmt: skip


# -- the engine hop -----------------------------------------------------------------------


async def probe(first: str, last: str, done: asyncio.Event) -> list[float]:
    """One-way seconds of probes published on ``first`` every 10 ms, received on ``last``."""
    import nats

    pub = await nats.connect(f"nats://{first}")
    sub = await nats.connect(f"nats://{last}")
    got: list[float] = []

    async def heard(msg: Any) -> None:
        got.append(time.perf_counter() - float(msg.data[:24].decode()))

    await sub.subscribe("bench.probe", cb=heard)
    await sub.flush()
    await asyncio.sleep(0.3)  # the subscription reaches every node
    while not done.is_set():
        stamp = f"{time.perf_counter():<24.9f}".encode()
        await pub.publish("bench.probe", stamp + b"x" * (PROBE_BYTES - len(stamp)))
        await pub.flush()
        await asyncio.sleep(0.01)
    await asyncio.sleep(0.2)
    await pub.close()
    await sub.close()
    return got


# -- one fleet ------------------------------------------------------------------------------


def worker_cpu() -> dict[int, float]:
    """CPU seconds so far of this process's worker processes (Linux)."""
    import multiprocessing

    out = {}
    for child in multiprocessing.active_children():
        if child.pid is not None and (cpu := proc_cpu(child.pid)) is not None:
            out[child.pid] = cpu
    return out


async def fleet(
    k: int,
    assign: str,
    nodes: list[int],
    model_path: Path,
    model: Model,
    servers: list[str],
    folder: Path,
    args: Any,
) -> dict[str, Any]:
    from streamrec.live.workers import run_workers

    subject = (
        "mocap.*.frame?payload=binary"
        if assign == "hash"
        else f"part.*.*.frame?payload=binary&partitions={PARTITIONS}"
    )
    url = f"nats://{','.join(servers)}/{subject}"
    stop = asyncio.Event()
    sink = SessionJsonlSink(os.devnull)
    arrivals = ArrivalSink()
    if k == 1:
        source = make_source(url, model.markers)
        await source.start()
        task = asyncio.create_task(run_pipeline(model, source, [sink, arrivals], stop=stop))
    else:
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(
            run_workers(k, str(model_path), url, [sink, arrivals], stop,
                        on_ready=ready.set_result)
        )  # fmt: skip
        await asyncio.wait_for(ready, 300)
    await asyncio.sleep(0.5)  # every subscription on every node
    sender = await start_sender(
        __file__, servers[0], str(folder), str(args.sessions), str(args.hz),
        str(args.seconds), "mocap" if assign == "hash" else "pmocap",
    )  # fmt: skip
    done = asyncio.Event()
    hop = asyncio.create_task(probe(servers[0], servers[-1], done))
    wall0 = time.perf_counter()
    cpu0 = worker_cpu() if k > 1 else {0: self_cpu()}
    node0 = [proc_cpu(pid) or 0.0 for pid in nodes]
    report = await run_sender(sender)
    done.set()
    hops = np.array(await hop) * 1e3
    await asyncio.sleep(3.0)  # drain
    wall = time.perf_counter() - wall0
    cpu1 = worker_cpu() if k > 1 else {0: self_cpu()}
    shares = [(cpu1[p] - cpu0[p]) / wall for p in cpu0 if p in cpu1]
    node_shares = [((proc_cpu(pid) or 0.0) - c) / wall for pid, c in zip(nodes, node0, strict=True)]
    stop.set()
    stats: PipelineStats = await task
    if k == 1:
        await source.close()
    sent = int(report["sent"])
    busy_s = stats.frames / max(wall - 3.0, 1e-9)
    return {
        "workers": k,
        "assign": assign,
        "worker_cpu_share": float(np.mean(shares)) if shares else None,
        "nats_cpu_share": node_shares,
        "sent": sent,
        "processed": stats.frames,
        "lost": sent - stats.frames,
        "dropped_queue_full": stats.source.dropped,
        "sessions": len(stats.sessions),
        "motions": stats.motions,
        "frames_per_s_per_worker": busy_s / k,
        "recognizer_us_per_frame": (stats.frame_cost or 0.0) * 1e6,
        "latency_ms": {key: (v * 1e3 if v is not None else None) for key, v in _lat(stats).items()},
        "hop_ms": {
            "p50": float(np.median(hops)) if hops.size else None,
            "p99": float(np.percentile(hops, 99)) if hops.size else None,
            "n": int(hops.size),
        },
        "sender_cpu_share": report["cpu"] / report["wall"],
        # (the sender's lateness: how much longer than the take it took to send it)
        "sender_late_s": report["wall"] - args.seconds,
        "send_to_event_ms": send_to_event(
            arrivals.arrivals, report["t0"], args.sessions, args.hz, round(args.hz * args.seconds)
        ),
    }


def show(r: dict[str, Any], offered: float) -> None:
    lat, hop, e2e = r["latency_ms"], r["hop_ms"], r["send_to_event_ms"]

    def ms(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    cost = r["recognizer_us_per_frame"]
    nodes = "/".join(f"{c:.0%}" for c in r["nats_cpu_share"])
    print(
        f"  K={r['workers']} {r['assign']:<10}: sent {r['sent']}, processed "
        f"{r['processed']}, lost {r['lost']} ({r['lost'] / max(r['sent'], 1):.1%}; queue "
        f"full {r['dropped_queue_full']}); {r['frames_per_s_per_worker']:.0f} frames/s per "
        f"worker (offered {offered:g} in all), worker CPU {r['worker_cpu_share'] or 0:.0%} "
        f"of a core, NATS nodes {nodes}; recognizer {cost:.0f} µs/frame (at most "
        f"{1e6 / max(cost, 1e-9):.0f} "
        f"frames/s per core); receipt -> event p50 {ms(lat['p50'])} p99 {ms(lat['p99'])} "
        f"ms (send -> event at the sink p50 {ms(e2e['p50'])} p99 {ms(e2e['p99'])} ms); "
        f"engine hop p50 {ms(hop['p50'])} p99 {ms(hop['p99'])} ms ({hop['n']} probes); "
        f"sender {r['sender_cpu_share']:.0%} of a core, done {r['sender_late_s']:.2f} s late"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--sender":
        server, folder, sessions, hz, seconds, prefix = sys.argv[2:8]
        sender_main(server, folder, int(sessions), float(hz), float(seconds), prefix)
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=50)
    ap.add_argument("--hz", type=float, default=120.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--workers", default="1,2", help="fleet sizes to run, e.g. 1,2,4")
    ap.add_argument("--nodes", type=int, default=3, help="nats-server cluster nodes")
    ap.add_argument("--assign", default="hash,partitions", help="hash, partitions or both")
    ap.add_argument("--model", help="a trained model (default: train one here)")
    ap.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    args = ap.parse_args()
    sizes = [int(x) for x in args.workers.split(",")]
    results: dict[str, Any] = {"cpus": os.cpu_count(), "nodes": args.nodes, "fleets": []}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        folder = Path(tmp)
        cluster = start_cluster(args.nodes, folder)
        servers = [f"127.0.0.1:{port}" for _, port in cluster]
        pids = [proc.pid for proc, _ in cluster]
        try:
            if args.model:
                model = Model.load(args.model)
            else:
                takes = [synthesize_session(session_seed(0, i)) for i in range(4)]
                model = train(takes)
            model_path = folder / "model.npz"
            model.save(model_path)
            for k in range(N_TAKES):
                write_recording(folder / f"take_{k}.npz", synthesize_session(session_seed(1, k))[0])
            offered = args.sessions * args.hz
            print(
                f"{args.sessions} performers x {args.hz:g} Hz = {offered:g} frames/s over a "
                f"{args.nodes}-node NATS cluster, {args.seconds:g} s; {os.cpu_count()} CPUs"
            )
            for k in sizes:
                for assign in args.assign.split(","):
                    r = asyncio.run(
                        fleet(k, assign, pids, model_path, model, servers, folder, args)
                    )
                    results["fleets"].append(r)
                    show(r, offered)
        finally:
            for proc, _ in cluster:
                proc.terminate()
                proc.wait(5)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
