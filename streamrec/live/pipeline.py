"""Live recognition: frames from one source, a recognizer per session, events to every sink.

::

    async with OscSource(model.markers, port=9000) as source:
        stats = await run_pipeline(model, source, [JsonlSink("-")], stop=stop)

The caller starts the source (``async with``); :func:`run_pipeline` opens the sinks,
consumes the source until it ends (a file source is exhausted, :meth:`close` was called,
or ``stop`` was set, which closes it), then flushes every recognizer, delivers what that
decides and closes the sinks. One :class:`asyncio.TaskGroup` owns every task:

* ``recognize``: source -> :class:`~streamrec.recognizer.Recognizer` (synchronous; one per
  session, created on the session's first frame) -> a bounded queue per sink. Under load
  it takes the frames already queued by the source in one go and feeds each session's
  frames to ``update_block``, which returns exactly what feeding them one by one would;
* one task per sink: queue -> ``await sink.send(event, session)`` (``send(event)`` for a
  sink whose ``send`` takes no ``session``). A full queue makes ``recognize`` wait (and
  the source's own bounded queue then counts what it has to drop): nothing is lost
  silently. A failing send is counted and logged; the other sinks and recognition go on;
* ``status``: every ``status_interval`` seconds calls ``status(PipelineStatus)``, gives
  the losses to sinks that report them (``report``), and flushes idle sessions (their
  next frame starts afresh): silent for ``idle_flush`` seconds while others' frames kept
  coming, or, all of them, when the whole source was silent for ``silence_flush``;
* ``stop``: waits for the ``stop`` event and closes the source (end of stream).

A frame a recognizer cannot take (time not increasing in its session, infinite
coordinates, wrong shape: :class:`~streamrec.errors.InputError`) is counted in
``rejected``, logged (rate-limited) and skipped; the stream goes on. Latency is measured
per frame from ``Frame.received`` (``perf_counter`` at receipt) to the moment its events
were handed to the sink queues (``latency``), and per event to the moment the sink's
``send`` returned (``send_latency``).
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import inspect
import logging
import math
import secrets
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from dataclasses import dataclass, field, is_dataclass, replace
from typing import Any, Protocol

import numpy as np

from streamrec.errors import ConfigError, InputError, SourceError
from streamrec.events import Cancel, Candidate, Detection, Frame, Symbol
from streamrec.limits import MAX_COORDINATE_M, MAX_GAP_S, MAX_SESSIONS, back_gap_for, is_new_take
from streamrec.live.sources.base import RateLimitedLog, SourceStats
from streamrec.live.sources.osc import OscSource
from streamrec.model import Model
from streamrec.recognizer import Event, Recognizer

__all__ = [
    "EventSink",
    "FrameSource",
    "LatencyHistogram",
    "PipelineStats",
    "PipelineStatus",
    "SessionStats",
    "SinkReport",
    "run_pipeline",
]

log = logging.getLogger(__name__)

#: Events waiting for one sink before the recognizer waits for it.
SINK_QUEUE = 4096
#: At most this many queued frames are taken in one go.
MAX_BATCH = 256


class FrameSource(Protocol):
    """What :func:`run_pipeline` needs of a source (each of :mod:`streamrec.live.sources`)."""

    @property
    def stats(self) -> SourceStats: ...

    def __aiter__(self) -> AsyncIterator[Frame]: ...

    async def close(self) -> None: ...


class EventSink(Protocol):
    """What :func:`run_pipeline` needs of a sink: ``send(event[, session])`` and ``aclose()``."""

    def send(self, event: Any, /) -> Awaitable[None]: ...

    async def aclose(self) -> None: ...


# -- latency ------------------------------------------------------------------------------


class LatencyHistogram:
    """Latencies counted in log-spaced bins 2 % wide from 1 µs to 100 s: quantiles within
    2 % (never below the true value) in constant memory, however long the stream."""

    LOW = 1e-6
    RATIO = 1.02
    BINS = math.ceil(math.log(1e8) / math.log(RATIO)) + 1

    def __init__(self) -> None:
        self._counts = [0] * self.BINS
        self._scale = 1.0 / math.log(self.RATIO)
        self.count = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        i = 0 if seconds <= self.LOW else int(math.log(seconds / self.LOW) * self._scale) + 1
        self._counts[min(i, self.BINS - 1)] += 1
        self.count += 1
        if seconds > self.max:
            self.max = seconds

    def merge(self, other: LatencyHistogram) -> None:
        """Add ``other``'s latencies (another worker's) to these."""
        self._counts = [a + b for a, b in zip(self._counts, other._counts, strict=True)]
        self.count += other.count
        self.max = max(self.max, other.max)

    def quantile(self, q: float) -> float | None:
        """The ``q`` quantile (upper edge of its bin, at most the maximum); None if empty."""
        if not 0 <= q <= 1:
            raise ConfigError(f"quantile must be in [0, 1], got {q!r}")
        if not self.count:
            return None
        rank = max(1, math.ceil(q * self.count))
        seen = 0
        for i, n in enumerate(self._counts):
            seen += n
            if seen >= rank:
                return min(self.LOW * self.RATIO**i, self.max)
        return self.max  # pragma: no cover - the loop always reaches rank

    def summary(self) -> dict[str, float | int | None]:
        return {
            "count": self.count,
            "p50": self.quantile(0.5),
            "p99": self.quantile(0.99),
            "max": self.max if self.count else None,
        }


# -- statistics ---------------------------------------------------------------------------


@dataclass
class SessionStats:
    """Counters of one session (performer). ``recognizers``: recognizers created (more than
    one after an idle flush); ``restarts``: new streams begun by a time jump of more than
    ``max_gap`` (a restarted take); ``last_time``: stream time of its last frame."""

    frames: int = 0
    rejected: int = 0
    shed: int = 0
    segments: int = 0
    motions: int = 0
    recognizers: int = 0
    restarts: int = 0
    last_time: float = math.nan
    last_motion: Detection | None = None


@dataclass
class SinkReport:
    """What became of the events given to one sink (from the pipeline's count of sends
    that raised, and the sink's own ``stats`` where it has them)."""

    sink: str
    sent: int = 0
    failed: int = 0
    dropped: int = 0
    unsent: int = 0
    network_errors: int = 0

    @property
    def undelivered(self) -> int:
        return self.failed + self.dropped + self.unsent + self.network_errors


@dataclass
class PipelineStats:
    """What a pipeline did; :func:`run_pipeline` returns it at the end.

    ``frames``: frames fed to recognizers; ``rejected``: frames they refused (skipped);
    ``restarts``: new streams begun by a session's clock jumping beyond ``max_gap``;
    ``shed``: frames dropped unprocessed because they waited longer than ``max_lag``
    (the pipeline could not keep up; per session too);
    ``takes_ended``: takes the sender said it ended (QTM's ``no_data``, start / stop
    events), each session's recognizer flushed there;
    ``evicted``: sessions flushed and dropped to stay within ``max_sessions`` (``sessions``
    keeps the counters of at most ``4 * max_sessions`` of them, the live ones first);
    ``taken_over`` / ``released``: sessions this worker of a fleet took from a worker that
    went / handed to one that came (:mod:`streamrec.live.fleet`); ``suppressed``: events of a
    taken-over session's replayed frames that its last worker had reported already;
    ``events`` = ``segments`` (Symbol events) + ``motions`` (Detection events) + other;
    ``source``: the source's counters (received, dropped, malformed, ...); ``sinks``:
    what became of each sink's events (:class:`SinkReport`); ``sink_failures``:
    sends that raised; ``busy``: seconds spent inside the recognizers (``busy / frames`` is
    the per-frame cost); ``latency`` / ``send_latency``: see the module docstring;
    ``max_batch``: most frames taken in one go; ``kernel_drops``: datagrams the kernel
    dropped on an OSC source's socket because the process did not read them in time
    (Linux, from ``/proc/net/udp``; None where it cannot be known). The source never sees
    those, so they are not in ``source``.
    """

    frames: int = 0
    rejected: int = 0
    shed: int = 0
    restarts: int = 0
    takes_ended: int = 0
    evicted: int = 0
    taken_over: int = 0
    released: int = 0
    suppressed: int = 0
    events: int = 0
    segments: int = 0
    motions: int = 0
    sink_failures: int = 0
    kernel_drops: int | None = None
    elapsed: float = 0.0
    busy: float = 0.0
    max_batch: int = 0
    sessions: dict[str, SessionStats] = field(default_factory=dict)
    source: SourceStats = field(default_factory=SourceStats)
    sinks: list[SinkReport] = field(default_factory=list)
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    send_latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    last_motion: tuple[str, Detection] | None = None

    @property
    def lost(self) -> int:
        """Frames lost on the way in: the source's losses plus the kernel's drops."""
        return self.source.lost + (self.kernel_drops or 0) + self.shed

    @property
    def undelivered(self) -> int:
        """Events accepted by the pipeline that some sink did not deliver."""
        return sum(r.undelivered for r in self.sinks)

    def losses(self) -> dict[str, int]:
        """Every loss by cause: frames on the way in, then events on the way out."""
        return _losses(self.source, self.kernel_drops, self.rejected, self.sinks, self.shed)

    @property
    def latency_p50(self) -> float | None:
        return self.latency.quantile(0.5)

    @property
    def latency_p99(self) -> float | None:
        return self.latency.quantile(0.99)

    @property
    def frame_cost(self) -> float | None:
        """Mean seconds a recognizer spent per frame."""
        return self.busy / self.frames if self.frames else None

    def summary(self) -> str:
        """One line: frames, sessions, events, every loss by cause, latency."""
        src = self.source
        losses = self.losses()
        return (
            f"{self.frames} frames from {len(self.sessions)} session(s) in {self.elapsed:.1f} s, "
            f"{self.motions} motions, {self.segments} segments; received {src.received}, "
            f"lost {self.lost} ({_causes(losses, _FRAME_CAUSES)}), rejected "
            f"{self.rejected}; events undelivered {self.undelivered} "
            f"({_causes(losses, _EVENT_CAUSES)}); latency p50 {_ms(self.latency_p50)} "
            f"p99 {_ms(self.latency_p99)}, recognizer {_us(self.frame_cost)}/frame"
        )


#: Loss causes, as :meth:`PipelineStats.losses` names them.
_FRAME_CAUSES = ("malformed", "oversize", "queue_full", "out_of_order", "duplicate", "outlier",
                 "kernel", "broker_gaps", "shed")  # fmt: skip
_EVENT_CAUSES = ("sink_failed", "sink_dropped", "unacknowledged", "network_errors")


def _losses(
    src: SourceStats,
    kernel: int | None,
    rejected: int,
    sinks: Sequence[SinkReport],
    shed: int = 0,
) -> dict[str, int]:
    return {
        "malformed": src.malformed,
        "oversize": src.oversize,
        "queue_full": src.dropped,
        "out_of_order": src.out_of_order,
        "duplicate": src.duplicate,
        "outlier": src.outlier,
        "kernel": kernel or 0,
        "broker_gaps": int(getattr(src, "skipped", 0)),
        "shed": shed,
        "rejected": rejected,
        "sink_failed": sum(r.failed for r in sinks),
        "sink_dropped": sum(r.dropped for r in sinks),
        "unacknowledged": sum(r.unsent for r in sinks),
        "network_errors": sum(r.network_errors for r in sinks),
    }


def _causes(losses: dict[str, int], keys: Sequence[str]) -> str:
    return ", ".join(f"{k.replace('_', ' ')} {losses[k]}" for k in keys)


@dataclass(frozen=True)
class PipelineStatus:
    """A snapshot for the status callback. ``fps``: frames per second since the last one;
    ``sessions``: sessions with a live recognizer; ``losses``: every loss by cause so far
    (:meth:`PipelineStats.losses`); the rest as in :class:`PipelineStats`."""

    elapsed: float
    fps: float
    frames: int
    sessions: int
    events: int
    motions: int
    rejected: int
    sink_failures: int
    kernel_drops: int | None
    source: SourceStats
    latency_p50: float | None
    latency_p99: float | None
    last_motion: tuple[str, Detection] | None
    losses: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        """``12.0 s  6000 frames/s  sessions 50  lost 0  ...  last: p07 squat 3.10-4.20 s``,
        most important first (a terminal may cut it)."""
        src = self.source
        text = (
            f"{self.elapsed:6.1f} s {self.fps:6.0f} frames/s  sessions {self.sessions}  "
            f"lost {src.lost + (self.kernel_drops or 0)}  rejected {self.rejected}  "
            f"motions {self.motions}  "
            f"p99 {_ms(self.latency_p99)}"
        )
        if self.last_motion is not None:
            session, d = self.last_motion
            text += f"  last: {session} {d.label} {d.start:.2f}-{d.end:.2f} s"
        return text + (
            f"  (frames {self.frames}, dropped {src.dropped}, malformed {src.malformed}, "
            f"late {src.out_of_order + src.duplicate}"
            + (f", kernel {self.kernel_drops}" if self.kernel_drops is not None else "")
            + ")"
        )


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.2f} ms"


def _us(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e6:.0f} µs"


# -- the pipeline -------------------------------------------------------------------------


class _Session:
    __slots__ = ("last_time", "received", "recognizer", "stats")

    def __init__(self, recognizer: Recognizer, stats: SessionStats) -> None:
        self.recognizer = recognizer
        self.stats = stats
        self.last_time = -math.inf
        self.received = time.perf_counter()  # receipt of its last frame


_Item = tuple[str, Event, float | None]  # session, event, receipt of its frame (None: flush)


def _takes_session(sink: object) -> bool:
    try:
        params = inspect.signature(sink.send).parameters  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return False
    return "session" in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()
    )


class _Pipeline:
    def __init__(
        self,
        model: Model,
        source: FrameSource,
        sinks: Sequence[EventSink],
        status: Callable[[PipelineStatus], object] | None,
        stop: asyncio.Event | None,
        status_interval: float,
        idle_flush: float | None,
        recognizer_options: dict[str, Any],
        max_sessions: int = MAX_SESSIONS,
        silence_flush: float | None = None,
        max_lag: float | None = None,
    ) -> None:
        self.max_sessions = max_sessions
        self.max_lag = max_lag
        self.max_gap = float(recognizer_options.get("max_gap", MAX_GAP_S))
        self.back_gap = float(recognizer_options.get("back_gap") or back_gap_for(model.fps))
        self.model = model
        self.source = source
        self.sinks = list(sinks)
        self.status = status
        self.stop = stop
        self.status_interval = status_interval
        self.idle_flush = idle_flush
        self.silence_flush = silence_flush
        self._arrival = time.perf_counter()  # receipt of the latest frame fed
        self.recognizer_options = recognizer_options
        self.stats = PipelineStats()
        self._n_markers = len(model.markers)
        self._live: dict[str, _Session] = {}
        self._reported: dict[str, float] = {}  # taken-over sessions: reported until (s)
        self._queues: list[asyncio.Queue[_Item | None]] = [
            asyncio.Queue(SINK_QUEUE) for _ in self.sinks
        ]
        self._with_session = [_takes_session(s) for s in self.sinks]
        self._failed = [0] * len(self.sinks)  # sends that raised, per sink
        # sinks that keep the frames themselves (record:PATH)
        self._recorders: list[Callable[[str, Sequence[Frame]], object]] = [
            w for w in (getattr(k, "write_frames", None) for k in self.sinks) if callable(w)
        ]
        # sinks that publish the pipeline's losses (MqttSink.report)
        self._reporters = [
            r for r in (getattr(k, "report", None) for k in self.sinks) if callable(r)
        ]
        # sinks that show the whole status every tick (the live view)
        self._observers = [
            o for o in (getattr(k, "observe", None) for k in self.sinks) if callable(o)
        ]
        self._lock = asyncio.Lock()  # one of recognize / idle flush touches sessions at a time
        self._log = RateLimitedLog(log)
        self._error: BaseException | None = None
        self._t0 = time.perf_counter()
        self._run = secrets.token_hex(4)  # events' ids: RUN-N
        self._udp_port: int | None = None
        self._udp_base: int | None = None
        self._udp_last: int | None = None

    async def run(self) -> PipelineStats:
        await self._open_sinks()
        self._t0 = time.perf_counter()
        port = getattr(self.source, "port", None) if isinstance(self.source, OscSource) else None
        self._udp_port = port
        self._udp_base = udp_drops(port) if port else None
        self._udp_last = 0 if self._udp_base is not None else None
        try:
            async with asyncio.TaskGroup() as tg:
                helpers = [tg.create_task(self._ticker(), name="pipeline-status")]
                if self.stop is not None:
                    helpers.append(tg.create_task(self._watch_stop(), name="pipeline-stop"))
                for i, sink in enumerate(self.sinks):
                    tg.create_task(self._deliver(i, sink), name=f"pipeline-sink-{i}")
                tg.create_task(self._recognize(helpers), name="pipeline-recognize")
        except BaseExceptionGroup as group:  # one failure (a status callback's, a bug): itself
            if len(group.exceptions) == 1:
                raise group.exceptions[0] from None
            raise
        finally:
            self.stats.elapsed = time.perf_counter() - self._t0
            self.stats.source = self.source.stats.copy()
            self.stats.kernel_drops = self._kernel_drops()
            self.stats.sinks = self._sink_reports()
        if self._error is not None:
            raise self._error
        return self.stats

    async def _open_sinks(self) -> None:
        """Open every sink that has ``open()`` now, so a bad one fails before any frame."""
        try:
            for sink in self.sinks:
                opener = getattr(sink, "open", None)
                if callable(opener):
                    await opener()
        except BaseException:
            for sink in self.sinks:
                with contextlib.suppress(Exception):
                    await sink.aclose()
            raise

    # -- tasks ------------------------------------------------------------------------

    async def _recognize(self, helpers: list[asyncio.Task[None]]) -> None:
        source = self.source
        frames = aiter(source)
        try:
            done = False
            while not done:
                batch: list[Frame] = []
                try:
                    batch.append(await anext(frames))
                    # frames already queued come without waiting: take them in one go
                    for _ in range(min(getattr(source, "pending", 0), MAX_BATCH - 1)):
                        batch.append(await anext(frames))
                except StopAsyncIteration:
                    done = True
                except SourceError as exc:  # raised by run() once everything is flushed
                    self._error = exc
                    done = True
                if batch:
                    async with self._lock:
                        await self._process_with_take_ends(batch)
        finally:
            # end of stream (or failure, or cancellation): decide what is pending, deliver
            if not _cancelling():
                async with self._lock:
                    for name in list(self._live):
                        await self._flush_session(name)
                losses = self._losses_now(self._kernel_drops())
                for report in self._reporters:
                    report(losses)
                if self._observers:  # the whole run's figures, last
                    now = time.perf_counter()
                    fps = self.stats.frames / max(now - self._t0, 1e-9)
                    snapshot = self._snapshot(now, fps, self._kernel_drops())
                    for observe in self._observers:
                        observe(snapshot)
                for queue in self._queues:
                    await queue.put(None)
            for task in helpers:
                task.cancel()

    async def _deliver(self, i: int, sink: EventSink) -> None:
        queue = self._queues[i]
        with_session = self._with_session[i]
        hist = self.stats.send_latency
        try:
            while (item := await queue.get()) is not None:
                session, event, received = item
                try:
                    if with_session:
                        await sink.send(event, session=session)  # type: ignore[call-arg]
                    else:
                        await sink.send(event)
                except Exception as exc:  # a sink failing must not stop recognition
                    self.stats.sink_failures += 1
                    self._failed[i] += 1
                    self._log(
                        f"sink{i}",
                        logging.WARNING,
                        "sink %r failed to send an event of session %r: %s (%d failures)",
                        sink,
                        session,
                        exc,
                        self.stats.sink_failures,
                    )
                    continue
                if received is not None:
                    hist.add(time.perf_counter() - received)
        finally:
            try:
                await sink.aclose()
            except Exception as exc:
                log.warning("sink %r failed to close: %s", sink, exc)

    async def _ticker(self) -> None:
        last_frames, last_t = 0, time.perf_counter()
        while True:
            await asyncio.sleep(self.status_interval)
            now = time.perf_counter()
            kernel = self._kernel_drops()  # (read every tick: the last value outlives the socket)
            if self._idle(now):
                async with self._lock:
                    for name in self._idle(now):
                        log.info("session %r idle: flushing its recognizer", name)
                        await self._flush_session(name)
            fps = (self.stats.frames - last_frames) / max(now - last_t, 1e-9)
            last_frames, last_t = self.stats.frames, now
            if self.status is not None or self._reporters or self._observers:
                snapshot = self._snapshot(now, fps, kernel)
                for report in self._reporters:
                    report(snapshot.losses)
                for observe in self._observers:
                    observe(snapshot)
                if self.status is not None:
                    self.status(snapshot)

    def _idle(self, now: float) -> list[str]:
        """Sessions to flush: silent for ``idle_flush`` seconds while frames of others
        kept arriving, or all of them once nothing at all came for ``silence_flush``. A
        stall of the whole stream shorter than that (a frozen broker) flushes nothing;
        neither does anything while frames wait in the source's queue."""
        if getattr(self.source, "pending", 0):
            return []
        if self.silence_flush is not None and now - self._arrival > self.silence_flush:
            return list(self._live)
        if self.idle_flush is None:
            return []
        latest = self._arrival
        return [n for n, s in self._live.items() if latest - s.received > self.idle_flush]

    async def _watch_stop(self) -> None:
        assert self.stop is not None
        await self.stop.wait()
        log.info("stop requested: ending the stream")
        self._kernel_drops()  # the socket's counter goes with it
        await self.source.close()

    # -- work -------------------------------------------------------------------------

    def _losses_now(self, kernel: int | None) -> dict[str, int]:
        return _losses(
            self.source.stats, kernel, self.stats.rejected, self._sink_reports(), self.stats.shed
        )

    def _sink_reports(self) -> list[SinkReport]:
        reports = []
        for i, sink in enumerate(self.sinks):
            st = getattr(sink, "stats", None)
            reports.append(
                SinkReport(
                    repr(sink),
                    sent=int(getattr(st, "sent", 0)),
                    failed=self._failed[i],
                    dropped=int(getattr(st, "dropped", 0)),
                    unsent=int(getattr(st, "unsent", 0)),
                    network_errors=int(getattr(st, "network_errors", 0)),
                )
            )
        return reports

    def _kernel_drops(self) -> int | None:
        """Kernel drops since the start; the last value read once the socket is closed."""
        if not self._udp_port or self._udp_base is None:
            return None
        now = udp_drops(self._udp_port)
        if now is not None:
            self._udp_last = now - self._udp_base
        return self._udp_last

    def _snapshot(self, now: float, fps: float, kernel: int | None) -> PipelineStatus:
        st = self.stats
        return PipelineStatus(
            elapsed=now - self._t0,
            fps=fps,
            frames=st.frames,
            sessions=len(self._live),
            events=st.events,
            motions=st.motions,
            rejected=st.rejected,
            sink_failures=st.sink_failures,
            kernel_drops=kernel,
            source=self.source.stats.copy(),
            latency_p50=st.latency.quantile(0.5),
            latency_p99=st.latency.quantile(0.99),
            last_motion=st.last_motion,
            losses=self._losses_now(kernel),
        )

    def _session(
        self, name: str, items: list[_Item], batch_last: dict[str, int] | None = None
    ) -> _Session:
        """The live session ``name``, now the most recently active; a new one (with a new
        recognizer) evicts the least recently active beyond ``max_sessions``, its pending
        decisions flushed into ``items`` first. Within a batch, recency is the batch's
        order: a session with frames in it (``batch_last``: its last frame's index) goes
        only after every other, the one whose last frame came first first."""
        s = self._live.pop(name, None)
        if s is None:
            if len(self._live) >= self.max_sessions:
                self._evict(self._least_recent(batch_last or {}), items)
            stats = self.stats.sessions.get(name)
            if stats is None:
                stats = self._new_stats(name)
            stats.recognizers += 1
            recognizer = Recognizer(self.model, **self.recognizer_options)
            s = _Session(recognizer, stats)
            log.info("session %r: new recognizer", name)
        self._live[name] = s
        return s

    def _least_recent(self, batch_last: dict[str, int]) -> str:
        for other in self._live:
            if other not in batch_last:
                return other
        return min(self._live, key=lambda other: batch_last[other])

    def _new_stats(self, name: str) -> SessionStats:
        book = self.stats.sessions
        if len(book) >= 4 * self.max_sessions:  # forget the oldest ended session's counters
            old = next((n for n in book if n not in self._live), None)
            if old is not None:
                del book[old]
        stats = book[name] = SessionStats()
        return stats

    def _evict(self, name: str, items: list[_Item]) -> None:
        s = self._live.pop(name)
        flushed = s.recognizer.flush()
        kept = [e for e in flushed if not self._suppressed(name, e)]
        self.stats.suppressed += len(flushed) - len(kept)  # (as _emit would count them)
        items.extend((name, e, None) for e in kept)
        self._reported.pop(name, None)
        self.stats.evicted += 1
        self._log(
            "evicted",
            logging.WARNING,
            "%d sessions live, the most allowed (max_sessions): flushed and evicted the "
            "least recently active, %r (%d evicted so far)",
            self.max_sessions,
            name,
            self.stats.evicted,
        )

    def _check(self, last_time: float, frame: Frame) -> str | None:
        """Why ``frame`` cannot go to the session's recognizer (whose last frame was at
        ``last_time``), or None. Checked here so that a bad frame never reaches (and
        half-updates) the recognizer's state, nor makes a session."""
        pos = frame.positions
        if not isinstance(pos, np.ndarray) or pos.shape != (self._n_markers, 3):
            shape = getattr(pos, "shape", type(pos).__name__)
            return f"positions of shape {shape}, expected ({self._n_markers}, 3)"
        if not math.isfinite(frame.time):
            return f"time {frame.time!r} is not finite"
        late = frame.time <= last_time
        if late and not is_new_take(last_time, frame.time, self.max_gap, self.back_gap):
            return f"time {frame.time:.6f} s does not increase (last {last_time:.6f} s)"
        if (np.abs(pos) > MAX_COORDINATE_M).any():  # (NaN compares False: missing is fine)
            return f"coordinates beyond {MAX_COORDINATE_M:g} m from the origin, or infinite"
        return None

    def _reject(self, s: _Session | None, session: str, frames: Sequence[Frame], why: str) -> None:
        if s is not None:
            s.stats.rejected += len(frames)
        self.stats.rejected += len(frames)
        self._log(
            "rejected",
            logging.WARNING,
            "session %r: skipped %d frame(s) the recognizer cannot take: %s (%d so far)",
            session,
            len(frames),
            why,
            self.stats.rejected,
        )

    async def _process_with_take_ends(self, batch: list[Frame]) -> None:
        """:meth:`_process` the frames between the markers, in order; at the marker of an
        ended take, its session's recognizer is flushed (its events out now); at a
        handover marker, :meth:`_handover`."""
        if self.max_lag is not None:
            batch = self._shed(batch)
        start = 0
        for i, frame in enumerate(batch):
            if frame.is_marker:
                if i > start:
                    await self._process(batch[start:i])
                start = i + 1
                if frame.handover:
                    self._handover(frame)
                    continue
                self.stats.takes_ended += 1
                if frame.session in self._live:
                    log.info("session %r: %s: flushing its recognizer", frame.session,
                             frame.end_of_take)  # fmt: skip
                    await self._flush_session(frame.session)
        if start < len(batch):
            await self._process(batch[start:] if start else batch)

    def _handover(self, marker: Frame) -> None:
        """A fleet's move of ``marker.session``: its recognizer (if any) is dropped
        unflushed, another worker goes on from its frames (``release``), or this one does
        from the replayed ones that follow (``takeover``: events of motions ending by
        ``marker.time``, reported already, are suppressed)."""
        name = marker.session
        self._live.pop(name, None)
        if marker.handover == "release":
            self.stats.released += 1
            self._reported.pop(name, None)
            log.info("session %r: handed to another worker of the fleet", name)
            return
        self.stats.taken_over += 1
        if math.isfinite(marker.time):
            self._reported[name] = marker.time
        log.info("session %r: taken over in the fleet (a new recognizer)", name)

    def _suppressed(self, name: str, event: object) -> bool:
        """Whether ``event`` of taken-over session ``name`` was reported already: a motion
        ending by the time its last worker had reported, or a candidate / cancel of a
        motion that began before it."""
        until = self._reported.get(name)
        if until is None:
            return False
        if isinstance(event, Detection):
            return event.end <= until + 1e-6
        if isinstance(event, Candidate | Cancel):
            return event.start < until
        return False

    def _shed(self, batch: list[Frame]) -> list[Frame]:
        """``batch`` without the frames that waited longer than ``max_lag`` (counted per
        session as ``shed``, logged); take-end markers are always kept."""
        assert self.max_lag is not None
        oldest = time.perf_counter() - self.max_lag
        kept = [f for f in batch if f.is_marker or not 0 < f.received < oldest]
        if len(kept) == len(batch):
            return batch
        for f in batch:
            if not f.is_marker and 0 < f.received < oldest:
                self.stats.shed += 1
                ss = self.stats.sessions.get(f.session)
                if ss is not None:
                    ss.shed += 1
        self._log(
            "shed",
            logging.WARNING,
            "behind by more than max_lag %.3f s: shed %d frames (%d so far)",
            self.max_lag,
            len(batch) - len(kept),
            self.stats.shed,
        )
        return kept

    async def _process(self, batch: list[Frame]) -> None:
        self.stats.max_batch = max(self.stats.max_batch, len(batch))
        groups: dict[str, list[Frame]] = {}
        batch_last: dict[str, int] = {}
        for i, frame in enumerate(batch):
            groups.setdefault(frame.session, []).append(frame)
            batch_last[frame.session] = i
        items: list[_Item] = []
        for name, frames in groups.items():
            known = self._live.get(name)
            last = -math.inf if known is None else known.last_time
            good: list[Frame] = []
            for frame in frames:
                why = self._check(last, frame)
                if why is None:
                    good.append(frame)
                    last = frame.time
                else:
                    self._reject(known, name, (frame,), why)
            if not good:  # (frames that cannot be taken make no session, evict none)
                continue
            s = self._session(name, items, batch_last)
            s.last_time = last
            rec = s.recognizer
            first = rec.n_frames
            restarts = rec.restarts
            t0 = time.perf_counter()
            try:
                if len(good) == 1:
                    events = rec.update(good[0].positions, good[0].time)
                else:
                    events = rec.update_block(
                        np.stack([f.positions for f in good]),
                        np.array([f.time for f in good], dtype=np.float64),
                    )
            except InputError as exc:
                self._reject(s, name, good, str(exc))
                continue
            finally:
                self.stats.busy += time.perf_counter() - t0
            if rec.restarts != restarts:
                self._restarted(s, name, rec.restarts - restarts)
            s.received = good[-1].received or time.perf_counter()
            self._arrival = max(self._arrival, s.received)
            s.stats.frames += len(good)
            self.stats.frames += len(good)
            for record in self._recorders:
                record(name, good)
            if events:
                times = [f.time for f in good]
                for event in events:
                    k = _origin(event, first, times)
                    items.append((name, event, good[k].received or None))
            # each session's events out as soon as decided, not after the whole batch
            if items:
                await self._emit(items)
                items = []
            done = time.perf_counter()
            hist = self.stats.latency
            for frame in good:
                if frame.received > 0:
                    hist.add(done - frame.received)
        if items:  # (an eviction's flushed events, where the session's frames were refused)
            await self._emit(items)

    def _restarted(self, s: _Session, session: str, n: int) -> None:
        self._reported.pop(session, None)
        s.stats.restarts += n
        self.stats.restarts += n
        self._log(
            "restart",
            logging.INFO,
            "session %r: its clock jumped more than %.3g s: a new stream (%d so far)",
            session,
            self.max_gap,
            self.stats.restarts,
        )

    async def _flush_session(self, name: str) -> None:
        s = self._live.pop(name)
        events = s.recognizer.flush()
        await self._emit([(name, e, None) for e in events])
        self._reported.pop(name, None)  # (its next take starts its clock afresh)

    async def _emit(self, items: list[_Item]) -> None:
        st = self.stats
        for name, event, received in items:
            if self._reported and self._suppressed(name, event):
                st.suppressed += 1
                continue
            st.events += 1
            if is_dataclass(event) and hasattr(event, "id"):
                event = replace(event, id=f"{self._run}-{st.events}")
            item = (name, event, received)
            # (an evicted session's counters may be forgotten already: a throwaway then)
            ss = st.sessions.get(name) or SessionStats()
            if isinstance(event, Detection):
                st.motions += 1
                ss.motions += 1
                ss.last_motion = event
                st.last_motion = (name, event)
            elif isinstance(event, Symbol):
                st.segments += 1
                ss.segments += 1
            for queue in self._queues:
                try:
                    queue.put_nowait(item)
                except asyncio.QueueFull:  # a slow sink: wait for it (back-pressure)
                    await queue.put(item)


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped so far on the UDP socket bound to local ``port``
    (the ``drops`` column of Linux's ``/proc/net/udp`` and ``udp6``); None elsewhere."""
    found = None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table, encoding="ascii") as fh:
                next(fh, None)
                for line in fh:
                    fields = line.split()
                    if len(fields) > 12 and int(fields[1].rpartition(":")[2], 16) == port:
                        found = (found or 0) + int(fields[-1])
        except (OSError, ValueError):
            continue
    return found


def _origin(event: Event, first: int, times: list[float]) -> int:
    """Index within the block of the frame at which ``event`` was decided."""
    if isinstance(event, Symbol):
        i = event.decided_at - first
    elif isinstance(event, Detection):
        i = bisect.bisect_left(times, event.decided_at)
    else:  # pragma: no cover - the recognizer emits nothing else
        i = len(times) - 1
    return min(max(i, 0), len(times) - 1)


def _cancelling() -> bool:
    task = asyncio.current_task()
    return task is not None and task.cancelling() > 0


async def run_pipeline(
    model: Model,
    source: FrameSource,
    sinks: Sequence[EventSink],
    *,
    status: Callable[[PipelineStatus], object] | None = None,
    stop: asyncio.Event | None = None,
    status_interval: float = 0.5,
    idle_flush: float | None = None,
    silence_flush: float | None = None,
    max_gap: float = MAX_GAP_S,
    max_sessions: int = MAX_SESSIONS,
    recognizer_options: dict[str, Any] | None = None,
    max_lag: float | None = None,
) -> PipelineStats:
    """Recognize the motions of ``model`` in ``source``'s frames and send every event to
    every sink, until the source ends or ``stop`` is set; see the module docstring.

    ``source`` must be started (inside its ``async with``); its frames carry the model's
    markers in the model's order (the sources map them). The sinks are opened here and
    closed at the end. ``status(PipelineStatus)`` is called every ``status_interval``
    seconds; ``idle_flush`` (seconds) flushes a session that sent nothing that long
    while other sessions' frames kept coming, ``silence_flush`` every session once the
    source delivered nothing at all that long (a stall shorter than it changes nothing);
    ``max_gap`` (seconds): a session's clock jumping further than this, either way, ends
    its stream and starts a new one (:class:`~streamrec.recognizer.Recognizer`); the
    source should use the same (its ``max_gap``). At most ``max_sessions`` sessions are
    live at once: a new one evicts the least recently active (flushed first, counted in
    ``evicted``, logged). ``recognizer_options`` go to each
    :class:`~streamrec.recognizer.Recognizer` (``mode``, ``parts_events``).
    ``max_lag`` (seconds, default off) is the load-shedding policy: a frame that waited
    longer than that since its receipt is dropped unprocessed (``shed``, per session,
    logged), so when the process cannot keep up, latency stays bounded and the newest
    frames are recognized; without it the bounded source queue and the socket do the
    dropping (counted too). A source failure (:class:`~streamrec.errors.SourceError`) is
    raised after the recognizers were flushed and the sinks closed.
    """
    if not (isinstance(status_interval, int | float) and status_interval > 0):
        raise ConfigError(f"status_interval must be a positive number, got {status_interval!r}")
    for name, value in (
        ("idle_flush", idle_flush),
        ("silence_flush", silence_flush),
        ("max_lag", max_lag),
    ):
        if value is not None and not (isinstance(value, int | float) and value > 0):
            raise ConfigError(f"{name} must be None or a positive number, got {value!r}")
    if not (isinstance(max_gap, int | float) and max_gap > 0):
        raise ConfigError(f"max_gap must be a positive number of seconds, got {max_gap!r}")
    if not (isinstance(max_sessions, int) and max_sessions > 0):
        raise ConfigError(f"max_sessions must be a positive integer, got {max_sessions!r}")
    options = {**(recognizer_options or {}), "max_gap": float(max_gap)}
    pipeline = _Pipeline(
        model,
        source,
        sinks,
        status,
        stop,
        float(status_interval),
        idle_flush,
        options,
        max_sessions,
        silence_flush,
        max_lag,
    )
    return await pipeline.run()
