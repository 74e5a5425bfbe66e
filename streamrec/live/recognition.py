"""The pipeline's work on each session's frames: checked, fed to the session's recognizer
(created on its first frame, evicted beyond ``max_sessions``), its events to the sink queues."""

from __future__ import annotations

import bisect
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import is_dataclass, replace
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Cancel, Candidate, Detection, Frame, Symbol
from streamrec.gate import FrameGate
from streamrec.limits import FAR_WHY
from streamrec.live.delivery import Delivery, Item
from streamrec.live.logs import RateLimitedLog
from streamrec.live.stats import PipelineStats, SessionStats
from streamrec.model import Model
from streamrec.recognizer import Event, Recognizer

# (the pipeline's logger: its messages come from streamrec.live.pipeline, as before)
log = logging.getLogger("streamrec.live.pipeline")


class Session:
    __slots__ = ("last_time", "received", "recognizer", "stats")

    def __init__(self, recognizer: Recognizer, stats: SessionStats) -> None:
        self.recognizer = recognizer
        self.stats = stats
        self.last_time = -math.inf
        self.received = time.perf_counter()  # receipt of its last frame


_Item = Item


class Recognition:
    """The pipeline's sessions: their frames checked and fed to each session's
    :class:`~streamrec.recognizer.Recognizer` (made on its first frame, evicted beyond
    ``max_sessions``), their events counted and handed to ``delivery``. The options are
    :func:`~streamrec.live.pipeline.run_pipeline`'s (checked there); ``run`` prefixes the
    events' ids."""

    def __init__(
        self,
        model: Model,
        delivery: Delivery,
        stats: PipelineStats,
        *,
        recognizer_options: dict[str, Any],
        max_sessions: int,
        max_lag: float | None,
        max_gap: float,
        resume: Mapping[str, SessionStats] | None,
        run: str,
    ) -> None:
        self.model = model
        self.recognizer_options = recognizer_options
        self.stats = stats
        self.max_sessions = max_sessions
        self.max_lag = max_lag
        self._max_gap = max_gap
        self.gate = self._gate(model)
        self._live: dict[str, Session] = {}
        # taken-over sessions: reported until (s), and per label the last reported end
        self._reported: dict[str, tuple[float, dict[str, float]]] = {}
        self._delivery = delivery
        self._resume: dict[str, SessionStats] = dict(resume or {})
        self._log = RateLimitedLog(log)
        self._arrival = time.perf_counter()  # receipt of the latest frame fed
        self._run = run

    # -- what the pipeline asks -------------------------------------------------------

    @property
    def live(self) -> int:
        """Sessions with a recognizer now."""
        return len(self._live)

    def idle(self, now: float, idle_flush: float | None, silence_flush: float | None) -> list[str]:
        """Sessions to flush: silent for ``idle_flush`` seconds while frames of others
        kept arriving, or all of them once nothing at all came for ``silence_flush``."""
        if silence_flush is not None and now - self._arrival > silence_flush:
            return list(self._live)
        if idle_flush is None:
            return []
        latest = self._arrival
        return [n for n, s in self._live.items() if latest - s.received > idle_flush]

    async def process(self, batch: list[Frame]) -> None:
        """A batch of frames (take-end and handover markers among them), in order."""
        await self._process_with_take_ends(batch)

    async def flush(self, name: str | None = None) -> None:
        """Session ``name``'s recognizer decides what is pending (None: every session's);
        its next frame starts afresh."""
        for one in [name] if name is not None else list(self._live):
            await self._flush_session(one)

    async def use_model(self, model: Model) -> None:
        """Recognize with ``model`` from the next frame on, every session flushed first."""
        if tuple(model.markers) != tuple(self.model.markers):
            raise ConfigError("a new model must have the running model's markers")
        self.model = model
        self.gate = self._gate(model)
        await self.flush()

    def _gate(self, model: Model) -> FrameGate:
        """The judge of ``model``'s frames, as its recognizers judge them: its markers,
        ``max_gap``, and how far a clock may go back and still be late frames (the
        recognizers' ``back_gap`` where given, else ten frames of ``model``'s rate)."""
        back = self.recognizer_options.get("back_gap")
        return FrameGate.of_stream(len(model.markers), model.fps, self._max_gap, back)

    # -- work -------------------------------------------------------------------------

    def _session(
        self, name: str, items: list[_Item], batch_last: dict[str, int] | None = None
    ) -> Session:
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
            s = Session(recognizer, stats)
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
        self.stats.sessions_seen += 1
        return stats

    def _resumed(self, name: str, first: Frame) -> None:
        """Count the frames a dead worker lost of session ``name``, which this one goes
        on with from ``first`` (:attr:`_resume`: what the dead one last reported of it)."""
        before = self._resume.pop(name, None)
        if before is None:
            return
        lost = before.frames_between(first.time, first.frame)
        self.stats.worker_lost += lost
        if lost:
            log.warning(
                "session %r: %d frame(s) lost with the worker that died; going on from "
                "its frame at %.3f s",
                name,
                lost,
                first.time,
            )

    def _evict(self, name: str, items: list[_Item]) -> None:
        s = self._live.pop(name)
        flushed = s.recognizer.flush()
        kept = [k for e in flushed if (k := self._unreported(name, e)) is not None]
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
        ``last_time``), or None; all but the coordinates (:meth:`_checked`). Checked here
        so that a bad frame never reaches (and half-updates) the recognizer's state, nor
        makes a session."""
        last = None if last_time == -math.inf else last_time
        return self.gate.fault(frame.positions, frame.time, last)

    def _checked(
        self, known: Session | None, name: str, frames: list[Frame]
    ) -> tuple[list[Frame], np.ndarray | None, float]:
        """The frames of session ``name`` its recognizer can take (the others counted and
        logged), their positions as one block, and the last one's time. The coordinates
        of the whole group are checked at once, where a recognizer takes them."""
        last = -math.inf if known is None else known.last_time
        good: list[Frame] = []
        for frame in frames:
            why = self._check(last, frame)
            if why is None:
                good.append(frame)
                last = frame.time
            else:
                self._reject(known, name, (frame,), why)
        if not good:
            return good, None, last
        block = good[0].positions[None] if len(good) == 1 else np.stack([f.positions for f in good])
        bad = self.gate.far(block)
        if bad is not None:
            why = FAR_WHY
            for frame in (f for f, b in zip(good, bad.tolist(), strict=True) if b):
                self._reject(known, name, (frame,), why)
            good = [f for f, b in zip(good, bad.tolist(), strict=True) if not b]
            block = block[~bad]
            last = good[-1].time if good else (-math.inf if known is None else known.last_time)
        return good, block, last

    def _reject(self, s: Session | None, session: str, frames: Sequence[Frame], why: str) -> None:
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
            self._reported[name] = (marker.time, dict(marker.reported))
        log.info("session %r: taken over in the fleet (a new recognizer)", name)

    def _unreported(self, name: str, event: Any) -> Any:
        """``event`` of a taken-over session ``name`` as far as its last worker did not
        report it already, or None: a motion ending by the time it had reported (or a
        candidate / cancel of a motion that began before), or a motion that would start
        before the end of the last one of its label it reported (so two of a label never
        overlap across the move) starts at that end, if anything of it is left."""
        got = self._reported.get(name)
        if got is None:
            return event
        until, ends = got
        if isinstance(event, Detection):
            if event.end <= until + 1e-6:
                return None
            last = ends.get(event.label, -math.inf)
            if event.start < last:
                return replace(event, start=last) if event.end > last + 1e-6 else None
            return event
        if isinstance(event, Candidate | Cancel) and event.start < until:
            return None
        return event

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
            good, block, last = self._checked(known, name, frames)
            if not good or block is None:  # (frames that cannot be taken make no session)
                continue
            if self._resume:
                self._resumed(name, good[0])
            s = self._session(name, items, batch_last)
            s.last_time = last
            rec = s.recognizer
            first = rec.n_frames
            restarts = rec.restarts
            t0 = time.perf_counter()
            try:
                # (each frame passed _check, the recognizer's checks: checked once)
                if len(good) == 1:
                    events = rec.update(good[0].positions, good[0].time, checked=True)
                else:
                    stamps = np.array([f.time for f in good], dtype=np.float64)
                    events = rec.update_block(block, stamps, checked=True)
            except InputError as exc:
                self._reject(s, name, good, str(exc))
                continue
            finally:
                self.stats.busy += time.perf_counter() - t0
            if rec.restarts != restarts:
                self._restarted(s, name, rec.restarts - restarts)
            s.received = good[-1].received or time.perf_counter()
            self._arrival = max(self._arrival, s.received)
            ss = s.stats
            if ss.frames == 0:
                ss.first_time = good[0].time
            ss.frames += len(good)
            ss.last_time, ss.last_number = good[-1].time, good[-1].frame
            self.stats.frames += len(good)
            for record in self._delivery.recorders:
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
            self.stats.latency.add_many([done - f.received for f in good if f.received > 0])
        if items:  # (an eviction's flushed events, where the session's frames were refused)
            await self._emit(items)

    def _restarted(self, s: Session, session: str, n: int) -> None:
        self._reported.pop(session, None)
        s.stats.restarts += n
        self.stats.restarts += n
        self._log(
            "restart",
            logging.INFO,
            "session %r: its clock jumped more than %.3g s: a new stream (%d so far)",
            session,
            self.gate.max_gap,
            self.stats.restarts,
        )

    async def _flush_session(self, name: str) -> None:
        s = self._live.pop(name)
        events = s.recognizer.flush()
        await self._emit([(name, e, None) for e in events])
        self._reported.pop(name, None)  # (its next take starts its clock afresh)

    async def _emit(self, items: list[_Item]) -> None:
        st = self.stats
        out: list[_Item] = []
        for name, event, received in items:
            if self._reported:
                unreported = self._unreported(name, event)
                if unreported is None:
                    st.suppressed += 1
                    continue
                event = unreported
            st.events += 1
            if is_dataclass(event) and not isinstance(event, type) and hasattr(event, "id"):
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
            out.append(item)
        await self._delivery.put(out)


def _origin(event: Event, first: int, times: list[float]) -> int:
    """Index within the block of the frame at which ``event`` was decided."""
    if isinstance(event, Symbol):
        i = event.decided_frame - first
    elif isinstance(event, Detection):
        i = bisect.bisect_left(times, event.decided_at)
    else:  # pragma: no cover - the recognizer emits nothing else
        i = len(times) - 1
    return min(max(i, 0), len(times) - 1)
