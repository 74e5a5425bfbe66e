"""Stage: pose vectors in, motion events out, by explaining the whole stream at once.

The :class:`SegmentDecoder` explains the stream as a sequence of *segments* (one
reference matched whole, both ends fixed) and *filler* (movement no reference explains,
and rest), at the least total cost: the one-pass dynamic programme of connected-word
recognition, with a filler as keyword spotters have (:mod:`streamrec.kernels.onepass`).
Costs are pose distances (the RMS difference of projected pose vectors): a segment
costs its path's distances plus ``segment``; a filler step costs ``filler`` while the
body moves and ``rest`` while it is still. So a motion is reported where some reference
explains the movement better than the filler does, and one motion's span is never
taken by a piece of another motion that matches a sub-span better (the whole span must
be explained), with or without a pause between motions.

Decisions, step by step: the best hypothesis (the least-cost cell, or the best complete
path if that is less) traced back gives the segments that explain the stream so far.
Its first undecided segment is *confirmed* once it has stood there, its label the same
and its ends within ``tolerance`` steps of where they were the step before, for
``confirm`` steps (its end may still move on meanwhile, as alignments that stretch it
into the next motion come and go: waiting for it to settle waited for the next motion's
evidence, a second in a stream with no pause). Confirmed is final: the programme
restarts at the segment's end and replays the steps since, so every later hypothesis
agrees with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Cancel, Candidate, Detection
from streamrec.kernels.onepass import decode_rows, decode_step
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.spotter import BodyReference

__all__ = ["SegmentDecoder", "shifted_span"]


def shifted_span(start: float, end: float, offsets: tuple[float, float]) -> tuple[float, float]:
    """A segment's span with the fitted span offsets added; where they would turn it
    inside out (a short segment, a large start offset and a negative end one: the fit of
    a few short takes finds such), both ends meet in the middle."""
    a, b = start + offsets[0], end + offsets[1]
    if b < a:
        a = b = 0.5 * (a + b)
    return a, b


#: One segment of a path: (reference, first step, last step).
Segment = tuple[int, int, int]


@dataclass(frozen=True)
class _Piece:
    """A decided segment (or a run of them): label, first and last step, path cost."""

    label: str
    start: int
    end: int
    cost: float
    count: int = 1  # the reference's matches joined in it

    def joined(self, other: _Piece) -> _Piece:
        return _Piece(self.label, self.start, other.end, self.cost + other.cost,
                      self.count + other.count)  # fmt: skip


class SegmentDecoder:
    """Decodes a stream of pose vectors into motion events (module docstring).

    ``references`` and ``cdp`` (a :class:`~streamrec.spotting.body.cdp.PoseCdp` over their
    states, for its distance layout) as the body spotter's; every cost is in pose-distance
    units. ``confirm`` and ``tolerance`` are in steps, ``step_s`` converts steps to
    seconds, the offsets are added to each span. ``candidates``: early events (a partial
    match at least ``candidate_progress`` of its reference, cheaper than the filler).
    ``max_steps``: steps kept back at most while nothing is decided. ``weights``: each
    reference's local distances are multiplied by its weight (default 1). ``runs``: the
    labels whose motion is a run of repetitions (training learns which): pieces of one
    back to back (within ``tolerance`` steps) are one event, out once the best hypothesis
    no longer goes on with it.
    """

    def __init__(
        self,
        references: Sequence[BodyReference],
        cdp: PoseCdp,
        *,
        step_s: float,
        filler: float,
        rest: float,
        segment: float,
        hold: float = 0.0,
        skip: float = 0.0,
        stretch: float = 2.0,
        confirm: int = 3,
        tolerance: int = 2,
        start_offset_s: float = 0.0,
        end_offset_s: float = 0.0,
        candidates: bool = False,
        candidate_progress: float = 0.5,
        max_steps: int = 0,
        weights: Sequence[float] | None = None,
        runs: Sequence[str] = (),
    ) -> None:
        if not references:
            raise ConfigError("segment decoding needs at least one reference")
        if cdp.cell.shape[0] != len(references):
            raise ConfigError(
                f"the cdp has {cdp.cell.shape[0]} references, the decoder {len(references)}"
            )
        for name, value in (("filler", filler), ("rest", rest), ("segment", segment),
                            ("hold", hold), ("skip", skip)):  # fmt: skip
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"segment decoder {name} cost must be >= 0, got {value!r}")
        if not (np.isfinite(stretch) and stretch >= 1):
            raise ConfigError(f"segment decoder stretch must be >= 1, got {stretch!r}")
        if confirm < 0 or tolerance < 0:
            raise ConfigError(
                f"segment decoder confirm and tolerance must be >= 0 steps, got {confirm}, "
                f"{tolerance}"
            )
        if not 0.0 <= candidate_progress <= 1.0:
            raise ConfigError(f"candidate_progress must be in [0, 1], got {candidate_progress!r}")
        self.references = list(references)
        self._labels = [r.label for r in self.references]
        self._cdp = cdp
        w = np.ones(len(references)) if weights is None else np.asarray(weights, np.float64)
        if w.shape != (len(references),) or not np.all(np.isfinite(w) & (w > 0)):
            raise ConfigError("segment decoder weights must be one positive number a reference")
        self._weights = np.ascontiguousarray(w[cdp.order])  # (in the row layout's order)
        self.step_s = float(step_s)
        self.filler = float(filler)
        self.rest = float(rest)
        self.segment = float(segment)
        self.hold = float(hold)
        self.skip = float(skip)
        self.stretch = float(stretch)
        self.confirm = int(confirm)
        self.tolerance = int(tolerance)
        self.start_offset_s = float(start_offset_s)
        self.end_offset_s = float(end_offset_s)
        self.candidates = bool(candidates)
        self.candidate_progress = float(candidate_progress)
        #: labels whose motion is a run of repetitions: its pieces back to back are one event
        self.runs = frozenset(runs)
        longest = int(cdp.lengths.max())
        self.max_steps = max(int(max_steps), int(np.ceil(2 * stretch * longest)) + 4 * confirm)
        self._rows = len(cdp.counts)
        self.origin = 0.0
        self.reset()

    # -- the stage contract -----------------------------------------------------------

    def reset(self, origin: float = 0.0) -> None:
        cdp = self._cdp
        n_refs = cdp.cell.shape[0]
        self.origin = float(origin)
        self._G = np.full((self._rows, n_refs), np.inf)
        self._S = np.zeros((self._rows, n_refs), dtype=np.int64)
        # (the CDP template's: every session's decoder of one model writes and reads it at
        # once in a step, so the many sessions do not each keep and cache their own)
        self._du = cdp.scratch
        #: the next pose's distances (its own: computed a frame before its step, while
        #: other sessions' decoders use the shared scratch)
        self._du_next = np.empty(cdp.n_states)
        self._next: tuple[np.ndarray, bool] | None = None
        self._layout = (cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths, self._weights)
        # the row from which up the cells are about half of all (step("upper"))
        cells_above = np.cumsum(cdp.counts[::-1])[::-1]
        self._split = max(1, int(np.flatnonzero(cells_above >= cells_above[0] / 2)[-1]))
        self._out = np.zeros(7)
        self._t = 0  # steps consumed
        self._c = 0  # the commit node: steps before it are decided
        # per node j >= c (index j - c): B, the best path's last segment's reference (-1:
        # filler) and where it began (for filler: where the run of filler began); per step
        # k >= c: its pose and filler cost
        self._B: list[float] = [0.0]
        self._ref: list[int] = [-1]
        self._par: list[int] = [0]
        self._xs: list[np.ndarray] = []
        self._fill: list[float] = []
        self._first: Segment | None = None
        self._since = 0
        self._open: tuple[str, int, int] | None = None  # candidate: label, start, alive
        self._held: _Piece | None = None  # a run under way (runs)

    def update(
        self, x: np.ndarray, decided_at: float, *, checked: bool = True, moving: bool = True
    ) -> list[Detection | Candidate | Cancel]:
        """Consume the next pose vector (``checked=False``: known to be a finite ``(D,)``
        float array, as the pose method makes them; the body moves at this step:
        ``moving``); the events decided at this step."""
        if checked:
            x = np.array(x, dtype=np.float64)
            if x.shape != (self._cdp.dims,):
                raise InputError(f"pose has shape {x.shape}, expected ({self._cdp.dims},)")
            if not np.all(np.isfinite(x)):
                raise InputError("pose holds NaN or infinite values")
        else:
            x = x.copy()
        self.prepare(x, moving=moving)
        self.step()
        return self.decide(decided_at)

    def prepare(self, x: np.ndarray, *, moving: bool = True) -> None:
        """The local distances of the next pose ``x`` (a finite ``(D,)`` float array the
        decoder keeps: the caller's no more): :meth:`update` in three parts, as the pose
        method spreads it over frames, each in turn: this, :meth:`step`, :meth:`decide`."""
        self._next = (x, moving)
        self._cdp.distances(x, self._du_next)

    def step(self, part: str = "whole") -> None:
        """The programme's step of the pose :meth:`prepare` gave: ``"whole"``, or in two
        calls, ``"upper"`` (the cells of the later reference states, about half of them)
        then ``"lower"`` (the rest, and the step's ends)."""
        assert self._next is not None, "prepare() gives the pose of a step"
        if part == "upper":
            self._decode_rows(self._du_next, self._t, self._fill_of(self._next[1]), True)
            return
        x, moving = self._next
        t = self._t
        self._xs.append(x)
        self._fill.append(self._fill_of(moving))
        self._advance(t, self._du_next, self._split if part == "lower" else 0)
        self._t = t + 1

    def _fill_of(self, moving: bool) -> float:
        return self.filler if moving else self.rest

    def _decode_rows(
        self, du: np.ndarray, t: int, fill: float, upper: bool, split: int = 0
    ) -> None:
        """:func:`~streamrec.kernels.onepass.decode_rows` of step ``t`` from distances
        ``du``: the upper rows (``upper``, from :attr:`_split`), else the rows below
        ``split`` (0: all) and the step's ends."""
        k = t - self._c
        decode_rows(du, *self._layout, self._G, self._S, self._B[k], t, fill, self.segment,
                    self.hold, self.skip, self.stretch, self._out,
                    self._split if upper else split, upper)  # fmt: skip

    def decide(self, decided_at: float) -> list[Detection | Candidate | Cancel]:
        """The events decided at the last :meth:`step` (the second half of :meth:`update`)."""
        t = self._t - 1
        out: list[Detection | Candidate | Cancel] = []
        first = self._best_first()
        kept = t + 1 - self._c
        if first is None:
            self._first = None
            if kept > self.max_steps:
                self._forget(t + 1 - self.max_steps // 2)
        elif self._stable(first, t) or kept > 2 * self.max_steps:  # (decided, or kept too long)
            piece = self._piece(first)
            self._restart(first[2] + 1)
            out.extend(self._decide(piece, decided_at))
        if self._held is not None and not self._continues():
            out.extend(self._emit(self._held, decided_at))
            self._held = None
        if self.candidates:
            out.extend(self._track_candidate(t, decided_at))
        return out

    def flush(self, decided_at: float) -> list[Detection | Candidate | Cancel]:
        """End of stream: every segment of the best complete path is decided."""
        out: list[Detection | Candidate | Cancel] = []
        for seg in self._path(self._t):
            out.extend(self._decide(self._piece(seg), decided_at))
        if self._held is not None:
            out.extend(self._emit(self._held, decided_at))
            self._held = None
        if self._open is not None:
            label, start, _ = self._open
            out.append(Cancel(label, self._time(start) + self.start_offset_s, decided_at))
            self._open = None
        self._restart(self._t)
        return out

    # -- the programme ----------------------------------------------------------------

    def _advance(self, t: int, du: np.ndarray | None = None, split: int = 0) -> None:
        """Step ``t`` of the programme (its pose and filler cost are kept already; ``du``:
        its local distances, where known; ``split``: the rows from it up done already)."""
        cdp = self._cdp
        k = t - self._c
        o = self._out
        if du is None:
            decode_step(cdp.row_poses, *self._layout, self._G, self._S, self._xs[k], self._du,
                        self._B[k], t, self._fill[k], self.segment, self.hold, self.skip,
                        self.stretch, o)  # fmt: skip
        else:
            self._decode_rows(du, t, self._fill[k], False, split)
        self._B.append(float(o[0]))
        r = int(o[1])
        self._ref.append(r)
        if r >= 0:
            self._par.append(max(int(o[2]), self._c))
        else:  # a filler step: back to where the filler began (a path walks runs at once)
            self._par.append(self._par[k] if self._ref[k] < 0 else t)

    def _restart(self, c: int) -> None:
        """Decided up to node ``c``: the programme starts afresh there and replays the
        steps since (every later hypothesis then agrees with what was decided)."""
        drop = c - self._c
        self._xs = self._xs[drop:]
        self._fill = self._fill[drop:]
        self._c = c
        self._B, self._ref, self._par = [0.0], [-1], [c]
        self._G.fill(np.inf)
        for t in range(c, self._t):
            self._advance(t)
        self._first = None

    def _forget(self, c: int) -> None:
        """Nothing decided for long: the oldest steps go (taken as filler) without a
        replay; a hypothesis that reached back before ``c`` starts at ``c``."""
        drop = c - self._c
        self._xs = self._xs[drop:]
        self._fill = self._fill[drop:]
        self._B = self._B[drop:]
        self._ref = [-1, *self._ref[drop + 1 :]]
        self._par = [c, *(max(p, c) for p in self._par[drop + 1 :])]
        self._c = c

    def _path(self, node: int) -> list[Segment]:
        """The segments of the best path to ``node``, after the commit node, in order."""
        segs: list[Segment] = []
        c = self._c
        j = node
        while j > c:
            r = self._ref[j - c]
            p = self._par[j - c]
            if r >= 0:
                segs.append((r, p, j - 1))
            j = p
        return segs[::-1]

    def _first_of(self, node: int) -> Segment | None:
        """The first segment of the best path to ``node`` after the commit node."""
        first: Segment | None = None
        c = self._c
        ref, par = self._ref, self._par
        j = node
        while j > c:
            p = par[j - c]
            if ref[j - c] >= 0:
                first = (ref[j - c], p, j - 1)
            j = p
        return first

    def _best_first(self) -> Segment | None:
        """The first segment of the best hypothesis's path: of the least-cost cell (a
        segment under way) where that is cheaper than the best complete path."""
        o = self._out
        node = self._t
        if o[3] + self.segment < self._B[-1]:
            node = int(o[4])
        return self._first_of(node)

    def _stable(self, first: Segment, t: int) -> bool:
        prev = self._first
        tol = self.tolerance
        same = (
            prev is not None
            and self._labels[prev[0]] == self._labels[first[0]]
            and abs(prev[1] - first[1]) <= tol
            and abs(prev[2] - first[2]) <= tol
        )
        if not same:
            self._since = t
        self._first = first
        return t - self._since >= self.confirm

    def _piece(self, seg: Segment) -> _Piece:
        """A decided segment, its cost taken before the programme restarts."""
        r, s, e = seg
        c = self._c
        cost = self._B[e + 1 - c] - self._B[s - c] - self.segment
        return _Piece(self._labels[r], s, e, float(cost))

    def _decide(self, piece: _Piece, decided_at: float) -> list[Detection | Cancel]:
        """A decided piece out as an event, or, of a label whose motion is a run of
        repetitions (``runs``), joined with the pieces of its label that follow it at
        once into one event (out once the run has ended)."""
        out: list[Detection | Cancel] = []
        held = self._held
        if held is not None:
            if piece.label == held.label and piece.start - held.end <= self.tolerance + 1:
                self._held = held.joined(piece)
                return out
            out.extend(self._emit(held, decided_at))
            self._held = None
        if piece.label in self.runs:
            self._held = piece
            return out
        out.extend(self._emit(piece, decided_at))
        return out

    def _continues(self) -> bool:
        """Whether the best hypothesis may go on with the held run: its segment under way,
        or its first segment, is of the run's label and begins where the run ended."""
        held = self._held
        assert held is not None
        o = self._out
        near = held.end + 1 + self.tolerance
        under_way = o[3] + self.segment < self._B[-1]
        if under_way and o[5] >= 0:
            r = int(self._cdp.order[int(o[5])])
            if self._labels[r] == held.label and int(o[4]) <= near:
                return True
        first = self._first_of(int(o[4]) if under_way else self._t)
        return first is not None and self._labels[first[0]] == held.label and first[1] <= near

    def _emit(self, piece: _Piece, decided_at: float) -> list[Detection | Cancel]:
        start, end = shifted_span(
            self._time(piece.start), self._time(piece.end),
            (self.start_offset_s, self.end_offset_s),
        )  # fmt: skip
        det = Detection(
            piece.label,
            "body",
            start,
            end,
            piece.cost / (piece.end - piece.start + 1),
            decided_at,
            repetitions=piece.count,
        )
        out: list[Detection | Cancel] = [det]
        if self.candidates:
            out.extend(self._after_detection(det, piece.end, decided_at))
        return out

    def _time(self, step: int) -> float:
        return self.origin + step * self.step_s

    # -- early candidates -------------------------------------------------------------

    def _track_candidate(self, t: int, decided_at: float) -> list[Candidate | Cancel]:
        """Open a candidate where the best hypothesis is a segment under way at least
        ``candidate_progress`` of its reference, cheaper per step than the filler; cancel
        an open one whose label has been out of the best hypothesis for ``confirm``
        steps."""
        o = self._out
        out: list[Candidate | Cancel] = []
        under_way = None
        if o[3] + self.segment < self._B[-1] and o[5] >= 0:
            cdp = self._cdp
            r = int(cdp.order[int(o[5])])
            start = int(o[4])
            progress = (int(o[6]) + 1) / int(cdp.lengths[r])
            steps = t - start + 1
            c = self._c
            score = (o[3] - self._B[start - c]) / steps if start >= c else np.inf
            if progress >= self.candidate_progress and score <= self.filler:
                under_way = (self._labels[r], start, float(score), float(progress))
        if self._open is not None:
            label, start, alive = self._open
            if under_way is not None and under_way[0] == label:
                self._open = (label, start, t)
            elif t - alive > self.confirm:
                out.append(Cancel(label, self._time(start) + self.start_offset_s, decided_at))
                self._open = None
        if self._open is None and under_way is not None:
            label, start, score, progress = under_way
            self._open = (label, start, t)
            out.append(Candidate(label, self._time(start) + self.start_offset_s, score,
                                 progress, decided_at))  # fmt: skip
        return out

    def _after_detection(self, det: Detection, end: int, decided_at: float) -> list[Cancel]:
        """A detection (ending at step ``end``) ends the open candidate it overlaps:
        silently if of its label, with a cancel if of another."""
        if self._open is None:
            return []
        label, start, _ = self._open
        if end < start:
            return []
        self._open = None
        if label == det.label:
            return []
        return [Cancel(label, self._time(start) + self.start_offset_s, decided_at)]
