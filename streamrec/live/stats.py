"""What :func:`~streamrec.live.pipeline.run_pipeline` counts and reports: latencies, counters
per session, per sink and for the run, the status snapshot (``latency`` / ``send_latency``:
see :mod:`streamrec.live.pipeline`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from streamrec.errors import ConfigError
from streamrec.events import Detection
from streamrec.live.sources.stats import SourceStats

__all__ = [
    "LatencyHistogram",
    "PipelineStats",
    "PipelineStatus",
    "SessionStats",
    "SinkReport",
]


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

    def copy(self) -> LatencyHistogram:
        out = LatencyHistogram()
        out._counts = list(self._counts)
        out.count, out.max = self.count, self.max
        return out

    def add_many(self, seconds: Sequence[float]) -> None:
        """:meth:`add` each of ``seconds`` (the frames of one block, in one go)."""
        if len(seconds) < 4:
            for v in seconds:
                self.add(v)
            return
        x = np.asarray(seconds, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            i = np.where(
                x <= self.LOW, 0, (np.log(x / self.LOW) * self._scale).astype(np.int64) + 1
            )
        np.minimum(i, self.BINS - 1, out=i)
        for k, n in zip(*np.unique(i, return_counts=True), strict=True):
            self._counts[int(k)] += int(n)
        self.count += len(x)
        top = float(x.max())
        if top > self.max:
            self.max = top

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
    first_time: float = math.nan
    last_time: float = math.nan
    last_number: int = -1
    last_motion: Detection | None = None

    def frames_between(self, time: float, number: int = -1) -> int:
        """Frames of this session that came neither here nor anywhere counted, between its
        last frame and one at ``time`` (sender's frame ``number``, -1 if it sends none):
        the gap in frame numbers where both are known, else the time gap at the session's
        mean frame interval so far (0 if it is not known yet)."""
        if number >= 0 and self.last_number >= 0:
            return max(0, number - self.last_number - 1)
        if self.frames < 2 or not self.last_time > self.first_time:
            return 0
        interval = (self.last_time - self.first_time) / (self.frames - 1)
        return max(0, round((time - self.last_time) / interval) - 1)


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
    ``sessions_seen``: sessions begun (one whose counters were forgotten counts again when
    it comes back); ``sessions_live``: sessions with a recognizer now (in a snapshot);
    ``worker_deaths``: worker processes of ``run --workers`` that died (each replaced by a
    new one that goes on with their sessions from their next frame); ``worker_lost``:
    frames lost with them: of each of their sessions, the frames after the last its
    worker reported (every status interval) up to the first the new worker got;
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
    sessions_seen: int = 0
    sessions_live: int = 0
    worker_deaths: int = 0
    worker_lost: int = 0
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

    def copy(self) -> PipelineStats:
        """A snapshot: the counters, each session's, the source's and the latencies, all
        copied (what a worker sends its parent)."""
        out = replace(self)
        out.sessions = {name: replace(ss) for name, ss in self.sessions.items()}
        out.source = self.source.copy()
        out.sinks = [replace(r) for r in self.sinks]
        out.latency = self.latency.copy()
        out.send_latency = self.send_latency.copy()
        return out

    @property
    def lost(self) -> int:
        """Frames lost on the way in: the sum of :meth:`losses`' frame causes (the source's,
        the kernel's drops, broker gaps, frames shed, frames of a dead worker)."""
        losses = self.losses()
        return sum(losses[k] for k in _FRAME_CAUSES)

    @property
    def undelivered(self) -> int:
        """Events accepted by the pipeline that some sink did not deliver."""
        return sum(r.undelivered for r in self.sinks)

    def losses(self) -> dict[str, int]:
        """Every loss by cause: frames on the way in, then events on the way out."""
        return loss_causes(
            self.source, self.kernel_drops, self.rejected, self.sinks, self.shed, self.worker_lost
        )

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

    def to_json(self) -> dict[str, Any]:
        """Every figure as JSON: the counters, ``lost`` and ``undelivered`` with every
        loss by cause, the source's, each sink's and each session's counters, latencies."""
        nested = ("sessions", "source", "sinks", "latency", "send_latency", "last_motion")
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in nested}
        out.update(
            lost=self.lost,
            undelivered=self.undelivered,
            losses=self.losses(),
            frame_cost=self.frame_cost,
            source=self.source.as_dict(),
            sinks=[asdict(r) for r in self.sinks],
            latency=self.latency.summary(),
            send_latency=self.send_latency.summary(),
            sessions={
                name: {f.name: getattr(ss, f.name) for f in fields(ss) if f.name != "last_motion"}
                for name, ss in self.sessions.items()
            },
        )
        return _finite(out)

    def summary(self) -> str:
        """One line: frames, sessions, events, every loss by cause, latency."""
        src = self.source
        losses = self.losses()
        return (
            f"{self.frames} frames from {self.sessions_seen} session(s) in {self.elapsed:.1f} s, "
            f"{self.motions} motions, {self.segments} segments; received {src.received}, "
            f"lost {self.lost} ({_causes(losses, _FRAME_CAUSES)}), rejected "
            f"{self.rejected}; events undelivered {self.undelivered} "
            f"({_causes(losses, _EVENT_CAUSES)}); latency p50 {_ms(self.latency_p50)} "
            f"p99 {_ms(self.latency_p99)}, recognizer {_us(self.frame_cost)}/frame"
        )


#: Loss causes, as :meth:`PipelineStats.losses` names them.
_FRAME_CAUSES = ("malformed", "oversize", "queue_full", "out_of_order", "duplicate", "outlier",
                 "kernel", "broker_gaps", "shed", "worker_died")  # fmt: skip
_EVENT_CAUSES = ("sink_failed", "sink_dropped", "unacknowledged", "network_errors")


def loss_causes(
    src: SourceStats,
    kernel: int | None,
    rejected: int,
    sinks: Sequence[SinkReport],
    shed: int = 0,
    worker_lost: int = 0,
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
        "worker_died": worker_lost,
        "rejected": rejected,
        "sink_failed": sum(r.failed for r in sinks),
        "sink_dropped": sum(r.dropped for r in sinks),
        "unacknowledged": sum(r.unsent for r in sinks),
        "network_errors": sum(r.network_errors for r in sinks),
    }


def _finite(obj: Any) -> Any:
    """``obj`` with NaN and infinite floats as None (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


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

    @classmethod
    def of(cls, stats: PipelineStats, *, fps: float, sessions: int) -> PipelineStatus:
        """The status of a run whose counters are ``stats`` (source and sinks filled in),
        ``fps`` frames per second lately, ``sessions`` live."""
        return cls(
            elapsed=stats.elapsed,
            fps=fps,
            frames=stats.frames,
            sessions=sessions,
            events=stats.events,
            motions=stats.motions,
            rejected=stats.rejected,
            sink_failures=stats.sink_failures,
            kernel_drops=stats.kernel_drops,
            source=stats.source,
            latency_p50=stats.latency.quantile(0.5),
            latency_p99=stats.latency.quantile(0.99),
            last_motion=stats.last_motion,
            losses=stats.losses(),
        )

    def line(self) -> str:
        """``12.0 s  6000 frames/s  sessions 50  lost 0  ...  last: p07 squat 3.10-4.20 s``,
        most important first (a terminal may cut it)."""
        src = self.source
        lost = sum(self.losses.get(k, 0) for k in _FRAME_CAUSES)
        text = (
            f"{self.elapsed:6.1f} s {self.fps:6.0f} frames/s  sessions {self.sessions}  "
            f"lost {lost}  rejected {self.rejected}  "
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
