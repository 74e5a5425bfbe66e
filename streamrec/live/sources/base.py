"""What every live source shares: statistics, a bounded queue, explicit end of stream.

A live source is an async context manager and an async iterator of
:class:`~streamrec.events.Frame`::

    async with OscSource(markers, port=9000) as source:
        async for frame in source:      # ends after `await source.close()`
            ...
    print(source.stats)

:class:`QueueSource` is the base for network sources. The network side (a datagram
callback, an MQTT message loop) calls :meth:`QueueSource._offer` for each decoded frame: it
never blocks (``put_nowait``), drops frames whose time does not increase within their
session (``duplicate`` / ``out_of_order``, because the recognizer needs increasing times;
a clock that goes back by more than ``back_gap`` is a new take and is kept),
and counts and logs a full queue (``dropped``). Nothing is discarded without being counted
in :class:`SourceStats` and logged (rate-limited, so a flood cannot drown the log).

End of stream: :meth:`QueueSource.close` stops the transport; the iterator then yields the
frames still queued and stops. A transport failure (:meth:`QueueSource._fail`) ends the
stream the same way but the iterator raises :class:`~streamrec.errors.SourceError`
(``from`` the cause) instead of stopping.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any, Self

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame
from streamrec.gate import FrameGate, Order
from streamrec.limits import BACK_GAP_S, MAX_GAP_S, MAX_PAYLOAD_BYTES
from streamrec.live.lifecycle import Lifecycle
from streamrec.live.logs import RateLimitedLog
from streamrec.live.sessions import shard_of
from streamrec.live.sources.stats import SourceStats

__all__ = ["QueueSource", "RateLimitedLog", "SourceStats", "until_reading"]


_NEW, _OPEN, _CLOSING, _CLOSED = "new", "open", "closing", "closed"
#: Messages a wake of the transport reads at most while the pipeline keeps up
#: (:meth:`QueueSource._read_budget`).
READ_KEEPING_UP = 8
#: Sessions whose last frame time a source remembers (for its order checks).
TRACKED_SESSIONS = 8192


class QueueSource(Lifecycle):
    """Base class of network sources: bounded queue, order checks, stats, end of stream.

    Subclasses implement :meth:`_open` (start the transport, may raise
    :class:`~streamrec.errors.SourceError`) and :meth:`_shutdown` (stop it), and call
    :meth:`_offer`, :meth:`_malformed`, :meth:`_ignored` and :meth:`_unknown_markers`
    from the network side. ``name`` appears in every log line (``"OSC 127.0.0.1:9000"``).
    """

    def __init__(
        self,
        queue_size: int = 4096,
        *,
        logger: logging.Logger | None = None,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        max_payload: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"queue_size must be a positive integer, got {queue_size!r}")
        self.queue_size = queue_size
        if not isinstance(max_payload, int) or max_payload < 1:
            raise ConfigError(f"max_payload must be a positive integer, got {max_payload!r}")
        #: the judge of each session's frame order (a source knows no marker set)
        self.gate = FrameGate(None, max_gap, back_gap)
        self.max_payload = max_payload
        self._logger = logger or logging.getLogger(type(self).__module__)
        self._log = RateLimitedLog(self._logger)
        self._stats = SourceStats()
        self._queue: asyncio.Queue[Frame | None] | None = None
        self._last_time: dict[str, float] = {}
        self._held: dict[str, Frame] = {}  # a frame per session whose time jumped
        self._state = _NEW
        self._error: SourceError | None = None
        #: ``(i, n)``: take only the sessions of shard ``i`` of ``n`` (:func:`_foreign`);
        #: set by ``run --workers`` and ``nats://...?partition=``
        self.shard: tuple[int, int] | None = None
        self._closing_task: asyncio.Task[None] | None = None

    # -- what subclasses provide ------------------------------------------------------

    @property
    def name(self) -> str:
        return type(self).__name__

    async def _open(self) -> None:
        raise NotImplementedError

    async def _shutdown(self) -> None:
        """Stop the transport (called once, by :meth:`close`)."""

    def _before_close(self) -> None:
        """Take what the transport holds already, while frames are still accepted (a
        socket's buffer: what arrived before the stop is part of the stream)."""

    # -- public API -------------------------------------------------------------------

    @property
    def stats(self) -> SourceStats:
        """The live counters (a :class:`SourceStats`; ``stats.copy()`` for a snapshot)."""
        return self._stats

    @property
    def closed(self) -> bool:
        return self._state in (_CLOSING, _CLOSED)

    @property
    def pending(self) -> int:
        """Frames queued and not yet consumed."""
        return 0 if self._queue is None else self._queue.qsize()

    def _read_budget(self, behind: int) -> int:
        """How many more messages a wake of the transport reads: ``behind`` while the
        pipeline is behind (frames still queued), so it takes each session's frames
        together; ``READ_KEEPING_UP`` while it keeps up, so the first frames of a burst
        are not held back while the rest are decoded (receipt-to-event p99 at 50 x 120 Hz:
        OSC 3.4-5.0 ms reading 256 every wake, MQTT 5.6-7.6 ms reading 32; 1.8 ms with 8)."""
        return behind if self.pending > 0 else READ_KEEPING_UP

    async def start(self) -> None:
        """Open the transport (``async with`` does this)."""
        if self._state != _NEW:
            raise SourceError(f"{self.name}: a source can be started only once")
        self._queue = asyncio.Queue(self.queue_size)
        self._state = _OPEN  # before the transport: its first packets may come at once
        try:
            await self._open()
        except BaseException:
            self._state = _CLOSED
            raise

    async def close(self) -> None:
        """End the stream: stop receiving; iteration yields what is queued, then stops."""
        if self.closed:
            return
        was_open = self._state == _OPEN
        if was_open:
            self._before_close()
        self._state = _CLOSING  # (a takeover under way may still replay frames: _offer)
        try:
            if was_open:
                await self._shutdown()
        finally:
            self._state = _CLOSED
        if self._queue is not None:
            held, self._held = self._held, {}
            for frame in held.values():  # the stream ends: nothing said they were wrong
                self._put(frame, self._last_time.get(frame.session), closing=True)
            # wakes a consumer blocked on an empty queue; a full queue has none waiting
            with contextlib.suppress(asyncio.QueueFull):
                self._queue.put_nowait(None)
        self._logger.info("%s closed: %s", self.name, self._stats)

    def __aiter__(self) -> Self:
        return self

    async def __anext__(self) -> Frame:
        queue = self._queue
        if queue is None:
            raise SourceError(
                f"{self.name}: not started; use `async with source:` or `await source.start()`"
            )
        if self._state == _CLOSED and queue.empty():
            self._end()  # (while it is closing, a takeover may still replay frames)
        item = await queue.get()
        if item is None:
            self._end()
        assert item is not None
        return item

    def _end(self) -> Any:
        if self._error is not None:
            raise self._error
        raise StopAsyncIteration

    # -- called from the network side ---------------------------------------------------

    def _offer(self, frame: Frame, *, replay: bool = False) -> bool:
        """Queue ``frame`` unless its time does not increase or the queue is full
        (``replay``: a frame this source kept and now replays, queued while it closes too,
        so a takeover under way at a stop still reaches the recognizer).

        A time more than ``max_gap`` after the last one, or ``back_gap`` before it (a
        restarted take, or a corrupt time), is held until the
        session's next frame says which clock is right: if that one goes on from it, both
        are a new take (a restarted sender, a clock step) and are queued; if it goes on
        from the old clock, the held frame was a lone outlier (a corrupt time) and is
        dropped (``outlier``). Returns False if ``frame`` was dropped."""
        session = frame.session
        if self._state != _OPEN and not replay:
            return self._put(frame, None)  # counted as dropped after close
        last = self._last_time.get(session)
        held = self._held.pop(session, None)
        if held is not None:
            old_clock = last is not None and self.gate.order(last, frame.time) is Order.NEXT
            if not old_clock and self.gate.order(held.time, frame.time) is Order.NEXT:  # new take
                if not self._put(held, last, closing=replay):
                    return self._put(frame, last, closing=replay)
                last = held.time
            elif frame.time == held.time:  # the jumped frame again: still undecided
                self._held[session] = held
                self._stats.duplicate += 1
                return False
            else:
                self._outlier(held, last)
        order = self.gate.order(last, frame.time)
        if order is Order.NEW_TAKE:
            if len(self._held) >= TRACKED_SESSIONS:
                oldest = next(iter(self._held))
                self._outlier(self._held.pop(oldest), self._last_time.get(oldest))
            self._held[session] = frame
            return True
        if order is not Order.NEXT:
            if order is Order.DUPLICATE:
                self._stats.duplicate += 1
                self._log(
                    "duplicate",
                    logging.WARNING,
                    "%s: dropped a duplicate frame of session %r (time %.6f s again)",
                    self.name,
                    session,
                    frame.time,
                )
            else:
                self._stats.out_of_order += 1
                self._log(
                    "out_of_order",
                    logging.WARNING,
                    "%s: dropped an out-of-order frame of session %r: time %.6f s after %.6f s",
                    self.name,
                    session,
                    frame.time,
                    last,
                )
            return False
        return self._put(frame, last, closing=replay)

    def _put(self, frame: Frame, last: float | None, *, closing: bool = False) -> bool:
        if (self._state != _OPEN and not closing) or self._queue is None:
            self._stats.dropped += 1
            self._log("closed", logging.WARNING, "%s: frame after close dropped", self.name)
            return False
        try:
            self._queue.put_nowait(frame)
        except asyncio.QueueFull:
            self._stats.dropped += 1
            self._log(
                "dropped",
                logging.WARNING,
                "%s: queue full (%d frames), the consumer is too slow: dropped a frame "
                "of session %r at %.6f s (%d dropped so far)",
                self.name,
                self.queue_size,
                frame.session,
                frame.time,
                self._stats.dropped,
            )
            return False
        times = self._last_time
        if last is None and len(times) >= TRACKED_SESSIONS:  # a flood of names: forget
            del times[next(iter(times))]  # the least recently active one's order
        times.pop(frame.session, None)  # (re-inserted: the dict keeps recency order)
        times[frame.session] = frame.time
        self._stats.accepted += 1
        return True

    def forget_session(self, session: str) -> None:
        """Start ``session``'s order check afresh (it went to another worker); a frame held
        for its jumped clock is dropped with it."""
        self._last_time.pop(session, None)
        self._held.pop(session, None)

    def _foreign(self, session: str) -> bool:
        """Whether ``session`` is another worker's (not of :attr:`shard`); counted as
        ``foreign``, to be skipped before decoding."""
        if self.shard is None or shard_of(session, self.shard[1]) == self.shard[0]:
            return False
        self._stats.foreign += 1
        return True

    def _end_take(self, session: str, why: str, received: float = 0.0) -> None:
        """The sender ended ``session``'s take (``why``): a frame held for its jumped clock
        is queued, the session's order check starts afresh, and a
        :meth:`~streamrec.events.Frame.take_end` marker follows on the queue."""
        self._stats.takes_ended += 1
        self._logger.info("%s: session %r: %s: its take ends", self.name, session, why)
        if self._state != _OPEN or self._queue is None:
            return
        held = self._held.pop(session, None)
        if held is not None:
            self._put(held, self._last_time.get(session))
        self._last_time.pop(session, None)
        try:
            self._queue.put_nowait(Frame.take_end(session, why, received))
        except asyncio.QueueFull:
            self._log(
                "take_end",
                logging.WARNING,
                "%s: queue full: the end of session %r's take is not queued (the session "
                "is flushed once idle)",
                self.name,
                session,
            )

    def _outlier(self, frame: Frame, last: float | None) -> None:
        self._stats.outlier += 1
        self._log(
            "outlier",
            logging.WARNING,
            "%s: dropped a lone frame of session %r whose time jumped from %s to %.6f s "
            "while the next went on from the old clock (%d so far)",
            self.name,
            frame.session,
            "-" if last is None else f"{last:.6f}",
            frame.time,
            self._stats.outlier,
        )

    def _malformed(self, reason: str, peer: object = None, size: int | None = None) -> None:
        self._stats.malformed += 1
        origin = f" from {_peer(peer)}" if peer is not None else ""
        length = f" ({size} bytes)" if size is not None else ""
        self._log(
            "malformed",
            logging.WARNING,
            "%s: malformed packet%s%s: %s (%d malformed so far)",
            self.name,
            origin,
            length,
            reason,
            self._stats.malformed,
        )

    def _oversize(self, size: int, peer: object = None) -> bool:
        """Whether a payload of ``size`` bytes is over ``max_payload`` (then counted and
        logged, to be refused before parsing)."""
        if size <= self.max_payload:
            return False
        self._stats.oversize += 1
        origin = f" from {_peer(peer)}" if peer is not None else ""
        self._log(
            "oversize",
            logging.WARNING,
            "%s: refused a payload of %d bytes%s, over max_payload %d (%d refused so far)",
            self.name,
            size,
            origin,
            self.max_payload,
            self._stats.oversize,
        )
        return True

    def _ignored(self, what: str, peer: object = None) -> None:
        self._stats.ignored += 1
        origin = f" from {_peer(peer)}" if peer is not None else ""
        self._log("ignored", logging.INFO, "%s: not a frame%s: %s", self.name, origin, what)

    def _unknown_markers(self, names: tuple[str, ...], session: str) -> None:
        self._stats.unknown_marker += len(names)
        self._log(
            "unknown_marker",
            logging.WARNING,
            "%s: ignored %d marker(s) the model does not have in session %r: %s",
            self.name,
            len(names),
            session,
            ", ".join(names[:5]) + (", ..." if len(names) > 5 else ""),
        )

    def _fail(self, exc: BaseException, what: str) -> None:
        """A transport failure: end the stream; the consumer gets a SourceError."""
        if self.closed:
            return
        error = SourceError(f"{self.name}: {what}: {exc}")
        error.__cause__ = exc
        self._error = error
        self._logger.error("%s: %s: %s", self.name, what, exc)
        self._closing_task = asyncio.get_running_loop().create_task(self.close())


async def until_reading(source: object, stop: asyncio.Event | None = None) -> bool:
    """Wait until a started ``source`` reads: a broker's source once subscribed (its
    ``wait_connected``; its own ``connect_timeout`` bounds the wait), any other at once.
    False if ``stop`` was set first; the source's error if it gave up."""
    connected = getattr(source, "wait_connected", None)
    if connected is None:
        return True
    waiting = asyncio.ensure_future(connected())
    stopped = asyncio.ensure_future(stop.wait()) if stop is not None else None
    try:
        await asyncio.wait({waiting} | ({stopped} if stopped else set()),
                           return_when=asyncio.FIRST_COMPLETED)  # fmt: skip
    finally:
        if stopped is not None:
            stopped.cancel()
        if not waiting.done():
            waiting.cancel()
    if waiting.done() and not waiting.cancelled():
        waiting.result()  # (raises the source's error)
        return True
    return False


def _peer(peer: object) -> str:
    if isinstance(peer, tuple) and len(peer) >= 2:
        return f"{peer[0]}:{peer[1]}"
    return str(peer)
