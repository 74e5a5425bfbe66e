"""Every core of one machine: ``streamrec run --workers N``.

N worker processes each run a whole pipeline (source, recognizers), so each session's
recognizer lives in one process and gets its frames in order:

* **OSC**: all N listen on the same UDP port with ``SO_REUSEPORT``; the kernel hashes
  each datagram's sender (address and port) to one of the sockets, so every frame of a
  sender reaches one worker. (A session whose frames come from several sender sockets
  would be split: one sender per session, as capture systems and ``tools/replay`` send.)
* **MQTT** and **NATS**: each worker subscribes to the same topic filter (subject) and
  reads only the sessions whose stable hash (:func:`~streamrec.live.sessions.shard_of`) is its
  own, skipping the others before decoding (``foreign``). Mosquitto's shared
  subscriptions would balance per *message* and split every session between workers,
  so they are not used.

Each worker hands its events to the parent over a pipe; the parent runs the sinks, so
they get one stream, and adds the workers' counters into one
:class:`~streamrec.live.pipeline.PipelineStats` at the end.

What a worker does not have: sinks that keep frames (``record:``), which stay with one
process (``--workers 1``).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import multiprocessing as mp
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any

from streamrec.errors import ConfigError, SourceError
from streamrec.live.pipeline import PipelineStats, SessionStats
from streamrec.live.sources.stats import SourceStats

__all__ = ["free_udp_port", "merge_stats", "run_workers"]

_DONE = "done"


def free_udp_port(host: str) -> int:
    """A UDP port nothing listens on now (the workers bind it together)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def merge_stats(parts: Sequence[PipelineStats]) -> PipelineStats:
    """One process's worth of counters from the workers': sums, maxima, merged latencies."""
    out = PipelineStats()
    for st in parts:
        for f in dataclasses.fields(PipelineStats):  # every int counter is a sum
            if f.type in ("int", int) and f.name != "max_batch":
                setattr(out, f.name, getattr(out, f.name) + getattr(st, f.name))
        out.busy += st.busy
        out.elapsed = max(out.elapsed, st.elapsed)
        out.max_batch = max(out.max_batch, st.max_batch)
        if st.kernel_drops is not None:  # each worker reads the port's total: the largest
            out.kernel_drops = max(out.kernel_drops or 0, st.kernel_drops)
        for name, ss in st.sessions.items():
            out.sessions.setdefault(name, SessionStats())
            mine = out.sessions[name]
            for f in dataclasses.fields(SessionStats):
                if f.type in ("int", int):
                    setattr(mine, f.name, getattr(mine, f.name) + getattr(ss, f.name))
            mine.last_time, mine.last_motion = ss.last_time, ss.last_motion
        for f in dataclasses.fields(SourceStats):
            setattr(out.source, f.name, getattr(out.source, f.name) + getattr(st.source, f.name))
        # (an MQTT worker receives every session's frames: the fleet received each once)
        out.source.received -= st.source.foreign + st.source.standby
        out.source.foreign -= st.source.foreign
        out.latency.merge(st.latency)
        out.send_latency.merge(st.send_latency)
        if st.last_motion is not None:
            out.last_motion = st.last_motion
    return out


class _PipeSink:
    """A worker's sink: every event to the parent, with its session."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn

    async def send(self, event: Any, session: str = "default") -> None:
        self.conn.send(("event", session, event))

    async def aclose(self) -> None:
        pass


def _worker(index: int, options: dict[str, Any], conn: Any, stop: Any) -> None:
    """One worker process: a pipeline on the shared port until ``stop`` is set."""
    from streamrec.live.pipeline import run_pipeline
    from streamrec.live.urls import make_source
    from streamrec.model import Model

    async def main() -> PipelineStats:
        model = Model.load(options["model"])
        src = make_source(options["source"], model.markers, **options["source_options"])
        if options["source"].scheme == "osc":
            src.reuse_port = True
        elif getattr(src, "group", None) is None:  # (a group shares its sessions itself)
            src.shard = (index, options["workers"])
        halt = asyncio.Event()

        parent = mp.parent_process()

        async def watch() -> None:  # the parent says stop, or died (killed): end cleanly
            while not stop.is_set() and (parent is None or parent.is_alive()):
                await asyncio.sleep(0.05)
            halt.set()

        async with src:
            connected = getattr(src, "wait_connected", None)
            if connected is not None:  # subscribed before the parent says it listens
                await connected(30.0)
            conn.send(("ready", index))
            watcher = asyncio.create_task(watch())
            try:
                return await run_pipeline(model, src, [_PipeSink(conn)], stop=halt,
                                          **options["pipeline"])  # fmt: skip
            finally:
                watcher.cancel()

    try:
        stats = asyncio.run(main())
        stats.sinks = []
        conn.send((_DONE, stats))
    except BaseException as exc:  # the parent says which worker failed and why
        conn.send((_DONE, SourceError(f"worker {index}: {type(exc).__name__}: {exc}")))
    finally:
        conn.close()


async def run_workers(
    n: int,
    model_path: str,
    source_url: str,
    sinks: Sequence[Any],
    stop: asyncio.Event,
    *,
    source_options: dict[str, Any] | None = None,
    pipeline_options: dict[str, Any] | None = None,
    on_ready: Any = None,
) -> PipelineStats:
    """Run ``n`` worker pipelines on the OSC source ``source_url`` (port 0: a free one,
    the same for all) and deliver their events to ``sinks`` until ``stop`` is set; the
    merged stats. ``source_options`` go to :func:`~streamrec.live.urls.make_source`,
    ``pipeline_options`` to :func:`~streamrec.live.pipeline.run_pipeline`; ``on_ready(port)``
    is called once every worker listens."""
    from streamrec.live.pipeline import _takes_session
    from streamrec.live.urls import parse_source

    if n < 2:
        raise ConfigError(f"run_workers needs at least 2 workers, got {n}")
    spec = parse_source(source_url)
    if spec.scheme not in ("osc", "mqtt", "mqtts", "nats"):
        raise ConfigError(
            f"--workers needs an osc://, mqtt:// or nats:// source, got {spec.scheme}: (use "
            "--workers 1)"
        )
    if spec.scheme == "nats" and "partition" in spec.options:
        raise ConfigError("--workers gives each worker its partition: leave ?partition= out")
    port = spec.port or (free_udp_port(spec.host) if spec.scheme == "osc" else 0)
    url = dataclasses.replace(spec, port=port)
    ctx = mp.get_context("spawn")
    halt = ctx.Event()
    options = {"model": model_path, "source": url, "source_options": source_options or {},
               "pipeline": pipeline_options or {}, "workers": n}  # fmt: skip
    with_session = [_takes_session(s) for s in sinks]
    loop = asyncio.get_running_loop()
    inbox: asyncio.Queue[tuple[str, Any]] = asyncio.Queue()
    procs, readers = [], []
    for i in range(n):
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_worker, args=(i, options, child, halt), daemon=True)
        proc.start()
        child.close()
        procs.append(proc)

        def read(conn: Any = parent) -> None:  # a thread per worker: blocking recv
            with contextlib.suppress(EOFError, OSError):
                while True:
                    item = conn.recv()
                    loop.call_soon_threadsafe(inbox.put_nowait, item)
                    if item[0] == _DONE:
                        return
            loop.call_soon_threadsafe(inbox.put_nowait, (_DONE, SourceError("a worker died")))

        t = threading.Thread(target=read, daemon=True)
        t.start()
        readers.append(t)
    for sink in sinks:
        opener = getattr(sink, "open", None)
        if callable(opener):
            await opener()
    parts: list[PipelineStats] = []
    errors: list[BaseException] = []
    ready = 0

    async def halt_on_stop() -> None:
        await stop.wait()
        halt.set()  # each worker ends its stream, flushes, and sends what is left

    stopper = asyncio.create_task(halt_on_stop())
    t0 = time.perf_counter()
    try:
        while len(parts) + len(errors) < n:
            item = await inbox.get()
            kind, *value = item
            if kind == "ready":
                ready += 1
                if ready == n and on_ready is not None:
                    on_ready(port)
            elif kind == _DONE:
                (errors if isinstance(value[0], BaseException) else parts).append(value[0])
            else:
                session, event = value
                for sink, named in zip(sinks, with_session, strict=True):
                    if named:
                        await sink.send(event, session=session)
                    else:
                        await sink.send(event)
    finally:
        halt.set()
        stopper.cancel()
        for sink in sinks:
            with contextlib.suppress(Exception):
                await sink.aclose()
        for proc in procs:
            proc.join(timeout=10)
    if errors:
        raise errors[0]
    stats = merge_stats(parts)
    stats.elapsed = time.perf_counter() - t0
    return stats
