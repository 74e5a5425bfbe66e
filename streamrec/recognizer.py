"""The whole recognizer, incremental: frames in, symbols and motion events out.

:class:`Recognizer` checks each block of frames once, before any state moves (shape,
finite coordinates, times increasing; a jump beyond ``max_gap`` starts a new stream), maps
the marker set onto the model's points, runs the paper's symbol chain
(:class:`~streamrec.stages.body_frame.BodyFrame` ->
:class:`~streamrec.stages.segmenter.Segmenter` ->
:class:`~streamrec.stages.symbolizer.Symbolizer`) and hands the block and its symbols to
one spotting method (:class:`~streamrec.spotting.base.SpottingMethod`):

- ``"pose"`` (default): :class:`~streamrec.spotting.body.method.PoseMethod`;
- ``"body"``: :class:`~streamrec.spotting.body.method.BodyMethod`;
- ``"parts"`` (the paper's): :class:`~streamrec.spotting.parts.method.PartsMethod`.

``update(frame, time)`` returns the events decided at that frame; ``update_block`` does
the same for many frames in one call and returns exactly what feeding them one by one
would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Detection, Symbol
from streamrec.gate import FrameGate
from streamrec.limits import MAX_GAP_S
from streamrec.model import METHODS, Model
from streamrec.spotting.base import Event, FrameTimes, SpottingMethod
from streamrec.spotting.body.method import BodyMethod, PoseMethod
from streamrec.spotting.parts.method import PartsMethod
from streamrec.stages.body_frame import BodyFrame
from streamrec.stages.segmenter import Segmenter
from streamrec.stages.symbolizer import Symbolizer

__all__ = ["METHOD_REGISTRY", "Event", "MethodEntry", "Recognizer", "recognize"]


@dataclass(frozen=True)
class MethodEntry:
    """A recognition method: how a recognizer builds its
    :class:`~streamrec.spotting.base.SpottingMethod` (from the model, the stream's
    :class:`~streamrec.spotting.base.FrameTimes` and the recognizer). Whether a model can
    recognize with it is its part's (:meth:`~streamrec.model.Model.part`)."""

    build: Callable[[Model, FrameTimes, Recognizer], SpottingMethod]
    candidates: bool = True  # early candidates come from it


class Recognizer:
    """Recognizes the motions of ``model`` in a stream of frames of ``model.markers``
    (mapped to its skeleton's points first, where it has one).

    ``method`` overrides the model's (``"body"`` or the paper's per-part ``"parts"``);
    ``mode`` the per-part spotting mode (``"spotting"`` or the paper's ``"sequential"``;
    asking for ``"sequential"`` implies ``method="parts"``). With ``method="parts"``,
    ``parts_events`` also returns each part's own detections, not only the fused
    whole-body ones (``part="body"``).

    A frame more than ``max_gap`` seconds after the previous one, or more than
    ``back_gap`` before it (a restarted clock; by default ten frame intervals at the
    model's rate, at least 0.25 s: :func:`~streamrec.limits.back_gap_for`), ends the
    stream: what is pending is decided (its events come first in that call's result),
    the stages start afresh at that frame (:attr:`restarts` counts it) and frame indices
    go on counting. So a time jump costs O(1), never one step per 0.1 s of the gap.
    """

    def __init__(
        self,
        model: Model,
        *,
        mode: str | None = None,
        parts_events: bool = False,
        method: str | None = None,
        symbols: bool = True,
        candidates: bool = False,
        max_gap: float = MAX_GAP_S,
        back_gap: float | None = None,
    ) -> None:
        self.model = model
        sk = model.skeleton_map()
        self._skeleton = None if sk is None or sk.identity else sk
        #: the judge of this stream's frames (shape, coordinates, order, new takes)
        self.gate = FrameGate.of_stream(len(model.markers), model.fps, max_gap, back_gap)
        self.mode = mode or model.per_part.spotter.mode
        if method is None:
            method = "parts" if mode == "sequential" else model.method
        entry = METHOD_REGISTRY.get(method) if isinstance(method, str) else None
        if entry is None:
            raise ConfigError(f"recognition method must be one of {METHODS}, got {method!r}")
        if not model.part(method).trained:
            raise ConfigError(_untrained(method, model))
        self.method = method
        self.parts_events = parts_events
        if candidates and not entry.candidates:
            raise ConfigError("early candidates come from the pose and body methods, not parts")
        self.candidates = bool(candidates)
        # the pose method needs segments only for their symbol events and for snapping
        self.symbols = bool(symbols) or method != "pose" or model.pose.options.snap_s > 0
        # frames a resting part lags behind: the segmenter's confirmation delay
        lookahead = model.segmenter.min_latency_frames(model.fps)
        self._times = FrameTimes(lookahead + 1)
        self._method: SpottingMethod = entry.build(model, self._times, self)
        self._new_stream(method_fresh=True)  # (the method was just built: no second reset)

    def reset(self) -> None:
        """Start a new stream: every stage afresh, frame indices from 0."""
        self._new_stream()

    def _new_stream(self, method_fresh: bool = False) -> None:
        self._reset_stages(method_fresh)
        self._offset = 0  # frames of the streams before the current one (after a restart)
        self._last_t: float | None = None
        self.restarts = 0

    def _reset_stages(self, method_fresh: bool = False) -> None:
        m = self.model
        # one body frame for the stream: the method's parts, then the segmenter's others
        seg = m.parts if self.symbols else ()
        wanted = tuple(dict.fromkeys((*self._method.parts, *seg)))
        self._bf = BodyFrame(m.canonical, wanted, m.fps, m.body_frame)
        self._seg_cols = _columns(wanted, seg)
        self._method_cols = _columns(wanted, self._method.parts)
        self._seg = Segmenter(m.parts, m.fps, m.segmenter)
        self._sym = Symbolizer(m.codebooks, m.symbolizer.still_m, spread=self._method.late_symbols)
        if not method_fresh:
            self._method.reset()
        self._times.reset()
        self._frame = 0
        self._flushed = False

    @property
    def n_frames(self) -> int:
        """Frames fed since the last :meth:`reset` (across restarts after a time gap)."""
        return self._offset + self._frame

    def update(self, positions: np.ndarray, time: float, *, checked: bool = False) -> list[Event]:
        """Feed one frame ``(n_markers, 3)`` metres at ``time`` seconds (``checked``: as in
        :meth:`update_block`)."""
        pos = np.asarray(positions, dtype=np.float64)
        if not checked and pos.shape != (len(self.model.markers), 3):
            raise InputError(
                f"frame has shape {pos.shape}, expected ({len(self.model.markers)}, 3) for the "
                f"model's markers"
            )
        return self.update_block(pos[None], np.array([time], dtype=np.float64), checked=checked)

    def update_block(
        self, positions: np.ndarray, times: np.ndarray, *, checked: bool = False
    ) -> list[Event]:
        """Feed frames ``(n, n_markers, 3)`` at ``times`` ``(n,)``; events in decision order.

        The frames are checked before any state moves: their shape, finite coordinates
        (NaN: a missing marker), finite times increasing except across a gap of more than
        ``max_gap`` (forwards or back), which restarts the stream. Past this check no stage
        checks them again. ``checked=True`` says the caller checked them already, frame by
        frame, as here (the live pipeline does, to count and skip a bad frame and keep the
        rest): only the restarts are found.
        """
        if self._flushed:
            raise InputError("recognizer was flushed; call reset() before a new stream")
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        t = np.array(times, dtype=np.float64)
        cuts = self._takes(pos, t, checked)
        if not cuts:
            return self._update_stream(pos, t)
        events: list[Event] = []
        bounds = sorted({0, *cuts, t.size})
        for lo, hi in pairwise(bounds):
            if lo in cuts:
                events.extend(self._restart())
            events.extend(self._update_stream(pos[lo:hi], t[lo:hi]))
        return events

    def _takes(self, pos: np.ndarray, t: np.ndarray, checked: bool = False) -> list[int]:
        """Check the block (unless ``checked``); the indices where a new stream starts."""
        if not checked:
            self.gate.check_block(pos, t, self.model.markers)
        cuts, self._last_t = self.gate.takes(self._last_t, t)
        return cuts

    def _restart(self) -> list[Event]:
        """End the stream at a time gap: decide what is pending, start the stages afresh."""
        events = self.flush()
        self._offset += self._frame
        self._reset_stages()
        self.restarts += 1
        return events

    def _shifted(self, events: list[Event]) -> list[Event]:
        """Events of the current stream with frame indices counted from the first stream."""
        o = self._offset
        if not o or not events:
            return events
        out: list[Event] = []
        for e in events:
            if isinstance(e, Symbol):
                e = replace(
                    e, start_frame=e.start_frame + o, end_frame=e.end_frame + o,
                    decided_frame=e.decided_frame + o,
                )  # fmt: skip
            elif isinstance(e, Detection) and e.start_frame >= 0:
                e = replace(e, start_frame=e.start_frame + o, end_frame=e.end_frame + o)
            out.append(e)
        return out

    def _update_stream(self, pos: np.ndarray, t: np.ndarray) -> list[Event]:
        return self._shifted(self._update_checked(pos, t))

    def _update_checked(self, pos: np.ndarray, t: np.ndarray) -> list[Event]:
        if self._skeleton is not None:  # the marker set's markers -> canonical points
            pos = np.ascontiguousarray(self._skeleton.apply(pos))
        symbols: list[Symbol] = []
        body = self._bf.update_block(pos, t, checked=True) if self._bf.parts else pos[:, :0]
        if self.symbols:
            cols = self._seg_cols
            segments = self._seg.update_block(body if cols is None else body[:, cols], t,
                                              checked=True)  # fmt: skip
            symbols = self._sym.update_block(segments, self._frame + t.size - 1)
        if t.size == 0:  # nothing fed: no segment, no event, no state moved
            return []
        first = self._frame
        self._frame += t.size
        self._times.add(t, first)
        if first == 0:
            self._method.start(float(t[0]))
        cols = self._method_cols
        return self._method.update(symbols, body if cols is None else body[:, cols], t)

    def flush(self) -> list[Event]:
        """End of stream: everything pending is decided. A second flush returns nothing."""
        if self._flushed:
            return []
        symbols = self._sym.flush(self._seg.flush(), self._frame - 1) if self.symbols else []
        self._flushed = True
        return self._shifted(self._method.flush(symbols, self._frame - 1))


#: name -> :class:`MethodEntry`, one per method of :data:`~streamrec.model.METHODS`
METHOD_REGISTRY: dict[str, MethodEntry] = {
    "pose": MethodEntry(lambda m, times, r: PoseMethod(m, times, candidates=r.candidates)),
    "body": MethodEntry(
        lambda m, times, r: BodyMethod(
            m, times, lookahead=m.segmenter.min_latency_frames(m.fps), candidates=r.candidates
        ),
    ),
    "parts": MethodEntry(
        lambda m, times, r: PartsMethod(m, times, mode=r.mode, parts_events=r.parts_events),
        candidates=False,
    ),
}


def _columns(have: tuple[str, ...], want: tuple[str, ...]) -> slice | np.ndarray | None:
    """Where ``want`` sits in ``have``: None (all of it), a slice (a run of it: a view
    of the body frame, no copy), else the indices."""
    cols = [have.index(p) for p in want]
    if cols == list(range(len(have))):
        return None
    if not cols:
        return slice(0, 0)
    if cols == list(range(cols[0], cols[0] + len(cols))):
        return slice(cols[0], cols[0] + len(cols))
    return np.array(cols, np.int64)


def _untrained(method: str, model: Model) -> str:
    have = [name for name in METHOD_REGISTRY if model.part(name).trained]
    return (
        f"the model was not trained for the {method} method (it has {', '.join(have) or 'none'}); "
        f"train it with that method among its methods (streamrec train --method "
        f"{','.join(dict.fromkeys([model.method, method]))}, TrainOptions(methods=...))"
    )


def recognize(
    model: Model, positions: np.ndarray, times: np.ndarray, **options: object
) -> list[Event]:
    """All events of a recording in one call (equal to streaming it frame by frame)."""
    rec = Recognizer(model, **options)  # type: ignore[arg-type]
    return rec.update_block(positions, times) + rec.flush()
