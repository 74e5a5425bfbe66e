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
import logging
import secrets
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame
from streamrec.limits import MAX_GAP_S, MAX_SESSIONS
from streamrec.live.delivery import Delivery
from streamrec.live.protocols import EventSink, FrameSource
from streamrec.live.recognition import Recognition
from streamrec.live.reporting import Reporting, udp_drops
from streamrec.live.sources.osc import OscSource
from streamrec.live.stats import (
    LatencyHistogram,
    PipelineStats,
    PipelineStatus,
    SessionStats,
    SinkReport,
)
from streamrec.live.teaching import Teacher
from streamrec.model import Model

__all__ = [
    "EventSink",
    "FrameSource",
    "LatencyHistogram",
    "Pipeline",
    "PipelineStats",
    "PipelineStatus",
    "SessionStats",
    "SinkReport",
    "run_pipeline",
    "udp_drops",
]

log = logging.getLogger(__name__)

#: At most this many queued frames are taken in one go.
MAX_BATCH = 256


# -- the pipeline -------------------------------------------------------------------------


class Pipeline:
    """One live run: :meth:`run` does what :func:`run_pipeline` says, whose options these
    are (checked here). Two more, for a process that hands its events elsewhere (a
    worker of ``run --workers``): ``delivery`` takes the events instead of ``sinks``, and
    ``resume`` names sessions another (dead) process had, with its last figures of each:
    their frames lost in between are counted (``worker_lost``) when they arrive here.

    It is the tasks; the sessions are its :class:`~streamrec.live.recognition.Recognition`
    (``recognition``), the figures its :class:`~streamrec.live.reporting.Reporting`
    (``reporting``), the sinks' queues its :class:`~streamrec.live.delivery.Delivery`."""

    def __init__(
        self,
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
        on_stats: Callable[[PipelineStats], object] | None = None,
        delivery: Delivery | None = None,
        resume: Mapping[str, SessionStats] | None = None,
        teacher: Teacher | None = None,
    ) -> None:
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
        self.source = source
        self.sinks = list(sinks)
        self.status = status
        self.stop = stop
        self.status_interval = float(status_interval)
        self.idle_flush = idle_flush
        self.silence_flush = silence_flush
        self.stats = PipelineStats()
        #: where the events go: the sinks (or, in a worker, the pipe to the parent)
        self._delivery = delivery if delivery is not None else Delivery(sinks, self.stats)
        if "symbols" not in options:  # (segments only where some sink wants them)
            options["symbols"] = self._delivery.wants("segment")
        self.recognition = Recognition(
            model, self._delivery, self.stats, recognizer_options=options,
            max_sessions=max_sessions, max_lag=max_lag, max_gap=float(max_gap), resume=resume,
            run=secrets.token_hex(4),  # (events' ids: RUN-N)
        )  # fmt: skip
        self.reporting = Reporting(source, self.stats, self._delivery, self.recognition)
        self._on_stats = on_stats
        self._lock = asyncio.Lock()  # one of recognize / idle flush touches sessions at a time
        self._error: BaseException | None = None
        self.teacher = teacher
        if teacher is not None:  # (it sees every frame a recognizer takes, as a recorder)
            self._delivery.recorders.append(teacher.write_frames)
            teacher.swap = self.replace_model

    @property
    def model(self) -> Model:
        """The model recognized with now (:meth:`replace_model` changes it)."""
        return self.recognition.model

    async def replace_model(self, model: Model) -> None:
        """Recognize with ``model`` from the next frame on: each session's recognizer
        decides what it has pending first (those events go out); no frame is skipped."""
        async with self._lock:
            await self.recognition.use_model(model)
        log.info("recognizing with a new model: %s", model.references_text())

    async def run(self) -> PipelineStats:
        if self.teacher is not None:
            await self.teacher.open()
        try:
            return await self._serve()
        finally:
            if self.teacher is not None:
                await self.teacher.close()

    async def _serve(self) -> PipelineStats:
        await self._delivery.open()
        port = getattr(self.source, "port", None) if isinstance(self.source, OscSource) else None
        self.reporting.start(port)
        try:
            async with asyncio.TaskGroup() as tg:
                helpers = [tg.create_task(self._ticker(), name="pipeline-status")]
                if self.stop is not None:
                    helpers.append(tg.create_task(self._watch_stop(), name="pipeline-stop"))
                self._delivery.start(tg)
                tg.create_task(self._recognize(helpers), name="pipeline-recognize")
        except BaseExceptionGroup as group:  # one failure (a status callback's, a bug): itself
            if len(group.exceptions) == 1:
                raise group.exceptions[0] from None
            raise
        finally:
            self.stats.elapsed = time.perf_counter() - self.reporting.t0
            self.stats.source = self.source.stats.copy()
            self.stats.kernel_drops = self.reporting.kernel_drops()
            self.stats.sinks = self._delivery.reports()
        if self._error is not None:
            raise self._error
        return self.stats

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
                        await self.recognition.process(batch)
        finally:
            # end of stream (or failure, or cancellation): decide what is pending, deliver
            if not _cancelling():
                async with self._lock:
                    await self.recognition.flush()
                now = time.perf_counter()  # the whole run's figures, last
                fps = self.stats.frames / max(now - self.reporting.t0, 1e-9)
                snapshot = self.reporting.snapshot(fps, self.reporting.kernel_drops())
                self._delivery.report(snapshot.losses, snapshot)
                await self._delivery.end()
            for task in helpers:
                task.cancel()

    async def _ticker(self) -> None:
        last_frames, last_t = 0, time.perf_counter()
        while True:
            await asyncio.sleep(self.status_interval)
            now = time.perf_counter()
            kernel = self.reporting.kernel_drops()  # (every tick: the last outlives the socket)
            if self._idle(now):
                async with self._lock:
                    for name in self._idle(now):
                        log.info("session %r idle: flushing its recognizer", name)
                        await self.recognition.flush(name)
            fps = (self.stats.frames - last_frames) / max(now - last_t, 1e-9)
            last_frames, last_t = self.stats.frames, now
            delivery = self._delivery
            if self.status is not None or delivery.reporters or delivery.observers:
                snapshot = self.reporting.snapshot(fps, kernel)
                delivery.report(snapshot.losses, snapshot)
                if self.status is not None:
                    self.status(snapshot)
            if self._on_stats is not None:
                self._on_stats(self.reporting.stats_now(kernel))

    def _idle(self, now: float) -> list[str]:
        """Sessions to flush: silent for ``idle_flush`` seconds while frames of others
        kept arriving, or all of them once nothing at all came for ``silence_flush``. A
        stall of the whole stream shorter than that (a frozen broker) flushes nothing;
        neither does anything while frames wait in the source's queue."""
        if getattr(self.source, "pending", 0):
            return []
        return self.recognition.idle(now, self.idle_flush, self.silence_flush)

    async def _watch_stop(self) -> None:
        assert self.stop is not None
        await self.stop.wait()
        log.info("stop requested: ending the stream")
        self.reporting.kernel_drops()  # the socket's counter goes with it
        await self.source.close()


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
    on_stats: Callable[[PipelineStats], object] | None = None,
    teacher: Teacher | None = None,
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
    ``on_stats(PipelineStats)`` is called every ``status_interval`` seconds with a copy of
    the whole run's counters as they stand (sessions, source and sinks included).
    ``max_lag`` (seconds, default off) is the load-shedding policy: a frame that waited
    longer than that since its receipt is dropped unprocessed (``shed``, per session,
    logged), so when the process cannot keep up, latency stays bounded and the newest
    frames are recognized; without it the bounded source queue and the socket do the
    dropping (counted too). A source failure (:class:`~streamrec.errors.SourceError`) is
    raised after the recognizers were flushed and the sinks closed. ``teacher``
    (a :class:`~streamrec.live.teaching.Teacher`) records examples from the frames and
    swaps the models it trains in (:meth:`Pipeline.replace_model`).
    """
    pipeline = Pipeline(
        model,
        source,
        sinks,
        status=status,
        stop=stop,
        status_interval=status_interval,
        idle_flush=idle_flush,
        silence_flush=silence_flush,
        max_gap=max_gap,
        max_sessions=max_sessions,
        recognizer_options=recognizer_options,
        max_lag=max_lag,
        on_stats=on_stats,
        teacher=teacher,
    )
    return await pipeline.run()
