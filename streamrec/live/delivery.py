"""Events out: every event to every sink, each sink behind its own bounded queue.

:class:`Delivery` is what the pipeline (:mod:`streamrec.live.pipeline`) and the parent of
``run --workers`` (:mod:`streamrec.live.workers`) hand their events to, so both count
the same things the same way: a send that raised (``sink_failures``, logged, the other
sinks go on), the time from a frame's receipt to its event's send returning
(``send_latency``), and what each sink says of its own deliveries (:meth:`reports`).
A full queue makes the caller wait for that sink (back-pressure): nothing is dropped here.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from streamrec.live.logs import RateLimitedLog
from streamrec.live.protocols import EventSink
from streamrec.live.stats import PipelineStats, SinkReport

__all__ = ["SINK_QUEUE", "Delivery", "Item", "takes_session"]

log = logging.getLogger("streamrec.live.pipeline")

#: Events waiting for one sink before the caller waits for it.
SINK_QUEUE = 4096

#: session, event, receipt of the frame it was decided at (``perf_counter``; None: a flush)
Item = tuple[str, Any, float | None]


def takes_session(sink: object) -> bool:
    """Whether ``sink.send`` takes the session (every streamrec sink; a user's may not)."""
    try:
        params = inspect.signature(sink.send).parameters  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return False
    return "session" in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()
    )


class Delivery:
    """The sinks of one run, their queues and their counts (in ``stats``: the run's
    :class:`~streamrec.live.stats.PipelineStats`, whose ``sink_failures`` and
    ``send_latency`` this updates).

    :meth:`open` opens them (a bad one fails before any frame), :meth:`start` starts one
    task per sink in a task group, :meth:`put` queues items for all of them, :meth:`end`
    lets each finish its queue and close."""

    def __init__(self, sinks: Sequence[EventSink], stats: PipelineStats) -> None:
        self.sinks = list(sinks)
        self.stats = stats
        self._queues: list[asyncio.Queue[Item | None]] = [
            asyncio.Queue(SINK_QUEUE) for _ in self.sinks
        ]
        self._with_session = [takes_session(s) for s in self.sinks]
        self._failed = [0] * len(self.sinks)
        self._log = RateLimitedLog(log)
        #: sinks that keep the frames themselves (``record:PATH``)
        self.recorders: list[Callable[[str, Sequence[Any]], object]] = _hooks(
            self.sinks, "write_frames"
        )
        #: sinks that publish the run's losses (``MqttSink.report``)
        self.reporters: list[Callable[[dict[str, int]], object]] = _hooks(self.sinks, "report")
        #: sinks that show the whole status every tick (the live view)
        self.observers: list[Callable[[Any], object]] = _hooks(self.sinks, "observe")

    async def open(self) -> None:
        """Open every sink that has ``open()``; on a failure close them all and raise."""
        try:
            for sink in self.sinks:
                opener = getattr(sink, "open", None)
                if callable(opener):
                    await opener()
        except BaseException:
            await self.close_all()
            raise

    def start(self, tg: asyncio.TaskGroup) -> None:
        for i in range(len(self.sinks)):
            tg.create_task(self._deliver(i), name=f"pipeline-sink-{i}")

    async def put(self, items: Iterable[Item]) -> None:
        """Queue each item for every sink, waiting for a sink whose queue is full."""
        for item in items:
            for queue in self._queues:
                try:
                    queue.put_nowait(item)
                except asyncio.QueueFull:  # a slow sink: wait for it (back-pressure)
                    await queue.put(item)

    async def end(self) -> None:
        """No more items: each sink's task sends what is queued, closes it and ends."""
        for queue in self._queues:
            await queue.put(None)

    async def close_all(self) -> None:
        """Close every sink now (a run that could not start, or was aborted)."""
        for sink in self.sinks:
            try:
                await sink.aclose()
            except Exception as exc:
                log.warning("sink %r failed to close: %s", sink, exc)

    def report(self, losses: dict[str, int], status: Any = None) -> None:
        """Give the run's losses to the sinks that publish them, and ``status`` (a
        :class:`~streamrec.live.stats.PipelineStatus`) to those that show it."""
        for report in self.reporters:
            report(losses)
        if status is not None:
            for observe in self.observers:
                observe(status)

    def wants(self, kind: str) -> bool:
        """Whether some sink sends events of ``kind`` (a sink that does not say: yes)."""
        for sink in self.sinks:
            wants = getattr(sink, "wants", None)
            if not callable(wants) or wants(kind):
                return True
        return False

    def reports(self) -> list[SinkReport]:
        """What became of each sink's events: the sends that raised, and what the sink
        counts itself (``stats``: sent, dropped, unacknowledged, network errors)."""
        out = []
        for i, sink in enumerate(self.sinks):
            st = getattr(sink, "stats", None)
            out.append(
                SinkReport(
                    repr(sink),
                    sent=int(getattr(st, "sent", 0)),
                    failed=self._failed[i],
                    dropped=int(getattr(st, "dropped", 0)),
                    unsent=int(getattr(st, "unsent", 0)),
                    network_errors=int(getattr(st, "network_errors", 0)),
                )
            )
        return out

    async def _deliver(self, i: int) -> None:
        sink, queue, with_session = self.sinks[i], self._queues[i], self._with_session[i]
        hist = self.stats.send_latency
        try:
            while (item := await queue.get()) is not None:
                session, event, received = item
                try:
                    if with_session:
                        await sink.send(event, session)
                    else:  # (a user's sink whose send takes the event alone)
                        await sink.send(event)  # type: ignore[call-arg]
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


def _hooks(sinks: Sequence[object], name: str) -> list[Any]:
    return [h for h in (getattr(s, name, None) for s in sinks) if callable(h)]
