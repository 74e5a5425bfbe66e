"""What a spotting method is to the :class:`~streamrec.recognizer.Recognizer`, and what
the methods share.

The recognizer checks a block of frames, runs the symbol chain (body frame, segmenter,
symbolizer) and keeps the block's frame times in a :class:`FrameTimes`; a
:class:`SpottingMethod` then turns the block's symbols (and, for the pose method, its
frames) into events. A method knows nothing of restarts, frame offsets or input checks;
the recognizer knows nothing of a method's stages.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

import numpy as np

from streamrec.events import Cancel, Candidate, Detection, Symbol
from streamrec.stages.snapping import BoundarySnapper, SpanGuard

Event = Symbol | Detection | Candidate | Cancel
Found = Detection | Candidate | Cancel


class FrameTimes:
    """The times of the current block's frames (:attr:`times`, the first one stream frame
    :attr:`t0`) and of the last ``keep`` frames before it (:attr:`prev`)."""

    def __init__(self, keep: int) -> None:
        self.keep = int(keep)
        self.reset()

    def reset(self) -> None:
        self._buf = np.empty(max(1024, 4 * self.keep))
        self._len = 0
        self.prev = self._buf[:0]
        self.times = np.zeros(0)
        self.t0 = 0

    def add(self, t: np.ndarray, first: int) -> None:
        """The next block: times ``t``, its first frame stream frame ``first``."""
        n = self._len
        if n + t.size > self._buf.size:
            tail = self._buf[max(0, n - self.keep) : n].copy()
            if tail.size + t.size > self._buf.size:
                self._buf = np.empty(2 * (tail.size + t.size))
            self._buf[: tail.size] = tail
            n = tail.size
        self._buf[n : n + t.size] = t
        self.prev = self._buf[max(0, n - self.keep) : n]
        self.times = self._buf[n : n + t.size]
        self._len = n + t.size
        self.t0 = first

    def time_of(self, frame: int) -> float:
        """Time of stream frame ``frame`` of the block (the block's last time past it)."""
        i = frame - self.t0
        if 0 <= i < self.times.size:
            return float(self.times[i])
        return float(self.times[-1]) if self.times.size else 0.0

    def time_back(self, frame: int, lag: int) -> float:
        """Time of frame ``frame - lag`` (``-inf`` before the stream; ``lag < keep``)."""
        i = frame - lag - self.t0
        if i >= 0:
            return float(self.times[i])
        j = self.prev.size + i
        return float(self.prev[j]) if j >= 0 else -math.inf


def visit_due(
    lo: int,
    hi: int,
    symbols: Sequence[Symbol],
    next_due: Callable[[], int],
    step: Callable[[int, Sequence[Symbol], int, list[Event]], int],
) -> list[Event]:
    """Run ``step(frame, symbols, k, events)`` over frames ``lo..hi-1`` only where
    something happens: a symbol is decided (its ``decided_frame``, in order) or the method's
    ``next_due()`` frame comes; ``step`` consumes the symbols decided by its frame and
    returns the index of the next one."""
    events: list[Event] = []
    k = 0
    f = lo
    while True:
        nxt = next_due()
        if k < len(symbols):
            nxt = min(nxt, symbols[k].decided_frame)
        if nxt >= hi:
            return events
        f = max(f, nxt)
        k = step(f, symbols, k, events)
        f += 1


def visit_remaining(
    symbols: Sequence[Symbol],
    last: int,
    step: Callable[[int, Sequence[Symbol], int, list[Event]], int],
) -> list[Event]:
    """At the end of the stream (its last frame ``last``): ``step`` over the symbols the
    flush decided, each at its frame (``last`` at the earliest)."""
    events: list[Event] = []
    k = 0
    while k < len(symbols):
        k = step(max(last, symbols[k].decided_frame), symbols, k, events)
    return events


class SoundEvents:
    """Whole-body detections snapped to breakpoints (:class:`BoundarySnapper`), then made
    sound (:class:`SpanGuard`); early candidates pass, and one whose detection the guard
    drops is cancelled."""

    def __init__(self, snap: BoundarySnapper) -> None:
        self.snap = snap
        self.guard = SpanGuard()
        self._open: dict[str, Candidate] = {}  # early candidates not yet ended

    def start(self, origin: float) -> None:
        self.guard.reset(origin)

    def add(self, symbol: Symbol) -> None:
        self.snap.add(symbol)

    def __call__(self, found: Sequence[Found]) -> list[Event]:
        out: list[Event] = []
        for d in found:
            if isinstance(d, Candidate):
                self._open[d.label] = d
                out.append(d)
                continue
            if isinstance(d, Cancel):
                self._open.pop(d.label, None)
                out.append(d)
                continue
            kept = self.guard.check(self.snap.snap(d))
            c = self._open.pop(d.label, None)
            if kept is not None:
                out.append(kept)
            elif c is not None:
                out.append(Cancel(c.label, c.start, d.decided_at))
        return out


class SpottingMethod(ABC):
    """One stream's symbols (and body-frame positions) in, events out, in decision order.

    :meth:`reset` builds every stage afresh; :meth:`start` gives the stream's first frame
    time; :meth:`update` takes a checked block (``body (n, len(parts), 3)``: the
    body-frame positions of the method's :attr:`parts`, from the stream's one
    :class:`~streamrec.stages.body_frame.BodyFrame`; ``times (n,)``, already in the
    shared :class:`FrameTimes`) and the symbols the block decided; :meth:`flush` ends the
    stream (``last``: its last stream frame)."""

    #: the parts whose body-frame positions :meth:`update` reads (none: symbols only)
    parts: tuple[str, ...] = ()
    #: whether its symbols may come frames after their segments were decided (each at its
    #: own ``decided_frame``): the recognizer then makes at most one nearest-neighbour
    #: search a frame (:class:`~streamrec.stages.symbolizer.Symbolizer`'s ``spread``)
    late_symbols: bool = False

    @abstractmethod
    def reset(self) -> None: ...

    def start(self, time: float) -> None:  # noqa: B027 (a method may need no origin)
        """The stream's first frame is at ``time`` seconds."""

    @abstractmethod
    def update(
        self, symbols: Sequence[Symbol], body: np.ndarray, times: np.ndarray
    ) -> list[Event]: ...

    @abstractmethod
    def flush(self, symbols: Sequence[Symbol], last: int) -> list[Event]: ...
