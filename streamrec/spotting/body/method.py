"""The whole-body methods: a :class:`BodySpotter` over the body's states on a fixed time
grid, then snapping and sound spans (:class:`~streamrec.spotting.base.SoundEvents`).

- :class:`PoseMethod` (``"pose"``, the default): the states are pose vectors of the
  frames themselves (:class:`~streamrec.stages.pose.PoseStates`), projected on the
  model's principal axes; symbols only feed the snapper.
- :class:`BodyMethod` (``"body"``): the states are the parts' primitive-motion symbols
  (:class:`~streamrec.stages.body_states.BodyStates`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from streamrec.events import Symbol
from streamrec.kernels.pose import fastest_speed, project_into
from streamrec.model import Model, PoseModel
from streamrec.model_options import PoseMethodOptions, pose_options
from streamrec.spotting.base import (
    Event,
    FrameTimes,
    SoundEvents,
    SpottingMethod,
    visit_due,
    visit_remaining,
)
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.decoder import SegmentDecoder
from streamrec.spotting.body.spotter import BodyReference, BodySpotter
from streamrec.stages.body_states import TIME_EPS, BodyStates
from streamrec.stages.pose import PoseStates, PoseStep, projection_scale
from streamrec.stages.snapping import BoundarySnapper


def pose_spotter(
    references: Sequence[BodyReference],
    options: PoseMethodOptions,
    *,
    candidates: bool = False,
    cdp: PoseCdp | None = None,
) -> BodySpotter:
    """The pose method's spotter of ``references`` with the decision options of a model's
    ``pose`` section. ``cdp`` (default: a new one over the references' poses; a
    recognizer's is :func:`pose_cdp`'s, which every spotter of one model shares) is the CDP
    over them."""
    o = options
    step = o.step_s
    return BodySpotter(
        references,
        cdp=cdp if cdp is not None else PoseCdp([r.states for r in references]),
        **o.spotter_options(),
        rank=o.rank,
        unexplained=o.unexplained,
        min_moving=o.min_moving,
        hold_progress=o.hold_progress,
        hold_margin=o.hold_margin,
        candidates=candidates,
        moving_share=o.moving_share,
        anchor_gap=max(0, round(o.anchor_gap_s / step)),
        anchor_factor=o.anchor_factor,
        min_excursion=o.min_excursion,
        reject=o.reject,
    )


def segment_decoder(
    references: Sequence[BodyReference],
    options: PoseMethodOptions,
    *,
    candidates: bool = False,
    cdp: PoseCdp | None = None,
) -> SegmentDecoder:
    """The pose method's segment decoder of ``references`` with the costs of a model's
    ``pose`` section (in units of the references' median threshold) and its grid."""
    o = options
    step = o.step_s
    thresholds = np.array([r.threshold for r in references])
    unit = float(np.median(thresholds))
    return SegmentDecoder(
        references,
        cdp if cdp is not None else PoseCdp([r.states for r in references]),
        step_s=step,
        filler=o.filler * unit,
        rest=o.rest_filler * unit,
        segment=o.segment_cost * unit,
        hold=o.hold_cost * unit,
        skip=o.skip_cost * unit,
        stretch=o.stretch,
        confirm=max(0, round(o.confirm_s / step)),
        tolerance=max(0, round(o.tolerance_s / step)),
        start_offset_s=o.segment_start_offset_s,
        end_offset_s=o.segment_end_offset_s,
        candidates=candidates,
        weights=(unit / thresholds) ** o.threshold_weight,
        runs=o.runs,
    )


def pose_cdp(pose: PoseModel) -> PoseCdp:
    """A fresh CDP over the pose references, reading the reference arrays of the one
    template the model's pose part keeps (``pose.runtime``): every session's recognizer
    of a model shares them."""
    template = pose.runtime.get("pose_cdp")
    if template is None:
        template = pose.runtime["pose_cdp"] = PoseCdp([r.states for r in pose.references])
    return template.fresh()


def spread_lags(frames_per_step: float) -> tuple[int, int, int, int]:
    """The frames after the one that closes a pose step at which the decoder takes its
    distances, the upper half of its step, the lower half and its decisions. Where a step
    holds five frames or more (120 Hz on the 0.05 s grid), each part runs on a frame of
    its own after the pose's: a live frame then carries a fifth of a step, not a whole
    one, and a decision comes four frames (33 ms) later. Where frames are fewer (60 Hz on
    the 0.05 s grid, 15-30 Hz on the 0.1 s one), a frame's time is long beside a step's
    work, and a decision would come 2-4 frames (50-130 ms) later: all at once, at the frame
    that closes the step."""
    return (1, 2, 3, 4) if math.floor(frames_per_step + 1e-9) >= 5 else (0, 0, 0, 0)


class _Pending:
    """A step's projected pose awaiting the decoder, its next part (0: ``prepare``, 1 and
    2: the upper and lower halves of its ``step``, 3: ``decide``) due at frame
    ``due[part]``."""

    __slots__ = ("due", "moving", "part", "x")

    def __init__(self, x: np.ndarray, moving: bool, due: tuple[int, ...]) -> None:
        self.x, self.moving, self.due = x, moving, due
        self.part = 0


class PoseMethod(SpottingMethod):
    """CDP over the body-frame pose (module docstring); ``candidates``: early events.
    Where the source gives several frames a step, a step's work is spread over frames
    (:func:`spread_lags`), in one block as frame by frame."""

    #: its symbols only go out and mark boundaries to snap to, which its decisions (a
    #: step's confirmation later) find there still
    late_symbols = True

    def __init__(self, model: Model, times: FrameTimes, *, candidates: bool) -> None:
        self.model = model
        self._times = times
        o = model.pose.options
        self._grid = grid = pose_options(o)
        self._candidates = candidates
        self._still_speed = o.still_speed
        self.parts = model.pose.parts
        self._n_parts = len(self.parts)
        assert model.pose.projection is not None
        mean, basis = model.pose.projection
        self._projection = (mean, basis, projection_scale(basis))
        #: frames from a step's close to its distances, its step's halves, its decisions
        self._lags = spread_lags(grid.step_s * model.fps)
        self._spread = min(self._lags) > 0
        self._snap_window = o.snap_s
        longest = max(len(r.states) for r in model.pose.references) * grid.step_s
        lead = max(0.0, -o.start_offset_s)
        self._snap_keep = 4 * longest + o.horizon_s + lead + self._lags[-1] / model.fps
        self.reset()

    def reset(self) -> None:
        m = self.model
        self._pose = PoseStates(self._n_parts, self._grid)
        pose = m.pose
        make = segment_decoder if pose.options.decoder == "segments" else pose_spotter
        self._body = make(pose.references, pose.options, candidates=self._candidates,
                          cdp=pose_cdp(pose))  # fmt: skip
        w = self._snap_window
        self._sound = SoundEvents(BoundarySnapper(w, self._snap_keep + 2 * w + self._grid.step_s))
        self._pending: deque[_Pending] = deque()
        self._ran = 0  # the frame of the latest decoder work

    def start(self, time: float) -> None:
        self._body.reset(time)
        self._sound.start(time)

    def update(self, symbols: Sequence[Symbol], body: np.ndarray, times: np.ndarray) -> list[Event]:
        """Symbols and pose steps of the block, each at the frame that decided it."""
        steps = self._pose.update_block(body, times, checked=True)
        first = self._times.t0
        events: list[Event] = []
        k = 0
        for st in steps:
            f = first + st.frame
            k = self._run_due(f, symbols, k, events)
            k = self._symbols_until(f, symbols, k, events)
            x, moving = self._projected(st)
            if self._spread:  # (every part on a later frame)
                self._pending.append(_Pending(x, moving, tuple(f + lag for lag in self._lags)))
            else:  # the whole step at once, in one kernel
                found = self._body.update(x, self._times.time_of(f), checked=False, moving=moving)
                events.extend(self._sound(found))
        k = self._run_due(first + times.size - 1, symbols, k, events)
        self._symbols_until(1 << 62, symbols, k, events)
        return events

    def flush(self, symbols: Sequence[Symbol], last: int) -> list[Event]:
        events: list[Event] = []
        k = self._run_due(1 << 62, symbols, 0, events, last=last)
        self._symbols_until(1 << 62, symbols, k, events)
        end = self._times.time_of(last)
        for st in self._pose.flush():
            x, moving = self._projected(st)
            events.extend(self._sound(self._body.update(x, end, checked=False, moving=moving)))
        events.extend(self._sound(self._body.flush(end)))
        return events

    def _run_due(
        self, g: int, symbols: Sequence[Symbol], k: int, out: list[Event], last: int = 1 << 62
    ) -> int:
        """The pending decoder work due by frame ``g``, in order (a step's decisions before
        the next step), each after the symbols decided by its frame (at the end of the
        stream, ``last`` at the latest)."""
        pending = self._pending
        while pending:
            p = pending[0]
            at = max(p.due[p.part], self._ran)
            if at > g:
                break
            at = min(at, last)
            self._ran = at
            k = self._symbols_until(at, symbols, k, out)
            if p.part == 0:
                self._body.prepare(p.x, moving=p.moving)
            elif p.part < 3:
                self._body.step("upper" if p.part == 1 else "lower")
            else:
                out.extend(self._sound(self._body.decide(self._times.time_of(at))))
                pending.popleft()
            p.part += 1
        return k

    def _symbols_until(self, f: int, symbols: Sequence[Symbol], k: int, out: list[Event]) -> int:
        while k < len(symbols) and symbols[k].decided_frame <= f:
            out.append(symbols[k])
            self._sound.add(symbols[k])
            k += 1
        return k

    def _projected(self, st: PoseStep) -> tuple[np.ndarray, bool]:
        """The step's pose on the references' axes, and whether the body moves (the rule
        that trimmed the references and measured their share of moving steps)."""
        g = self._grid
        speed = fastest_speed(st.pose, self._n_parts, g.velocity_weight, g.velocity_scale)
        mean, basis, scale = self._projection
        x = np.empty(basis.shape[1])
        project_into(st.pose, mean, basis, scale, x)
        return x, bool(speed >= self._still_speed)


class BodyMethod(SpottingMethod):
    """CDP over the parts' symbols on the body's time grid. A resting part's state is
    known ``lookahead`` frames late (the segmenter's confirmation delay)."""

    def __init__(
        self, model: Model, times: FrameTimes, *, lookahead: int, candidates: bool
    ) -> None:
        self.model = model
        self._times = times
        self._lookahead = int(lookahead)
        b = model.body.options
        self._step_s = step = b.step_s
        self._spotter_options = {**b.spotter_options(), "candidates": candidates}
        # breakpoints kept: back to the earliest start a detection can be given when it
        # is confirmed. A span is at most twice its reference (CDP's slope limit); it is
        # confirmed a horizon after its end, with hold at most 2 * longest later still;
        # states lag the stream by the lookahead; offsets and the window move its start
        self._snap_window = window = b.snap_s
        longest = max(len(r.states) for r in model.body.references) * step
        lag = self._lookahead / model.fps + max(0.0, -b.start_offset_s)
        self._snap_keep = 4 * longest + b.horizon_s + lag + 2 * window + step
        self.reset()

    def reset(self) -> None:
        m, body = self.model, self.model.body
        self._states = BodyStates(m.parts, dict.fromkeys(m.parts, body.rest), self._step_s)
        self._body = BodySpotter(
            body.references,
            body.tables,
            np.full(len(m.parts), body.rest, np.int64),
            **self._spotter_options,
        )
        self._sound = SoundEvents(BoundarySnapper(self._snap_window, self._snap_keep))

    def start(self, time: float) -> None:
        self._states.start(time)
        self._body.reset(time)
        self._sound.start(time)

    def update(self, symbols: Sequence[Symbol], body: np.ndarray, times: np.ndarray) -> list[Event]:
        """Visit the block's frames where a symbol arrives or a step falls due."""
        lo = self._times.t0
        hi = lo + times.size
        return visit_due(lo, hi, symbols, self._next_due, self._step)

    def flush(self, symbols: Sequence[Symbol], last: int) -> list[Event]:
        events = visit_remaining(symbols, last, self._step)
        end = self._times.time_of(last)
        for x in self._states.update((), end, checked=True):
            events.extend(self._sound(self._body.update(x, end, checked=False)))
        events.extend(self._sound(self._body.flush(end)))
        return events

    def _step(self, f: int, symbols: Sequence[Symbol], k: int, events: list[Event]) -> int:
        """Frame ``f``: the symbols decided at ``f``, then the steps known."""
        time = self._times.time_of(f)
        first = k
        while k < len(symbols) and symbols[k].decided_frame <= f:
            self._sound.add(symbols[k])
            k += 1
        decided = symbols[first:k]
        events.extend(decided)
        rest_known = self._times.time_back(f, self._lookahead)
        for x in self._states.update(decided, rest_known, checked=True):
            events.extend(self._sound(self._body.update(x, time, checked=False)))
        return k

    def _next_due(self) -> int:
        """First frame of the block at which the next step becomes known by the passing of
        time alone (resting parts), or never."""
        tau = self._states.next_step_time()
        if tau is None or self._states.waiting_for_segments():
            return 1 << 62
        target = tau - TIME_EPS
        ft = self._times
        times = ft.times
        if times.size and times[-1] < target:
            return 1 << 62  # not within this block
        prev = ft.prev
        if times.size and (times[0] >= target) and prev.size and prev[-1] >= target:
            i = int(np.searchsorted(prev, target, side="left"))
            return ft.t0 - prev.size + i + self._lookahead
        i = int(np.searchsorted(times, target, side="left"))
        return ft.t0 + i + self._lookahead
