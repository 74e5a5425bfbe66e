"""The paper's method: one CDP :class:`Spotter` per body part and motion on the symbol
strings, their detections fused into whole-body events (:class:`Fusion`).

The spotters and the fusion are visited only at the frames where something can happen:
a symbol arrives, a spotter's time-out falls due, or a fusion window closes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamrec.errors import ConfigError
from streamrec.events import Detection, Symbol
from streamrec.model import Model
from streamrec.spotting.base import Event, FrameTimes, SpottingMethod, visit_due, visit_remaining
from streamrec.spotting.parts.fusion import Fusion
from streamrec.spotting.parts.spotter import Reference, Spotter


class PartsMethod(SpottingMethod):
    """Per-part spotting (``mode``: ``"spotting"`` or the paper's ``"sequential"``) and
    fusion; with ``parts_events``, each part's own detections too."""

    def __init__(self, model: Model, times: FrameTimes, *, mode: str, parts_events: bool) -> None:
        self._times = times
        self.parts_events = parts_events
        sp = model.per_part.spotter
        # the paper feeds every symbol to CDP; by default still ones are left out
        self._skip_still = sp.skip_still
        self._spot_opts: dict[str, Any] = {
            "mode": mode,
            "horizon": sp.horizon,
            "timeout_frames": max(1, round(sp.timeout_s * model.fps)),
            "fps": model.fps,
        }
        # one spotter per part and motion, so that a stroke shared by two motions votes
        # for both and the fusion can tell them apart by the other parts
        by_key: dict[tuple[str, str], list[Reference]] = {}
        for r in model.per_part.references:
            by_key.setdefault((r.part, r.label), []).append(
                Reference(r.label, r.symbols, r.threshold)
            )
        if not by_key:
            raise ConfigError("model has no reference patterns")
        self._refs = by_key
        self._parts = [p for p in model.parts if any(k[0] == p for k in by_key)]
        self._fusion_opts = model.per_part.fusion.fusion_kwargs()
        self.reset()

    def reset(self) -> None:
        self._spotters = {
            key: Spotter(key[0], refs, **self._spot_opts) for key, refs in self._refs.items()
        }
        self._by_part: dict[str, list[Spotter]] = {}
        for (part, _), spotter in self._spotters.items():
            self._by_part.setdefault(part, []).append(spotter)
        self._fusion = Fusion(self._parts, **self._fusion_opts)
        self._spot_due: float = math.inf  # earliest spotter time-out (frame)

    def update(self, symbols: Sequence[Symbol], body: np.ndarray, times: np.ndarray) -> list[Event]:
        """Run spotters and fusion over the block's frames, given its symbols (each
        decided at its ``decided_frame``, in order)."""
        lo = self._times.t0
        hi = lo + times.size
        return visit_due(lo, hi, symbols, self._next_due, self._step)

    def flush(self, symbols: Sequence[Symbol], last: int) -> list[Event]:
        events = visit_remaining(symbols, last, self._step)
        for spotter in self._spotters.values():
            events.extend(self._detections(spotter.flush()))
        events.extend(self._fusion.flush())
        return events

    def _step(self, f: int, symbols: Sequence[Symbol], k: int, events: list[Event]) -> int:
        """Frame ``f``: time-outs due, then the symbols decided at ``f``, then fusion."""
        time = self._times.time_of(f)
        for spotter in self._spotters.values():
            d = spotter.next_deadline
            if d is not None and d <= f:
                events.extend(self._detections(spotter.tick(f, time)))
        while k < len(symbols) and symbols[k].decided_frame <= f:
            symbol = symbols[k]
            events.append(symbol)
            for spotter in self._by_part.get(symbol.part, ()):
                events.extend(self._detections(spotter.tick(f, time)))
                if not (self._skip_still and symbol.rest):
                    events.extend(self._detections(spotter.update(symbol)))
            k += 1
        events.extend(self._fusion.tick(time))
        # spotters change only here: keep their earliest time-out for _next_due
        deadlines = [sp.next_deadline for sp in self._spotters.values()]
        self._spot_due = min((d for d in deadlines if d is not None), default=math.inf)
        return k

    def _next_due(self) -> int:
        due = self._spot_due
        close = self._fusion.next_close
        if close is not None:
            # the first frame whose time is past the close time
            i = int(np.searchsorted(self._times.times, close, side="right"))
            due = min(due, self._times.t0 + i)
        return int(due) if due != math.inf else 1 << 62

    def _detections(self, found: Sequence[Detection]) -> list[Event]:
        out: list[Event] = []
        for d in found:
            out.extend(self._fusion.update(d))
            if self.parts_events:
                out.append(d)
        return out
