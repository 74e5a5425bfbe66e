"""Stage: per-part symbols -> *body states*, one per fixed time step (``step_s``).

The body state at step ``k`` (time ``origin + k * step_s``, ``origin`` the stream's first
frame time) holds, for every body part, the symbol of the part's segment covering that
time: a segment ``[start, end]`` covers ``start <= tau <= end`` (at a shared breakpoint,
the earlier segment). A segment inside a rest, time before a part's first segment and
time in a gap (marker lost) give the part's *rest symbol* instead.

A step is emitted once every part's state there is known, and never changes afterwards.
A part's state is known up to the end of its last decided segment; while it is at rest
(its last segment ended at ``REST_ON``) or lost (``RUN_END``), also up to the frame
``now - lookahead``: the segmenter confirms the end of a rest ``lookahead`` frames after
it (:meth:`~streamrec.stages.segmenter.SegmenterOptions.min_latency_frames`), so a still part
does not hold up the others until its rest ends. The states are the same whether the
stream is fed frame by frame or in one block; :func:`body_states` gives them offline.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Symbol
from streamrec.kernels import breakpoints as kb

#: Closing breakpoint flags after which a part is at rest or lost until its next segment.
OPEN_AFTER = kb.REST_ON | kb.RUN_END

#: Slack when comparing step times with segment times (step times are computed).
TIME_EPS = 1e-9


class BodyStates:
    """Turns the symbols of ``parts`` into body states on a ``step_s`` grid.

    ``rest_symbols[p]`` is the state used for part ``p`` when it is at rest or lost.
    :meth:`update` takes the symbols decided since the last call (in decision order) and
    the time up to which a resting part is known; it returns the new steps' states.
    :meth:`flush` ``(end)`` gives the steps up to the stream's last frame time.
    """

    def __init__(
        self, parts: Sequence[str], rest_symbols: Mapping[str, int], step_s: float
    ) -> None:
        if not parts:
            raise ConfigError("body states need at least one body part")
        if not (isinstance(step_s, int | float) and math.isfinite(step_s) and step_s > 0):
            raise ConfigError(f"body step_s must be a positive number of seconds, got {step_s!r}")
        missing = [p for p in parts if p not in rest_symbols]
        if missing:
            raise ConfigError(f"no rest symbol for body parts {missing}")
        self.parts = tuple(parts)
        self.step_s = float(step_s)
        self._index = {p: i for i, p in enumerate(self.parts)}
        self._rest = np.array([rest_symbols[p] for p in self.parts], dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        n = len(self.parts)
        self.origin: float | None = None
        self._step = 0  # next step to emit
        self._pending: list[deque[tuple[float, float, int]]] = [deque() for _ in range(n)]
        # per part: time up to which its state is known; at rest / lost after its last
        # segment (plain lists: they are read on every frame)
        self._known = [-math.inf] * n
        self._open = [True] * n
        self._waiting: bool | None = None  # waiting_for_segments(), until _add or _advance

    @property
    def n_steps(self) -> int:
        """Steps emitted so far."""
        return self._step

    @property
    def rest_symbols(self) -> np.ndarray:
        return self._rest.copy()

    def step_time(self, k: int) -> float:
        """Time of step ``k`` (needs the origin: the first frame's time)."""
        if self.origin is None:
            raise ConfigError("body states have no origin yet: call start(time) first")
        return self.origin + k * self.step_s

    def start(self, time: float) -> None:
        """Set the origin (the stream's first frame time) if not set yet."""
        if self.origin is None:
            self.origin = float(time)
            self._waiting = None

    def update(
        self, symbols: Sequence[Symbol], rest_known: float, *, checked: bool = False
    ) -> list[np.ndarray]:
        """The symbols decided since the last call, and the time up to which a resting
        part is known: the states ``(P,)`` of the steps now known (checked first: nothing
        changes when the input is bad; ``checked=True``: the caller's symbols and time,
        a recognizer's own, need no check)."""
        if checked:
            for s in symbols:
                self._add(s)
            return self._advance(rest_known)
        for s in symbols:
            if not isinstance(s, Symbol):
                raise InputError(f"body states take Symbol events, got {type(s).__name__}")
        if not (isinstance(rest_known, int | float) and not math.isnan(rest_known)):
            raise InputError(f"rest_known must be a time in seconds, got {rest_known!r}")
        for s in symbols:
            self._add(s)
        return self._advance(rest_known)

    def flush(self, end: float) -> list[np.ndarray]:
        """End of stream at ``end`` seconds (the last frame's time): the remaining steps."""
        return self.update((), end)

    def _add(self, symbol: Symbol) -> None:
        """A decided segment of one part."""
        i = self._index.get(symbol.part)
        if i is None:
            return
        state = int(self._rest[i]) if symbol.rest else int(symbol.symbol)
        self._pending[i].append((symbol.start, symbol.end, state))
        self._known[i] = max(self._known[i], float(symbol.end))
        self._open[i] = bool(symbol.end_kind & OPEN_AFTER)
        self._waiting = None

    def ready_until(self, rest_known: float) -> float:
        """Time up to which every part's state is known, given that resting or lost parts
        are known up to ``rest_known``."""
        return min(
            max(k, rest_known) if o else k for k, o in zip(self._known, self._open, strict=True)
        )

    def next_step_time(self) -> float | None:
        return None if self.origin is None else self.step_time(self._step)

    def waiting_for_segments(self) -> bool:
        """True if the next step needs a segment that has not been decided yet (so only a
        new symbol, not the passing of time, can make it ready)."""
        if self._waiting is None:
            t = self.next_step_time()
            if t is None:
                return True
            limit = t - TIME_EPS
            known = zip(self._known, self._open, strict=True)
            self._waiting = any(k < limit and not o for k, o in known)
        return self._waiting

    def _advance(self, rest_known: float) -> list[np.ndarray]:
        """States ``(P,)`` of every step now known, in order (each emitted once)."""
        if self.origin is None:
            return []
        until = self.ready_until(rest_known) + TIME_EPS
        out: list[np.ndarray] = []
        while self.step_time(self._step) <= until:
            out.append(self._state_at(self.step_time(self._step)))
            self._step += 1
            self._waiting = None
        return out

    def _state_at(self, tau: float) -> np.ndarray:
        x = self._rest.copy()
        for i, queue in enumerate(self._pending):
            while queue and queue[0][1] < tau - TIME_EPS:
                queue.popleft()
            if queue and queue[0][0] <= tau + TIME_EPS:
                x[i] = queue[0][2]
        return x


def body_states(
    symbols: Iterable[Symbol],
    parts: Sequence[str],
    rest_symbols: Mapping[str, int],
    step_s: float,
    first_time: float,
    last_time: float,
) -> np.ndarray:
    """All body states ``(K, P)`` of a stream from ``first_time`` to ``last_time``, given
    all its symbols: what :class:`BodyStates` emits over the whole stream."""
    states = BodyStates(parts, rest_symbols, step_s)
    states.start(first_time)
    ordered = sorted(symbols, key=lambda s: (s.end, s.part))
    rows = states.update(ordered, max(last_time, first_time), checked=True)
    if not rows:
        return np.zeros((0, len(parts)), dtype=np.int64)
    return np.stack(rows)
