"""Every core of one machine: ``streamrec run --workers N``.

N worker processes each run a whole pipeline (source, recognizers), so each session's
recognizer lives in one process and gets its frames in order:

* **OSC**: the parent binds the port and deals its datagrams to the workers by session
  (:class:`_Dealer`: the address's first level, hashed as below), each worker reading a
  loopback socket of its own, so a capture server that sends every performer from one
  socket reaches every worker. The parent keeps each worker's socket open, so when a
  worker dies its sessions' datagrams wait in its buffer and the new worker reads on from
  there. QTM's layout (one sender, whose handshake is answered from the socket) binds N
  sockets on the port with ``SO_REUSEPORT`` instead, the kernel hashing each sender to one.
* **MQTT** and **NATS**: each worker subscribes to the same topic filter (subject) and
  reads only the sessions whose stable hash (:func:`~streamrec.live.sessions.shard_of`) is
  its own, skipping the others before decoding (``foreign``). Mosquitto's shared
  subscriptions would balance per *message* and split every session between workers,
  so they are not used.

The parent owns what the run promises, as one process would keep it:

* **Events**: each worker hands its events to the parent over a pipe; the parent delivers
  them through the same :class:`~streamrec.live.delivery.Delivery` as a single pipeline
  (a bounded queue per sink, failures counted, each sink's own report).
* **Counters**: each worker sends a snapshot of its :class:`PipelineStats` every status
  interval and its final one at the end; the parent merges them (:func:`merge_stats`)
  for the status line, the MQTT status and the summary, and reads the kernel's drops on
  the OSC port itself.
* **Signals**: workers ignore SIGINT and SIGTERM (a terminal's Ctrl-C and systemd signal
  the whole process group); the parent alone decides: it tells every worker to end its
  stream, delivers what they flush, and returns the merged figures.
* **A worker that dies** (killed, crashed) is noticed at once (its pipe closes): logged,
  counted (``worker_deaths``), and replaced by a new worker with the same socket or shard,
  which goes on with the dead one's sessions from their next frame and counts the frames
  lost in between (``worker_lost``; :meth:`SessionStats.frames_between`). Motions the dead
  worker had under way are lost with it. After :data:`MAX_DEATHS` deaths within
  :data:`DEATH_WINDOW_S` the run stops, as if told to, with the summary.

What a worker does not have: sinks that keep frames (``record:``) and the live view,
which stay with one process (``--workers 1``).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import multiprocessing as mp
import signal
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from streamrec.errors import ConfigError, SourceError, StreamrecError
from streamrec.live.codecs.osc_wire import OscDecodeError, split_session
from streamrec.live.delivery import Delivery
from streamrec.live.pipeline import PipelineStats, PipelineStatus, SessionStats
from streamrec.live.reporting import udp_drops
from streamrec.live.sessions import DEFAULT_SESSION, shard_of
from streamrec.live.url_parsing import SourceUrl

__all__ = ["DEATH_WINDOW_S", "MAX_DEATHS", "free_udp_port", "merge_stats", "run_workers"]

log = logging.getLogger("streamrec.live.pipeline")

#: A run gives up replacing workers after this many deaths within :data:`DEATH_WINDOW_S`.
MAX_DEATHS = 5
DEATH_WINDOW_S = 60.0

# what a worker tells its parent: (kind, payload)
_READY, _EVENTS, _STATS, _DONE, _FAILED = "ready", "events", "stats", "done", "failed"
_DIED = "died"  # (said by the parent's reader when the pipe closes without _DONE / _FAILED)
_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_SCHEMES = ("osc", "mqtt", "mqtts", "nats")


#: How often the dealer looks whether it should stop (its socket's timeout), seconds.
DEALER_POLL_S = 0.1
#: OSC addresses whose worker the dealer remembers.
DEALER_CACHE = 4096


def free_udp_port(host: str) -> int:
    """A UDP port nothing listens on now."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def merge_stats(parts: Sequence[PipelineStats]) -> PipelineStats:
    """One process's worth of counters from the workers': sums, maxima, merged latencies.

    A session in several parts (a dead worker's and the one that went on with it) has its
    counters added, and is one session of ``sessions_seen``."""
    out = PipelineStats()
    if parts:
        out.source = type(parts[0].source)()
    overlap = 0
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
            mine = out.sessions.get(name)
            if mine is None:
                out.sessions[name] = dataclasses.replace(ss)
                continue
            overlap += 1
            for f in dataclasses.fields(SessionStats):
                if f.type in ("int", int) and f.name != "last_number":
                    setattr(mine, f.name, getattr(mine, f.name) + getattr(ss, f.name))
            if ss.frames:
                if not mine.first_time <= ss.first_time:
                    mine.first_time = ss.first_time
                mine.last_time, mine.last_number = ss.last_time, ss.last_number
            mine.last_motion = ss.last_motion or mine.last_motion
        src = out.source
        for f in dataclasses.fields(src):
            if hasattr(st.source, f.name):
                setattr(src, f.name, getattr(src, f.name) + getattr(st.source, f.name))
        # (an MQTT worker receives every session's frames: the fleet received each once)
        out.source.received -= st.source.foreign + st.source.standby
        out.source.foreign -= st.source.foreign
        out.latency.merge(st.latency)
        out.send_latency.merge(st.send_latency)
        out.sinks.extend(dataclasses.replace(r) for r in st.sinks)
        if st.last_motion is not None:
            out.last_motion = st.last_motion
    out.sessions_seen -= overlap
    return out


# -- a worker process -----------------------------------------------------------------------


@dataclasses.dataclass
class _WorkerSpec:
    """What one worker process is given (pickled to it)."""

    index: int
    workers: int
    model: str
    source: SourceUrl
    source_options: dict[str, Any]
    pipeline_options: dict[str, Any]
    status_interval: float
    log_level: int
    sock: socket.socket | None = None  # OSC: the parent's socket of this slot
    resume: dict[str, SessionStats] = dataclasses.field(default_factory=dict)


class _PipeDelivery(Delivery):
    """A worker's delivery: each batch of events to the parent, in one message."""

    def __init__(self, conn: Any) -> None:
        super().__init__([], PipelineStats())
        self._conn = conn

    async def put(self, items: Any) -> None:
        items = list(items)
        if items:
            self._conn.send((_EVENTS, items))


def _worker(spec: _WorkerSpec, conn: Any, stop: Any) -> None:
    """One worker process: a pipeline on its socket or shard until ``stop`` is set."""
    for sig in _SIGNALS:  # the parent decides when to stop (the group gets Ctrl-C too)
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)  # (blocked by the parent's spawn)
    logging.basicConfig(level=spec.log_level, format="streamrec run: %(message)s")
    try:
        stats = asyncio.run(_serve(spec, conn, stop))
        stats.sinks = []
        conn.send((_DONE, stats))
    except BaseException as exc:  # the parent says why, in one line
        conn.send((_FAILED, _portable(exc)))
    finally:
        conn.close()


async def _serve(spec: _WorkerSpec, conn: Any, stop: Any) -> PipelineStats:
    from streamrec.live.pipeline import Pipeline
    from streamrec.live.sources.base import until_reading
    from streamrec.live.urls import make_source
    from streamrec.model import Model

    model = Model.load(spec.model)
    src = make_source(spec.source, model.markers, **spec.source_options)
    if spec.sock is not None:
        src.use_socket(spec.sock)
    elif getattr(src, "group", None) is None:  # (a group shares its sessions itself)
        src.shard = (spec.index, spec.workers)
    halt = asyncio.Event()
    parent = mp.parent_process()

    async def watch() -> None:  # the parent says stop, or died (killed): end cleanly
        while not stop.is_set() and (parent is None or parent.is_alive()):
            await asyncio.sleep(0.05)
        halt.set()

    async with src:
        watcher = asyncio.create_task(watch())
        if await until_reading(src, halt):  # (a broker: subscribed before "ready")
            conn.send((_READY, None))
        try:
            pipeline = Pipeline(
                model,
                src,
                [],
                stop=halt,
                status_interval=spec.status_interval,
                delivery=_PipeDelivery(conn),
                on_stats=lambda st: conn.send((_STATS, st)),
                resume=spec.resume,
                **spec.pipeline_options,
            )
            return await pipeline.run()
        finally:
            watcher.cancel()


def _portable(exc: BaseException) -> BaseException:
    """``exc`` as the parent can raise it: a StreamrecError as it is, anything else as a
    SourceError that names it."""
    if isinstance(exc, StreamrecError):
        try:
            import pickle

            pickle.dumps(exc)
            return exc
        except Exception:
            pass
        return SourceError(str(exc))
    return SourceError(f"a worker failed: {type(exc).__name__}: {exc}")


# -- the parent -----------------------------------------------------------------------------


class _Slot:
    """One worker's place: its socket or shard, its process, its latest figures."""

    def __init__(self, index: int, sock: socket.socket | None) -> None:
        self.index = index
        self.sock = sock
        self.proc: Any = None
        self.generation = 0
        self.latest: PipelineStats | None = None  # its latest snapshot, or its final stats
        self.running = False
        self.deaths: list[float] = []


class _Supervisor:
    """The parent of ``run --workers``: starts, watches and replaces the workers, delivers
    their events, merges their figures."""

    def __init__(
        self,
        n: int,
        spec: _WorkerSpec,
        sinks: Sequence[Any],
        stop: asyncio.Event,
        status: Callable[[PipelineStatus], object] | None,
        on_ready: Callable[[int], object] | None,
        port: int,
    ) -> None:
        self.n = n
        self.spec = spec
        self.stop = stop
        self.status = status
        self.on_ready = on_ready
        self.port = port
        self.stats = PipelineStats()  # the parent's own: sinks, deaths, send latency
        self.delivery = Delivery(sinks, self.stats)
        self.ctx = mp.get_context("spawn")
        self.halt = self.ctx.Event()
        self.inbox: asyncio.Queue[tuple[_Slot, int, str, Any]] = asyncio.Queue()
        self.slots: list[_Slot] = []
        self.ended: list[PipelineStats] = []  # the figures of workers that are gone
        self.errors: list[BaseException] = []
        self.sockets: list[socket.socket] = []  # OSC: owned here, closed at the end
        self.ready = 0
        self.gave_up = False
        self._udp_base: int | None = None  # (read once the sockets are bound)
        self._udp_last: int | None = None
        self._udp_ports: list[int] = []
        self.dealer: _Dealer | None = None
        self._t0 = time.perf_counter()

    # -- processes --------------------------------------------------------------------

    def start(self, slot: _Slot, resume: dict[str, SessionStats] | None = None) -> None:
        spec = dataclasses.replace(self.spec, index=slot.index, sock=slot.sock,
                                   resume=resume or {})  # fmt: skip
        parent, child = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_worker, args=(spec, child, self.halt), daemon=True)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)  # (inherited until it ignores)
        try:
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        child.close()
        slot.proc, slot.running, slot.latest = proc, True, None
        slot.generation += 1
        generation = slot.generation
        loop = asyncio.get_running_loop()

        def read() -> None:  # a thread per worker: blocking recv
            with contextlib.suppress(EOFError, OSError):
                while True:
                    kind, value = parent.recv()
                    loop.call_soon_threadsafe(self.inbox.put_nowait,
                                              (slot, generation, kind, value))  # fmt: skip
                    if kind in (_DONE, _FAILED):
                        return
            loop.call_soon_threadsafe(self.inbox.put_nowait, (slot, generation, _DIED, None))

        threading.Thread(target=read, daemon=True, name=f"worker-{slot.index}").start()

    async def run(self) -> PipelineStats:
        await self.delivery.open()
        try:
            async with asyncio.TaskGroup() as tg:
                self.delivery.start(tg)
                ticker = tg.create_task(self._ticker(), name="workers-status")
                stopper = tg.create_task(self._halt_on_stop(), name="workers-stop")
                try:
                    await self._supervise()
                finally:
                    ticker.cancel()
                    stopper.cancel()
                    self.delivery.report(self.merged().losses())  # (the whole run's, last)
                    await self.delivery.end()
        except BaseExceptionGroup as group:  # one failure: itself
            if len(group.exceptions) == 1:
                raise group.exceptions[0] from None
            raise
        finally:
            self.halt.set()
            for slot in self.slots:
                if slot.proc is not None:
                    slot.proc.join(timeout=10)
                    if slot.proc.is_alive():
                        slot.proc.kill()
            if self.dealer is not None:
                self.dealer.finish()
            stats = self.merged()
            for sock in self.sockets:
                sock.close()
        if self.errors:
            raise self.errors[0]
        return stats

    async def _halt_on_stop(self) -> None:
        await self.stop.wait()
        if self.dealer is not None:  # (what waits on the port goes to its worker first)
            await asyncio.to_thread(self.dealer.finish)
        self._kernel_drops()  # (read while the sockets are open)
        self.halt.set()  # each worker ends its stream, flushes, and sends what is left

    async def _supervise(self) -> None:
        self.slots = [_Slot(i, sock) for i, sock in enumerate(self._sockets())]
        for slot in self.slots:
            self.start(slot)
        while any(slot.running for slot in self.slots):
            slot, generation, kind, value = await self.inbox.get()
            if generation != slot.generation:
                continue
            if kind == _EVENTS:
                await self.delivery.put(value)
            elif kind == _STATS:
                slot.latest = value
            elif kind == _READY:
                self._ready(slot)
            elif kind == _DONE:
                slot.running, slot.latest = False, None
                self.ended.append(value)
            elif kind == _FAILED:
                slot.running = False
                self._keep(slot)
                self.errors.append(value)
                self.halt.set()  # (the others end their streams: their events still count)
            elif kind == _DIED:
                self._died(slot)

    def _ready(self, slot: _Slot) -> None:
        if slot.generation > 1:
            log.warning("worker %d: a new worker took its place (pid %d)", slot.index,
                        slot.proc.pid)  # fmt: skip
            return
        self.ready += 1
        if self.ready == self.n and self.on_ready is not None:
            self.on_ready(self.port)

    def _keep(self, slot: _Slot) -> None:
        """What a worker that ended without its final figures last reported."""
        if slot.latest is not None:
            self.ended.append(slot.latest)
            slot.latest = None

    def _died(self, slot: _Slot) -> None:
        proc = slot.proc
        proc.join(timeout=1)
        code = proc.exitcode
        how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
               else f"exit status {code}")  # fmt: skip
        self.stats.worker_deaths += 1
        last = slot.latest
        self._keep(slot)
        slot.running = False
        now = time.monotonic()
        slot.deaths = [t for t in slot.deaths if now - t < DEATH_WINDOW_S] + [now]
        if self.halt.is_set():
            log.error("worker %d (pid %d) died (%s) while the run ended: the motions it had "
                      "under way are lost", slot.index, proc.pid, how)  # fmt: skip
            return
        if len(slot.deaths) > MAX_DEATHS:
            self.gave_up = True
            log.error("worker %d (pid %d) died (%s), its %d death in %.0f s: the run stops",
                      slot.index, proc.pid, how, len(slot.deaths), DEATH_WINDOW_S)  # fmt: skip
            self.halt.set()
            return
        resume = {name: ss for name, ss in (last.sessions if last else {}).items() if ss.frames}
        log.error("worker %d (pid %d) died (%s): the motions it had under way are lost; a new "
                  "worker goes on with its %d session(s) from their next frame", slot.index,
                  proc.pid, how, len(resume))  # fmt: skip
        self.start(slot, resume)

    def _sockets(self) -> list[socket.socket | None]:
        """OSC: the slots' sockets, bound here so that they outlive a worker: for the
        layouts whose session is in the address, each worker's loopback socket, dealt to
        by :class:`_Dealer` from the one on the port; for QTM's (one sender, and its
        handshake answered from the socket), sockets on one port (``SO_REUSEPORT``)."""
        url = self.spec.source
        if url.scheme != "osc":
            return [None] * self.n
        layout = url.options.get("layout", "flat")
        if layout in ("flat", "markers"):
            (front,) = _shared_sockets(url.host, self.port, 1)
            backs = [_loopback_socket() for _ in range(self.n)]
            self.sockets = [front, *backs]
            roots = (url.options.get("address", "/streamrec/frame"), "/streamrec/marker")
            self.dealer = _Dealer(front, backs, roots)
            self.dealer.start()
            self._udp_ports = [self.port, *(b.getsockname()[1] for b in backs)]
            out: list[socket.socket | None] = list(backs)
        else:
            self.sockets = _shared_sockets(url.host, self.port, self.n)
            self._udp_ports = [self.port]
            out = list(self.sockets)
        self._udp_base = self._udp_drops()
        self._udp_last = 0 if self._udp_base is not None else None
        return out

    def _udp_drops(self) -> int | None:
        counts = [udp_drops(p) for p in self._udp_ports]
        return None if any(c is None for c in counts) else sum(c for c in counts if c)

    # -- figures ----------------------------------------------------------------------

    def merged(self) -> PipelineStats:
        """The run's counters as they stand: every worker's, and the parent's own."""
        parts = list(self.ended) + [s.latest for s in self.slots if s.latest is not None]
        out = merge_stats(parts)
        own = self.stats
        out.sinks = self.delivery.reports()
        out.sink_failures = own.sink_failures
        out.send_latency = own.send_latency
        out.worker_deaths = own.worker_deaths
        out.kernel_drops = self._kernel_drops()
        out.elapsed = time.perf_counter() - self._t0
        return out

    def _kernel_drops(self) -> int | None:
        if self._udp_base is None:
            return None
        now = self._udp_drops()
        if now is not None:
            self._udp_last = now - self._udp_base
        return self._udp_last

    async def _ticker(self) -> None:
        interval = self.spec.status_interval
        last_frames, last_t = 0, time.perf_counter()
        delivery = self.delivery
        while True:
            await asyncio.sleep(interval)
            if self.status is None and not delivery.reporters:
                continue
            now = time.perf_counter()
            st = self.merged()
            fps = (st.frames - last_frames) / max(now - last_t, 1e-9)
            last_frames, last_t = st.frames, now
            snapshot = PipelineStatus.of(st, fps=fps, sessions=st.sessions_live)
            delivery.report(snapshot.losses)
            if self.status is not None:
                self.status(snapshot)


class _Dealer:
    """OSC: the run's one socket on its port, its datagrams dealt to the workers by
    session, each worker reading a loopback socket of its own.

    The session is the first level of a datagram's address (of a bundle's first message),
    as the OSC layouts put it, hashed as MQTT and NATS workers hash it
    (:func:`~streamrec.live.sessions.shard_of`): a capture server that sends every
    performer from one socket reaches every worker (``SO_REUSEPORT`` hashes the sender,
    and gave one worker all of them). One thread reads and forwards, about 3 µs a
    datagram; what a worker's socket cannot take the kernel drops and counts there."""

    def __init__(self, front: socket.socket, backs: Sequence[socket.socket],
                 roots: tuple[str, ...]) -> None:  # fmt: skip
        from streamrec.live.sources.osc import RECEIVE_BUFFER

        self.front = front
        self.targets = [b.getsockname() for b in backs]
        self.roots = roots
        self.dealt = [0] * len(backs)
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self._out.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, RECEIVE_BUFFER)
        self._worker: dict[bytes, int] = {}
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="osc-dealer")

    def start(self) -> None:
        self.front.settimeout(DEALER_POLL_S)
        self._thread.start()

    def _run(self) -> None:
        from streamrec.live.sources.osc import RECV_BYTES

        recv = self.front.recv
        while not self._stop.is_set():
            try:
                data = recv(RECV_BYTES)
            except TimeoutError:
                continue
            except OSError:  # (closed)
                return
            try:
                self._deal(data)
            except Exception:  # a bug must not stop the port: the datagram goes to worker 0
                log.exception("the OSC dealer failed on a datagram; it goes to worker 0")
                with contextlib.suppress(OSError):
                    self._out.sendto(data, self.targets[0])

    def _deal(self, data: bytes) -> None:
        k = self.worker_of(data)
        with contextlib.suppress(OSError):  # (a full socket: the kernel counts the drop)
            self._out.sendto(data, self.targets[k])
        self.dealt[k] += 1

    def worker_of(self, data: bytes) -> int:
        """The worker of a datagram's session."""
        at = 20 if data.startswith(b"#bundle\x00") else 0  # (a bundle's first element)
        end = data.find(b"\x00", at)
        addr = data[at:end] if end > at else b""
        k = self._worker.get(addr)
        if k is None:
            k = shard_of(_address_session(addr.decode("utf-8", "replace"), self.roots),
                         len(self.targets))  # fmt: skip
            if len(self._worker) < DEALER_CACHE:
                self._worker[addr] = k
        return k

    def finish(self) -> None:
        """Stop, after dealing what waits on the port (at most ``CLOSE_DRAIN_S``)."""
        from streamrec.live.sources.osc import CLOSE_DRAIN_S, RECV_BYTES

        if self._done:
            return
        self._done = True
        self._stop.set()
        self._thread.join(2 * DEALER_POLL_S + 1.0)
        with contextlib.suppress(OSError):
            self.front.setblocking(False)
            deadline = time.monotonic() + CLOSE_DRAIN_S
            while time.monotonic() < deadline:
                try:
                    data = self.front.recv(RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                self._deal(data)
        self._out.close()


def _address_session(addr: str, roots: tuple[str, ...]) -> str:
    """The session an OSC address names, as the codecs read it (``split_session``); one
    they will refuse goes to any worker (``default``'s), which counts it."""
    try:
        return split_session(addr, roots)[0]
    except OscDecodeError:
        return DEFAULT_SESSION


def _loopback_socket() -> socket.socket:
    """A worker's own UDP socket, where the dealer sends it its sessions."""
    from streamrec.live.sources.osc import RECEIVE_BUFFER

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    sock.bind(("127.0.0.1", 0))
    return sock


def _shared_sockets(host: str, port: int, n: int) -> list[socket.socket]:
    """``n`` UDP sockets bound together on ``host:port`` (``SO_REUSEPORT``)."""
    from streamrec.live.sources.osc import RECEIVE_BUFFER, warn_if_exposed

    out: list[socket.socket] = []
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        for _ in range(n):
            sock = socket.socket(family, kind, proto)
            out.append(sock)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            sock.bind(addr)
    except OSError as exc:
        for sock in out:
            sock.close()
        raise SourceError(
            f"OSC source cannot listen on UDP {host}:{port}: {exc.strerror or exc}"
        ) from exc
    warn_if_exposed(f"OSC source {host}:{port}", host, port)
    return out


async def run_workers(
    n: int,
    model_path: str,
    source_url: str,
    sinks: Sequence[Any],
    stop: asyncio.Event,
    *,
    source_options: dict[str, Any] | None = None,
    pipeline_options: dict[str, Any] | None = None,
    on_ready: Callable[[int], object] | None = None,
    status: Callable[[PipelineStatus], object] | None = None,
    status_interval: float = 0.5,
) -> PipelineStats:
    """Run ``n`` worker pipelines on the source ``source_url`` (OSC port 0: a free one,
    the same for all) and deliver their events to ``sinks`` until ``stop`` is set; the
    merged stats (see the module docstring). ``source_options`` go to
    :func:`~streamrec.live.urls.make_source`, ``pipeline_options`` to
    :class:`~streamrec.live.pipeline.Pipeline`; ``on_ready(port)`` is called once every
    worker listens, ``status(PipelineStatus)`` every ``status_interval`` seconds with the
    merged figures."""
    from streamrec.live.urls import parse_source

    if n < 2:
        raise ConfigError(f"run_workers needs at least 2 workers, got {n}")
    spec = parse_source(source_url)
    if spec.scheme not in _SCHEMES:
        raise ConfigError(
            f"--workers needs an osc://, mqtt:// or nats:// source, got {spec.scheme}: (use "
            "--workers 1)"
        )
    if spec.scheme == "nats" and "partition" in spec.options:
        raise ConfigError("--workers gives each worker its partition: leave ?partition= out")
    if not (isinstance(status_interval, int | float) and status_interval > 0):
        raise ConfigError(f"status_interval must be a positive number, got {status_interval!r}")
    port = spec.port or (free_udp_port(spec.host) if spec.scheme == "osc" else 0)
    pipeline_options = dict(pipeline_options or {})
    recognizing = dict(pipeline_options.get("recognizer_options") or {})
    # (the workers' recognizers make segments only where some sink of this process wants them)
    recognizing.setdefault("symbols", Delivery(sinks, PipelineStats()).wants("segment"))
    pipeline_options["recognizer_options"] = recognizing
    worker = _WorkerSpec(
        index=0,
        workers=n,
        model=model_path,
        source=dataclasses.replace(spec, port=port),
        source_options=source_options or {},
        pipeline_options=pipeline_options,
        status_interval=float(status_interval),
        log_level=logging.getLogger().getEffectiveLevel(),
    )
    return await _Supervisor(n, worker, sinks, stop, status, on_ready, port).run()
