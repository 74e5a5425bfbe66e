"""Stage: whole-body detections snapped to the breakpoints of the moving parts.

The body spotter works on a 0.1 s grid of body states, so its spans start and end on grid
times (plus the offsets learned in training). A motion starts where some part starts
moving and ends where some part stops: at a segment breakpoint. :class:`BoundarySnapper`
moves a detection's start to the nearest start of a moving (not still) segment of any
part within ``window_s``, and its end to the nearest end of one, if there is one there;
a span that would become empty or reversed is left as it was.

It only ever sees the symbols decided before the detection (the recognizer feeds them in
decision order), so streaming and one-call recognition snap alike.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

from streamrec.errors import ConfigError, InputError
from streamrec.events import Detection, Symbol


class BoundarySnapper:
    """Recent breakpoints of moving segments, and :meth:`snap` of detections to them.

    ``window_s``: the largest move of a boundary (``0`` disables snapping); ``keep_s``:
    how far back breakpoints are kept (at least the longest span a detection can have).
    """

    def __init__(self, window_s: float, keep_s: float) -> None:
        if not (math.isfinite(window_s) and window_s >= 0):
            raise ConfigError(f"snap window must be a number of seconds >= 0, got {window_s!r}")
        if not (math.isfinite(keep_s) and keep_s >= 0):
            raise ConfigError(f"snap keep_s must be a number of seconds >= 0, got {keep_s!r}")
        self.window_s = float(window_s)
        self.keep_s = float(keep_s)
        self._starts: deque[float] = deque()
        self._ends: deque[float] = deque()

    def reset(self) -> None:
        self._starts.clear()
        self._ends.clear()

    def update(self, event: Symbol | Detection) -> list[Detection]:
        """The stage contract: a decided symbol is remembered (nothing comes out), a
        detection comes out snapped (:meth:`snap`)."""
        if isinstance(event, Symbol):
            self.add(event)
            return []
        if isinstance(event, Detection):
            return [self.snap(event)]
        raise InputError(f"the snapper takes symbols and detections, got {type(event).__name__}")

    def flush(self) -> list[Detection]:
        """End of stream: nothing is pending (a detection is snapped when it comes)."""
        return []

    def add(self, symbol: Symbol) -> None:
        """A decided segment; still ones (``rest``) are not motion boundaries."""
        if self.window_s == 0 or symbol.rest:
            return
        self._starts.append(symbol.start)
        self._ends.append(symbol.end)
        oldest = symbol.end - self.keep_s
        for times in (self._starts, self._ends):
            while times and times[0] < oldest:
                times.popleft()

    def snap(self, detection: Detection) -> Detection:
        """``detection`` with its start and end moved to the nearest breakpoints."""
        start = self._nearest(self._starts, detection.start)
        end = self._nearest(self._ends, detection.end)
        if end <= start or (start == detection.start and end == detection.end):
            return detection
        return dataclasses.replace(detection, start=start, end=end)

    def _nearest(self, times: deque[float], t: float) -> float:
        """The breakpoint nearest ``t`` within the window (ties: the earlier), else ``t``."""
        best, gap = t, math.inf
        for x in times:
            d = abs(x - t)
            if d <= self.window_s and (d < gap or (d == gap and x < best)):
                best, gap = x, d
        return best


class SpanGuard:
    """Last stage of whole-body detections: spans that are sound.

    A detection never starts before the stream's first frame (``origin``) nor ends after
    its ``decided_at``, and never overlaps an earlier detection of its own label (its
    start moves to that one's end). A detection left with no span by these rules repeats
    the earlier one and is dropped (counted in :attr:`merged`).
    """

    def __init__(self, origin: float = -math.inf) -> None:
        self.reset(origin)

    def reset(self, origin: float = -math.inf) -> None:
        self.origin = float(origin)
        self._last_end: dict[str, float] = {}
        self.merged = 0

    def update(self, detection: Detection) -> list[Detection]:
        """The stage contract: ``detection`` made sound (:meth:`check`), or nothing."""
        if not isinstance(detection, Detection):
            raise InputError(f"the span guard takes detections, got {type(detection).__name__}")
        kept = self.check(detection)
        return [] if kept is None else [kept]

    def flush(self) -> list[Detection]:
        """End of stream: nothing is pending."""
        return []

    def check(self, detection: Detection) -> Detection | None:
        start = max(detection.start, self.origin, self._last_end.get(detection.label, -math.inf))
        end = min(detection.end, detection.decided_at)
        if end <= start:
            self.merged += 1
            return None
        self._last_end[detection.label] = max(end, self._last_end.get(detection.label, end))
        if start == detection.start and end == detection.end:
            return detection
        return dataclasses.replace(detection, start=start, end=end)
