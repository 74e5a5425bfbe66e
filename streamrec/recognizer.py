"""The whole recognizer, incremental: frames in, symbols and motion events out.

source -> :class:`~streamrec.stages.body_frame.BodyFrame`
-> :class:`~streamrec.stages.segmenter.Segmenter`
-> :class:`~streamrec.stages.symbolizer.Symbolizer` -> then, by ``method``:

- ``"body"`` (default): :class:`~streamrec.stages.body_states.BodyStates` ->
  :class:`~streamrec.spotting.body.spotter.BodySpotter` -> events;
- ``"parts"`` (the paper's): one :class:`~streamrec.spotting.parts.spotter.Spotter` per
  body part and motion -> :class:`~streamrec.spotting.parts.fusion.Fusion` -> events.

``update(frame, time)`` returns the events decided at that frame; ``update_block`` does
the same for many frames in one call and returns exactly what feeding them one by one
would (the numba stages run over the whole block; the per-part stages are then visited
only at the frames where something can happen: a symbol arrives, a spotter's time-out
falls due, or a fusion window closes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from itertools import pairwise
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Cancel, Candidate, Detection, Segment, Symbol
from streamrec.kernels.pose import fastest_speed, project_into
from streamrec.kernels.segment_ops import any_infinite
from streamrec.limits import MAX_GAP_S, SMALL_BLOCK, back_gap_for, is_new_take
from streamrec.model import METHODS, Model
from streamrec.spotting.body.spotter import BodySpotter, PoseCdp
from streamrec.spotting.parts.fusion import Fusion
from streamrec.spotting.parts.spotter import Reference, Spotter
from streamrec.stages.body_frame import BodyFrame
from streamrec.stages.body_states import TIME_EPS, BodyStates
from streamrec.stages.pose import PoseStates, PoseStep
from streamrec.stages.segmenter import Segmenter
from streamrec.stages.snapping import BoundarySnapper, SpanGuard
from streamrec.stages.symbolizer import Symbolizer
from streamrec.training.pose import pose_options, projection_scale

Event = Symbol | Detection | Candidate | Cancel

FUSION_OPTIONS = (
    "min_parts",
    "window_s",
    "weights",
    "min_overlap",
    "late_s",
    "min_parts_by_label",
    "active_parts",
    "intrusion_weight",
)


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
        if not (isinstance(max_gap, int | float) and max_gap > 0) or math.isnan(max_gap):
            raise ConfigError(f"max_gap must be a positive number of seconds, got {max_gap!r}")
        self.max_gap = float(max_gap)
        if back_gap is None:
            back_gap = back_gap_for(model.fps)
        if not (isinstance(back_gap, int | float) and back_gap > 0) or math.isnan(back_gap):
            raise ConfigError(f"back_gap must be a positive number of seconds, got {back_gap!r}")
        self.back_gap = float(back_gap)
        self.mode = mode or model.spotter.get("mode", "spotting")
        if method is None:
            method = "parts" if mode == "sequential" else model.method
        if method not in METHODS:
            raise ConfigError(f"recognition method must be one of {METHODS}, got {method!r}")
        if method == "body" and not model.body_references:
            raise ConfigError("the model has no body references: use method 'parts' or retrain")
        if method == "pose" and (not model.pose_references or model.pose_projection is None):
            raise ConfigError(
                "the model has no pose references (trained by an older streamrec): use "
                "method 'body' or 'parts', or retrain"
            )
        self.method = method
        self.parts_events = parts_events
        if candidates and method == "parts":
            raise ConfigError("early candidates come from the pose and body methods, not parts")
        self.candidates = bool(candidates)
        # the pose method needs segments only for their symbol events and for snapping
        self.symbols = bool(symbols) or method != "pose" or float(model.pose.get("snap_s", 0)) > 0
        fps = model.fps
        sp = model.spotter
        self._timeout_frames = max(1, round(float(sp.get("timeout_s", 0.6)) * fps))
        # the paper feeds every symbol to CDP; by default still ones are left out
        self._skip_still = bool(sp.get("skip_still", False))
        self._spot_opts: dict[str, Any] = {
            "mode": self.mode,
            "horizon": int(sp.get("horizon", 2)),
            "timeout_frames": self._timeout_frames,
            "fps": fps,
        }
        # one spotter per part and motion, so that a stroke shared by two motions votes
        # for both and the fusion can tell them apart by the other parts
        # (built only for the parts method: the body method does not read them)
        by_key: dict[tuple[str, str], list[Reference]] = {}
        for r in model.references if method == "parts" else []:
            by_key.setdefault((r.part, r.label), []).append(
                Reference(r.label, r.symbols, r.threshold)
            )
        self._refs = by_key
        if not self._refs and method == "parts":
            raise ConfigError("model has no reference patterns")
        self._parts = [p for p in model.parts if any(k[0] == p for k in by_key)]
        # the model's fusion settings that Fusion takes (training-only keys are left out)
        self._fusion_opts = {k: v for k, v in model.fusion.items() if k in FUSION_OPTIONS}
        # frames a resting part lags behind: the segmenter's confirmation delay
        self._lookahead = model.segmenter.min_latency_frames(fps)
        self.reset()

    def reset(self) -> None:
        """Start a new stream: every stage afresh, frame indices from 0."""
        self._reset_stages()
        self._offset = 0  # frames of the streams before the current one (after a restart)
        self._last_t: float | None = None
        self.restarts = 0

    def _reset_stages(self) -> None:
        m = self.model
        self._bf = BodyFrame(m.canonical, m.parts, m.fps, m.body_frame)
        self._seg = Segmenter(m.parts, m.fps, m.segmenter)
        self._sym = Symbolizer(m.codebooks, m.symbolizer.still_m)
        self._spotters = {
            key: Spotter(key[0], refs, **self._spot_opts)
            for key, refs in self._refs.items()
            if self.method == "parts"
        }
        self._by_part: dict[str, list[Spotter]] = {}
        for (part, _), spotter in self._spotters.items():
            self._by_part.setdefault(part, []).append(spotter)
        # (the body method feeds it nothing; it still needs parts to be built)
        self._fusion = Fusion(self._parts or list(m.parts), **self._fusion_opts)
        self._states: BodyStates | None = None
        self._body: BodySpotter | None = None
        self._pose: PoseStates | None = None
        self._snap = BoundarySnapper(0.0, 0.0)
        self._guard = SpanGuard()
        self._open: dict[str, Candidate] = {}  # early candidates not yet ended
        if self.method == "pose":
            self._reset_pose()
        if self.method == "body":
            b = m.body
            step = float(b["step_s"])
            self._states = BodyStates(m.parts, {p: m.body_rest for p in m.parts}, step)
            self._body = BodySpotter(
                m.body_references,
                m.body_tables,
                np.full(len(m.parts), m.body_rest, np.int64),
                step_s=step,
                horizon=max(0, round(float(b["horizon_s"]) / step)),
                overlap=float(b["overlap"]),
                start_offset_s=float(b.get("start_offset_s", 0.0)),
                end_offset_s=float(b.get("end_offset_s", 0.0)),
                hold=bool(b.get("hold", False)),
                cover=bool(b.get("cover", False)),
                candidates=self.candidates,
            )
            # breakpoints kept: back to the earliest start a detection can be given when it
            # is confirmed. A span is at most twice its reference (CDP's slope limit); it is
            # confirmed a horizon after its end, with hold at most 2 * longest later still;
            # states lag the stream by the lookahead; offsets and the window move its start
            window = float(b.get("snap_s", 0.0))
            longest = max(len(r.states) for r in m.body_references) * step
            lag = self._lookahead / m.fps + max(0.0, -float(b.get("start_offset_s", 0.0)))
            keep = 4 * longest + float(b["horizon_s"]) + lag + 2 * window + step
            self._snap = BoundarySnapper(window, keep)
        # frame times: the current block and, before it, at least the last lookahead + 1
        self._tbuf = np.empty(max(1024, 4 * (self._lookahead + 1)))
        self._tlen = 0
        self._prev_times = self._tbuf[:0]  # the last frame times before the current block
        self._frame = 0
        self._times = np.zeros(0)  # times of the current block, for decision times
        self._t0 = 0  # stream frame of the block's first frame
        self._spot_due: float = math.inf  # earliest spotter time-out (frame)
        self._flushed = False

    def _reset_pose(self) -> None:
        m = self.model
        o = m.pose
        grid = pose_options(o)
        self._pose_bf = BodyFrame(m.canonical, m.pose_parts, m.fps, m.body_frame)
        self._pose = PoseStates(len(m.pose_parts), grid)
        self._body = BodySpotter(
            m.pose_references,
            cdp=PoseCdp.shared([r.states for r in m.pose_references]),
            step_s=grid.step_s,
            horizon=max(0, round(float(o["horizon_s"]) / grid.step_s)),
            overlap=float(o["overlap"]),
            start_offset_s=float(o.get("start_offset_s", 0.0)),
            end_offset_s=float(o.get("end_offset_s", 0.0)),
            hold=bool(o.get("hold", False)),
            cover=bool(o.get("cover", False)),
            rank=str(o.get("rank", "ratio")),
            unexplained=float(o.get("unexplained", 1.0)),
            min_moving=float(o.get("min_moving", 0.0)),
            hold_progress=float(o.get("hold_progress", 0.0)),
            hold_margin=float(o.get("hold_margin", np.inf)),
            candidates=self.candidates,
            moving_share=float(o.get("moving_share", 1.0)),
            anchor_gap=max(0, round(float(o.get("anchor_gap_s", 0.0)) / grid.step_s)),
            anchor_factor=float(o.get("anchor_factor", 1.5)),
            min_excursion=float(o.get("min_excursion", 0.0)),
        )
        self._still_speed = float(o.get("still_speed", 0.0))
        self._grid = grid
        self._n_pose_parts = len(m.pose_parts)
        assert m.pose_projection is not None
        mean, basis = m.pose_projection
        self._projection = (mean, basis, projection_scale(basis))
        window = float(o.get("snap_s", 0.0))
        longest = max(len(r.states) for r in m.pose_references) * grid.step_s
        keep = 4 * longest + float(o["horizon_s"]) + max(0.0, -float(o.get("start_offset_s", 0.0)))
        self._snap = BoundarySnapper(window, keep + 2 * window + grid.step_s)

    @property
    def n_frames(self) -> int:
        """Frames fed since the last :meth:`reset` (across restarts after a time gap)."""
        return self._offset + self._frame

    def update(self, positions: np.ndarray, time: float) -> list[Event]:
        """Feed one frame ``(n_markers, 3)`` metres at ``time`` seconds."""
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (len(self.model.markers), 3):
            raise InputError(
                f"frame has shape {pos.shape}, expected ({len(self.model.markers)}, 3) for the "
                f"model's markers"
            )
        return self.update_block(pos[None], np.array([time], dtype=np.float64))

    def update_block(self, positions: np.ndarray, times: np.ndarray) -> list[Event]:
        """Feed frames ``(n, n_markers, 3)`` at ``times`` ``(n,)``; events in decision order.

        The times are checked before any state moves: finite, increasing, except across a
        gap of more than ``max_gap`` (forwards or back), which restarts the stream.
        """
        if self._flushed:
            raise InputError("recognizer was flushed; call reset() before a new stream")
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        t = np.array(times, dtype=np.float64)
        cuts = self._takes(pos, t)
        if not cuts:
            return self._update_stream(pos, t)
        events: list[Event] = []
        bounds = sorted({0, *cuts, t.size})
        for lo, hi in pairwise(bounds):
            if lo in cuts:
                events.extend(self._restart())
            events.extend(self._update_stream(pos[lo:hi], t[lo:hi]))
        return events

    def _takes(self, pos: np.ndarray, t: np.ndarray) -> list[int]:
        """Check the block's shapes and times; the indices where a new stream starts."""
        n_markers = len(self.model.markers)
        if pos.ndim != 3 or pos.shape[1:] != (n_markers, 3):
            raise InputError(f"frames have shape {pos.shape}, expected (n, {n_markers}, 3)")
        if t.shape != (pos.shape[0],):
            raise InputError(f"{pos.shape[0]} frames but times has shape {t.shape}")
        if t.size == 0:
            return []
        if any_infinite(pos.reshape(-1)):  # (NaN is a missing marker; inf is no position)
            f, m = (int(i[0]) for i in np.nonzero(np.isinf(pos).any(axis=2)))
            raise InputError(
                f"frame {f} of the block has an infinite coordinate (marker "
                f"{self.model.markers[m]!r}); a missing marker is NaN"
            )
        if t.size <= SMALL_BLOCK:  # live frames, a few at a time: the same checks on floats
            xs = t.tolist()
            for x in xs:
                if not math.isfinite(x):
                    raise InputError(f"frame time {x!r} is not finite")
            cuts = []
            last = self._last_t
            for i, x in enumerate(xs):
                take = last is not None and is_new_take(last, x, self.max_gap, self.back_gap)
                if last is not None and not take and x <= last:
                    raise InputError(
                        f"frame time {x:.6f} s does not increase (previous {last:.6f} s)"
                    )
                if take:
                    cuts.append(i)
                last = x
            self._last_t = last
            return cuts
        if not np.isfinite(t).all():
            i = int(np.flatnonzero(~np.isfinite(t))[0])
            raise InputError(f"frame time {t[i]!r} is not finite")
        prev = np.empty_like(t)
        prev[0] = t[0] - 1.0 if self._last_t is None else self._last_t
        prev[1:] = t[:-1]
        jump = (t - prev > self.max_gap) | (prev - t > self.back_gap)
        if self._last_t is None:
            jump[0] = False  # the stream's first frame follows nothing
        back = ~jump & (t <= prev)
        if back.any():
            i = int(np.flatnonzero(back)[0])
            raise InputError(
                f"frame time {t[i]:.6f} s does not increase (previous {prev[i]:.6f} s)"
            )
        self._last_t = float(t[-1])
        return [int(i) for i in np.flatnonzero(jump)]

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
                    decided_at=e.decided_at + o,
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
        if self.symbols:
            feats = self._bf.update_block(pos, t)  # checks the frames' shape and their times
            segments = self._seg.update_block(feats, t)
        else:  # the pose body frame checks the frames below
            segments = []
        if t.size == 0:  # nothing fed: no segment, no event, no state moved
            return []
        first = self._frame
        self._frame += t.size
        self._keep_times(t)
        if self._pose is not None:
            if first == 0:
                assert self._body is not None
                self._body.reset(float(t[0]))
                self._guard.reset(float(t[0]))
            steps = self._pose.update_block(self._pose_bf.update_block(pos, t), t)
            self._t0 = first
            return self._pose_visit(segments, steps, first)
        if self._states is not None and self._body is not None and first == 0:
            self._states.start(float(t[0]))
            self._body.reset(float(t[0]))
            self._guard.reset(float(t[0]))
        self._t0 = first
        return self._visit(segments, first, first + t.size)

    def _keep_times(self, t: np.ndarray) -> None:
        """Append the block's times to the buffer; ``_times`` and ``_prev_times`` view it."""
        keep = self._lookahead + 1
        n = self._tlen
        if n + t.size > self._tbuf.size:
            tail = self._tbuf[max(0, n - keep) : n].copy()
            if tail.size + t.size > self._tbuf.size:
                self._tbuf = np.empty(2 * (tail.size + t.size))
            self._tbuf[: tail.size] = tail
            n = tail.size
        self._tbuf[n : n + t.size] = t
        self._prev_times = self._tbuf[max(0, n - keep) : n]
        self._times = self._tbuf[n : n + t.size]
        self._tlen = n + t.size

    def flush(self) -> list[Event]:
        """End of stream: everything pending is decided. A second flush returns nothing."""
        if self._flushed:
            return []
        return self._shifted(self._flush_stream())

    def _flush_stream(self) -> list[Event]:
        events: list[Event] = []
        last = self._frame - 1
        segments = self._seg.flush() if self.symbols else []
        if self._pose is not None:
            self._flushed = True
            return self._pose_flush(segments, last)
        k = 0
        while k < len(segments):
            k = self._step(max(last, segments[k].decided_at), segments, k, events)
        if self._states is not None and self._body is not None:
            end = self._time_of(last)
            for x in self._states.advance(end):
                events.extend(self._sound(self._body.step(x, end, checked=False)))
            events.extend(self._sound(self._body.flush(end)))
        for spotter in self._spotters.values():
            events.extend(self._detections(spotter.flush()))
        events.extend(self._fusion.flush())
        self._flushed = True
        return events

    # --- the per-part stages, at the frames where something happens -----------------
    def _time_of(self, frame: int) -> float:
        i = frame - self._t0
        if 0 <= i < self._times.size:
            return float(self._times[i])
        return float(self._times[-1]) if self._times.size else 0.0

    def _visit(self, segments: Sequence[Segment], lo: int, hi: int) -> list[Event]:
        """Run spotters and fusion over frames ``lo..hi-1``, given the block's segments
        (each confirmed at its ``decided_at`` frame, in order)."""
        events: list[Event] = []
        k = 0
        f = lo
        while True:
            nxt = self._next_due()
            if k < len(segments):
                nxt = min(nxt, segments[k].decided_at)
            if nxt >= hi:
                return events
            f = max(f, nxt)
            k = self._step(f, segments, k, events)
            f += 1

    def _time_back(self, f: int) -> float:
        """Time of frame ``f - lookahead`` (``-inf`` before the stream)."""
        g = f - self._lookahead
        i = g - self._t0
        if i >= 0:
            return float(self._times[i])
        j = self._prev_times.size + i
        return float(self._prev_times[j]) if j >= 0 else -math.inf

    def _body_step(self, f: int, segments: Sequence[Segment], k: int, events: list[Event]) -> int:
        """Frame ``f``, body method: the symbols confirmed at ``f``, then the steps known."""
        assert self._states is not None and self._body is not None
        time = self._time_of(f)
        while k < len(segments) and segments[k].decided_at <= f:
            symbol = self._sym.update(segments[k])
            events.append(symbol)
            self._states.add(symbol)
            self._snap.add(symbol)
            k += 1
        for x in self._states.advance(self._time_back(f)):
            events.extend(self._sound(self._body.step(x, time, checked=False)))
        return k

    def _sound(self, found: Sequence[Detection | Candidate | Cancel]) -> list[Event]:
        """Whole-body detections snapped, then made sound (:class:`SpanGuard`); early
        candidates pass, and one whose detection the guard drops is cancelled."""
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
            kept = self._guard.check(self._snap.snap(d))
            c = self._open.pop(d.label, None)
            if kept is not None:
                out.append(kept)
            elif c is not None:
                out.append(Cancel(c.label, c.start, d.decided_at))
        return out

    # --- the pose method ---------------------------------------------------------------
    def _symbols_until(self, f: int, segments: Sequence[Segment], k: int, out: list[Event]) -> int:
        while k < len(segments) and segments[k].decided_at <= f:
            symbol = self._sym.update(segments[k])
            out.append(symbol)
            self._snap.add(symbol)
            k += 1
        return k

    def _pose_visit(
        self, segments: Sequence[Segment], steps: Sequence[PoseStep], first: int
    ) -> list[Event]:
        """Symbols and pose steps of a block, each at the frame that decided it."""
        assert self._body is not None
        events: list[Event] = []
        k = 0
        for st in steps:
            f = first + st.frame
            k = self._symbols_until(f, segments, k, events)
            events.extend(self._pose_step(st, self._time_of(f)))
        self._symbols_until(1 << 62, segments, k, events)
        return events

    def _pose_step(self, st: PoseStep, decided_at: float) -> list[Event]:
        assert self._body is not None
        # the rule that trimmed the references and measured their share of moving steps
        g = self._grid
        speed = fastest_speed(st.pose, self._n_pose_parts, g.velocity_weight, g.velocity_scale)
        moving = bool(speed >= self._still_speed)
        mean, basis, scale = self._projection
        x = np.empty(basis.shape[1])
        project_into(st.pose, mean, basis, scale, x)
        return self._sound(self._body.step(x, decided_at, checked=False, moving=moving))

    def _pose_flush(self, segments: Sequence[Segment], last: int) -> list[Event]:
        assert self._pose is not None and self._body is not None
        events: list[Event] = []
        self._symbols_until(1 << 62, segments, 0, events)
        end = self._time_of(last)
        for st in self._pose.flush():
            events.extend(self._pose_step(st, end))
        events.extend(self._sound(self._body.flush(end)))
        return events

    def _body_due(self) -> int:
        """First frame of the block at which the next body step becomes known by the
        passing of time alone (resting parts), or never."""
        assert self._states is not None
        tau = self._states.next_step_time()
        if tau is None or self._states.waiting_for_segments():
            return 1 << 62
        target = tau - TIME_EPS
        times = self._times
        if times.size and times[-1] < target:
            return 1 << 62  # not within this block
        prev = self._prev_times
        if times.size and (times[0] >= target) and prev.size and prev[-1] >= target:
            i = int(np.searchsorted(prev, target, side="left"))
            return self._t0 - prev.size + i + self._lookahead
        i = int(np.searchsorted(times, target, side="left"))
        return self._t0 + i + self._lookahead

    def _step(self, f: int, segments: Sequence[Segment], k: int, events: list[Event]) -> int:
        """Frame ``f``: time-outs due, then the symbols confirmed at ``f``, then fusion."""
        if self._states is not None:
            return self._body_step(f, segments, k, events)
        time = self._time_of(f)
        for spotter in self._spotters.values():
            d = spotter.next_deadline
            if d is not None and d <= f:
                events.extend(self._detections(spotter.tick(f, time)))
        while k < len(segments) and segments[k].decided_at <= f:
            symbol = self._sym.update(segments[k])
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
        if self._states is not None:
            return self._body_due()
        due = self._spot_due
        close = self._fusion.next_close
        if close is not None:
            # the first frame whose time is past the close time
            i = int(np.searchsorted(self._times, close, side="right"))
            due = min(due, self._t0 + i)
        return int(due) if due != math.inf else 1 << 62

    def _detections(self, found: Sequence[Detection]) -> list[Event]:
        out: list[Event] = []
        for d in found:
            out.extend(self._fusion.update(d))
            if self.parts_events:
                out.append(d)
        return out


def recognize(
    model: Model, positions: np.ndarray, times: np.ndarray, **options: object
) -> list[Event]:
    """All events of a recording in one call (equal to streaming it frame by frame)."""
    rec = Recognizer(model, **options)  # type: ignore[arg-type]
    return rec.update_block(positions, times) + rec.flush()
