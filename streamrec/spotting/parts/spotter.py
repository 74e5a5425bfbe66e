"""Spotting reference motions in the symbol stream of one body part (ALGORITHM.md §4-5).

:class:`Spotter` runs continuous DP (:mod:`streamrec.kernels.cdp`) of every
:class:`Reference` over the part's :class:`~streamrec.events.Symbol` stream and turns the
scores ``A_r(t)`` into :class:`~streamrec.events.Detection` events. Indices below are
0-based positions in the symbol stream since :meth:`Spotter.reset`.

**Candidates.** After input symbol ``t``, reference ``r`` offers the candidate
``(r, s, t, A_r(t))`` when ``A_r(t) <= threshold_r`` and its span ``s..t`` covers at least
``min_len`` symbols, ``s`` being the first matched symbol (the kernel's start). Two spans
*overlap* when they share a symbol index (``s1 <= e2 and s2 <= e1``). Candidate ``c``
*beats* ``d`` when, in this order: its score is lower; its span covers more symbols; its
reference has more symbols; it ends earlier; its reference comes first in the list. So
an exact ``ABC`` beats the exact ``AB`` inside it, and a last primitive repeated by a slow
performer (a CDP stretch at equal score) extends the match rather than ending it.

**Spotting mode** (default). The *pending* candidates never overlap each other. Each
symbol's candidates are offered best first; one enters if it beats every pending
candidate it overlaps, which it then replaces, else it is dropped. A pending candidate
ending at ``e`` is *ripe* after ``horizon`` more symbols (at ``t = e + horizon``: no
later position within the horizon beat it), or when the stream is quiet (below). A ripe
candidate is *confirmed*: emitted once, never retracted. Confirming a match ending at
``e`` suppresses everything overlapping it: the CDP restarts at symbol ``e + 1`` (all
later matches start after ``e``), the pending set is dropped, and the buffered symbols
after ``e`` are replayed exactly as if the spotter had started there. Detections
therefore never overlap, come out in time order, and the same motion cannot fire twice.

**Sequential mode** (the paper's §5, for comparison). The only pending candidate is the
*winner*: the best candidate since the last restart; a later one replaces it only with a
strictly lower score (the end point is the first ``argmin_t A_r(t)`` over all references,
formula 10; ties within one symbol as above). When the winner has not been improved for
``horizon`` symbols (or the stream is quiet) it is reported, the CDP restarts just after
its end and the later symbols are replayed. Unlike spotting mode, a candidate loses to
any better one since the restart, overlapping or not; so a wrong boundary spoils the next
match, as the paper notes. Thresholds of 1.0 accept every score (the paper has no
rejection); lower ones reject like spotting mode.

**Time-out.** The part is *quiet* when no non-rest symbol has arrived for
``timeout_frames`` frames: from the arrival frame ``f_a`` of the latest non-rest symbol
(or of the first symbol), the stream reaches frame ``f_a + timeout_frames`` by
:meth:`Spotter.tick` or by a symbol decided at or after it. Then every pending candidate
is ripe: all are confirmed as far as the rules allow, so a performer who stops still gets
the event. A symbol arriving late first applies the time-outs due before it; results
therefore do not depend on how often ``tick`` is called, only the moment they are returned.

**Rest symbols** are ordinary CDP input (the paper's motion string contains them) and
count towards the horizon, but do not end quiet time: a rest longer than the time-out
confirms pending candidates before the rest symbol itself is matched.

**Times.** A detection spans the segments of its first and last symbols (``start``,
``start_frame`` from the first, ``end``, ``end_frame`` from the last). ``decided_at`` is
the stream time of the decision frame: the arrival frame of the deciding symbol
(``max(symbol.decided_frame, frames seen)``), the time-out frame, or the latest frame at
:meth:`Spotter.flush`. Ticked frames have exact times; between ticks the time is
interpolated, and beyond the latest known frame (last tick or symbol end) extrapolated
with ``fps``, or without ``fps`` taken as that frame's time. Tick each frame before
feeding the symbols decided at it for exact decision times.

**Memory.** A match spans at most ``2 N`` symbols (every CDP step advances the reference
by at least one symbol and the input by at most two), so the buffer keeps the last
``2 max(N) - 1`` symbols plus those of pending candidates: bounded, however long the run.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from streamrec.errors import InputError
from streamrec.events import Detection, Symbol
from streamrec.kernels.cdp import CdpState
from streamrec.spotting.parts.reference import (
    MODES,
    Reference,
    calibrate_threshold,
    check_spotter_options,
    is_int,
    is_real,
)

__all__ = ["MODES", "Reference", "Spotter", "calibrate_threshold", "spot"]


class _Cand(NamedTuple):
    """A candidate; tuple order is the "beats" order (smaller beats larger)."""

    score: float
    neg_span: int
    neg_ref_len: int
    end: int
    ref: int
    start: int


class Spotter:
    """CDP spotting of ``references`` in the symbol stream of body part ``part``.

    ``mode`` is ``"spotting"`` (overlap competition, the streaming method) or
    ``"sequential"`` (the paper's); ``horizon`` (symbols, >= 1) is how long a candidate
    must go unbeaten before it is confirmed; ``timeout_frames`` (>= 1) how many frames
    without a new non-rest symbol confirm pending candidates anyway; ``min_len`` the
    fewest input symbols a match may span; ``fps`` the nominal frame rate, used only to
    time decisions at frames that were never ticked. The rules are in the module docstring.
    """

    def __init__(
        self,
        part: str,
        references: Sequence[Reference],
        *,
        mode: str = "spotting",
        horizon: int = 2,
        timeout_frames: int,
        min_len: int = 1,
        fps: float | None = None,
    ) -> None:
        self.part = part
        self.references = tuple(references)
        self.mode = mode
        self.horizon = horizon
        self.timeout_frames = timeout_frames
        self.min_len = min_len
        self.fps = fps
        check_spotter_options(part, self.references, mode, horizon, timeout_frames, min_len, fps)
        self._thresholds = np.array([r.threshold for r in self.references], dtype=np.float64)
        self._ref_lens = [len(r.symbols) for r in self.references]
        self._max_span = 2 * max(self._ref_lens)
        self.reset()

    def __repr__(self) -> str:
        return (
            f"Spotter({self.part!r}, <{len(self.references)} references>, mode={self.mode!r}, "
            f"horizon={self.horizon}, timeout_frames={self.timeout_frames}, "
            f"min_len={self.min_len}, fps={self.fps})"
        )

    def reset(self) -> None:
        """Forget the stream: the next symbol is index 0 and may start a match."""
        self._cdp = CdpState([r.symbols for r in self.references])
        self._ring: deque[Symbol] = deque()
        self._ring0 = 0  # stream index of _ring[0]
        self._n = 0  # symbols fed
        self._pending: list[_Cand] = []  # sorted by end; sequential mode: 0 or 1 entries
        self._now = -1  # latest frame known (ticks and symbol arrivals)
        self._active: int | None = None  # arrival frame of the latest non-rest symbol
        self._last_arrival = -1
        self._tick: tuple[int, float] | None = None  # last tick (frame, time)
        self._sym_anchor: tuple[int, float] | None = None  # (end_frame, end) of last symbol
        self._flushed = False

    @property
    def n_symbols(self) -> int:
        """Symbols fed since the last reset."""
        return self._n

    @property
    def n_buffered(self) -> int:
        """Symbols currently held to map matches back to segments (bounded)."""
        return len(self._ring)

    @property
    def next_deadline(self) -> int | None:
        """The frame at which the time-out confirms the pending candidates if no non-rest
        symbol arrives first (``tick`` then returns them); None when nothing is pending."""
        if not self._pending or self._active is None:
            return None
        return self._active + self.timeout_frames

    @property
    def candidates(self) -> tuple[Detection, ...]:
        """Provisional, unconfirmed candidates (they may still be beaten or dropped), with
        ``decided_at`` the current time; for low-latency feedback only."""
        if not self._pending:
            return ()
        now = self._time_of(self._now)
        return tuple(self._detection(c, now) for c in self._pending)

    def update(self, symbol: Symbol) -> list[Detection]:
        """Feed the next symbol of the part; returns the detections it confirms."""
        self._check_symbol(symbol)
        arrival = max(int(symbol.decided_frame), self._now)
        out = self._advance(arrival, None)
        self._ring.append(symbol)
        self._n += 1
        self._now = arrival
        self._last_arrival = arrival
        if self._sym_anchor is None or symbol.end_frame >= self._sym_anchor[0]:
            self._sym_anchor = (int(symbol.end_frame), float(symbol.end))
        if not symbol.rest or self._active is None:
            self._active = arrival
        when = self._time_of(arrival)
        out.extend(self._consume(when))
        if self._pending and self._quiet(arrival):
            out.extend(self._resolve_all(when))
        self._trim()
        return out

    def tick(self, frame: int, time: float) -> list[Detection]:
        """Frame ``frame`` at ``time`` seconds has been reached (call every frame, symbol or
        not); returns the detections confirmed by the time-out."""
        if self._flushed:
            return []
        if isinstance(frame, bool) or not is_int(frame):
            raise InputError(f"tick frame must be an int, got {frame!r}")
        if not (is_real(time) and math.isfinite(time)):
            raise InputError(f"tick time must be a finite number, got {time!r}")
        if self._tick is not None and (frame < self._tick[0] or time < self._tick[1]):
            raise InputError(
                f"ticks must not go back: frame {frame} at {time:.6f} s after frame "
                f"{self._tick[0]} at {self._tick[1]:.6f} s"
            )
        out = self._advance(int(frame), float(time))
        self._tick = (int(frame), float(time))
        self._now = max(self._now, int(frame))
        return out

    def flush(self) -> list[Detection]:
        """End of stream: confirm what is pending. A second flush returns nothing."""
        if self._flushed:
            return []
        self._flushed = True
        out = self._resolve_all(self._time_of(self._now))
        self._trim()
        return out

    # -- decisions ---------------------------------------------------------------------

    def _consume(self, when: float) -> list[Detection]:
        """Run the CDP over every buffered symbol it has not seen, confirming by horizon."""
        out: list[Detection] = []
        while self._cdp.t < self._n:
            k = self._cdp.t
            scores, starts = self._cdp.step(self._ring[k - self._ring0].symbol)
            self._offer(k, scores, starts)
            first = self._pending[0] if self._pending else None
            if first is not None and k - first.end >= self.horizon:
                out.append(self._confirm(first, when))
        return out

    def _offer(self, k: int, scores: np.ndarray, starts: np.ndarray) -> None:
        """Candidates of step ``k``, best first, enter the pending set by the mode's rule."""
        cands = []
        for r in np.flatnonzero(scores <= self._thresholds).tolist():
            s = int(starts[r])
            span = k - s + 1
            if span >= self.min_len:
                cands.append(_Cand(float(scores[r]), -span, -self._ref_lens[r], k, r, s))
        if not cands:
            return
        cands.sort()
        if self.mode == "sequential":
            if not self._pending or cands[0].score < self._pending[0].score:
                self._pending = [cands[0]]
            return
        for c in cands:
            # pending candidates end before k, so c overlaps p exactly when c.start <= p.end
            over = [p for p in self._pending if c.start <= p.end]
            if all(c < p for p in over):
                self._pending = [p for p in self._pending if p.end < c.start]
                self._pending.append(c)

    def _confirm(self, c: _Cand, when: float) -> Detection:
        """Emit ``c``; restart the CDP after it so later matches cannot overlap it."""
        det = self._detection(c, when)
        self._pending = []
        self._cdp.reset(c.end + 1)
        return det

    def _resolve_all(self, when: float) -> list[Detection]:
        """Everything pending is ripe (quiet stream, or end of stream)."""
        out: list[Detection] = []
        while self._pending:
            out.append(self._confirm(self._pending[0], when))
            out.extend(self._consume(when))
        return out

    def _quiet(self, frame: int) -> bool:
        return self._active is not None and frame >= self._active + self.timeout_frames

    def _advance(self, frame: int, time: float | None) -> list[Detection]:
        """The clock reaches ``frame`` (at ``time`` if known): apply a time-out due by then."""
        if not self._pending or self._active is None or not self._quiet(frame):
            return []
        due = max(self._active + self.timeout_frames, self._last_arrival)
        if time is not None and due == frame:
            when = time
        elif time is not None:
            when = self._interpolate(due, frame, time)
        else:
            when = self._time_of(due)
        return self._resolve_all(when)

    # -- bookkeeping -------------------------------------------------------------------

    def _detection(self, c: _Cand, when: float) -> Detection:
        first = self._ring[c.start - self._ring0]
        last = self._ring[c.end - self._ring0]
        return Detection(
            self.references[c.ref].label,
            self.part,
            float(first.start),
            float(last.end),
            c.score,
            float(when),
            int(first.start_frame),
            int(last.end_frame),
        )

    def _trim(self) -> None:
        keep = self._n - self._max_span + 1
        if self._pending:
            keep = min(keep, min(p.start for p in self._pending))
        while self._ring and self._ring0 < keep:
            self._ring.popleft()
            self._ring0 += 1

    def _anchor(self, frame: int) -> tuple[int, float] | None:
        """The latest known (frame, time) at or before ``frame`` (else the earliest known)."""
        known = [a for a in (self._tick, self._sym_anchor) if a is not None]
        if not known:
            return None
        before = [a for a in known if a[0] <= frame]
        return max(before) if before else min(known)

    def _time_of(self, frame: int) -> float:
        anchor = self._anchor(frame)
        if anchor is None:
            return math.nan
        if anchor[0] == frame or self.fps is None:
            return anchor[1]
        return anchor[1] + (frame - anchor[0]) / self.fps

    def _interpolate(self, frame: int, tick_frame: int, tick_time: float) -> float:
        """Time of ``frame`` between the latest known frame and a tick at a later frame."""
        anchor = self._anchor(frame)
        if anchor is None or anchor[0] >= tick_frame:
            return self._time_of(frame)
        f0, t0 = anchor
        return t0 + (frame - f0) * (tick_time - t0) / (tick_frame - f0)

    def _check_symbol(self, symbol: Symbol) -> None:
        if self._flushed:
            raise InputError("spotter was flushed; call reset() before feeding a new stream")
        if not isinstance(symbol, Symbol):
            raise InputError(f"expected a Symbol, got {type(symbol).__name__}")
        if symbol.part != self.part:
            raise InputError(
                f"spotter of part {self.part!r} was fed a symbol of part {symbol.part!r}"
            )
        last = self._ring[-1] if self._ring else None
        if last is not None and symbol.end_frame < last.end_frame:
            raise InputError(
                f"symbols must come in time order: a segment ending at frame "
                f"{symbol.end_frame} after one ending at frame {last.end_frame}"
            )


def spot(
    symbols: Sequence[Symbol],
    references: Sequence[Reference],
    *,
    frame_times: Sequence[float] | np.ndarray | None = None,
    **options: Any,
) -> list[Detection]:
    """All detections of one part's ``symbols`` (in order), as a :class:`Spotter` built
    with ``options`` returns them when fed one by one and flushed.

    The part is the symbols' (``options["part"]`` if there are none). With
    ``frame_times`` (the time of every frame 0, 1, ...) each frame is ticked before the
    symbols decided at it, as a live recognizer does, so decision times are exact.
    """
    part = options.pop("part", symbols[0].part if symbols else "part")
    spotter = Spotter(part, references, **options)
    out: list[Detection] = []
    if frame_times is None:
        for sym in symbols:
            out.extend(spotter.update(sym))
    else:
        times = np.asarray(frame_times, dtype=np.float64)
        k = 0
        for frame in range(times.size):
            out.extend(spotter.tick(frame, float(times[frame])))
            while k < len(symbols) and symbols[k].decided_frame <= frame:
                out.extend(spotter.update(symbols[k]))
                k += 1
        for sym in symbols[k:]:
            out.extend(spotter.update(sym))
    out.extend(spotter.flush())
    return out
