"""Stage: body states in, whole-body motion events out (CDP over every reference at once).

Each reference is one labelled training motion as a sequence of body states. Every step,
:mod:`streamrec.kernels.body_cdp` gives each reference ``r`` its best match ending here,
``A_r`` (0 = identical, 1 = every part wrong), and its start. The match is a *candidate*
when ``q_r = A_r / threshold_r < 1``; the step's candidate is the reference of least ``q``.

Decisions, frame-synchronous:

- a candidate that overlaps a pending one replaces it if its ``q`` is lower (or equal
  and the candidate longer), else is dropped: the better of two overlapping explanations
  wins. With ``cover``, two candidates of *different* labels are compared on the union
  of their spans instead: ``q`` per step covered plus 1 (a candidate's largest ``q``)
  per step left unexplained, the lower total wins; so a composite motion (a one-two
  punch) beats the shorter motion it starts with (a left punch) unless it matches much
  worse;
- a pending candidate is confirmed (emitted) once ``horizon`` steps have passed without a
  better overlapping candidate; with ``hold``, it waits longer (up to twice the longest
  reference) while a longer reference of another label has a *partial* match under its
  threshold that overlaps it: a composite motion (a one-two punch) may be under way, and
  emitting its first part (a left punch) would drop it;
- a candidate that overlaps an emitted event is dropped, so one motion fires once.

With ``anchor_gap`` (pose references only) and references whose examples were whole
activities (rest before and after), the body's activities are tracked
(:mod:`streamrec.spotting.body.activity`): matches that reach an open activity wait for it to close
(up to twice the longest such reference);
then the activity is matched whole against every reference, and the best, if its score
is at most ``anchor_factor`` times its reference's threshold, replaces the sub-span
matches it overlaps (none replaces it) where it explains the activity at less cost than
they do (as ``cover`` counts costs). Otherwise they go on as before.

Two spans *overlap* when their intersection exceeds ``overlap`` times the shorter one.

Early candidates (``candidates``): the state machine possible / began -> ended (a
:class:`~streamrec.events.Detection`) | cancelled (docs/RECOGNITION.md); the last section
of the class.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from streamrec.errors import ConfigError
from streamrec.events import Cancel, Candidate, Detection
from streamrec.kernels.body_cdp import excursion as _excursion
from streamrec.kernels.body_cdp import least_gated, least_moving, least_ratio
from streamrec.spotting.body.activity import Activity, ActivityTracker
from streamrec.spotting.body.cdp import BodyCdp, ColumnsCdp, PoseCdp
from streamrec.spotting.body.matches import Match, OpenCandidate, better, covers_better

__all__ = ["BodyCdp", "BodyReference", "BodySpotter", "PoseCdp", "excursion"]


@dataclass(frozen=True)
class BodyReference:
    """One labelled training motion as body states ``(N, P)``, with its threshold and the
    share of its steps in which the body moves."""

    label: str
    states: np.ndarray
    threshold: float
    source: str = ""
    moving: float = 1.0
    #: its example was a whole activity (rest before and after it): only such references
    #: make matches wait for the activity they reach (:mod:`streamrec.spotting.body.activity`)
    whole: bool = False
    #: the longest run of still steps inside its example (-1: not known): its partial
    #: match holds other matches until the body has been still ``PAUSE_TEMPO`` times as
    #: long (:meth:`BodySpotter._still_under_way`)
    pause: int = -1


#: How much longer than in its example a pause inside a motion may last: a performer at
#: half the tempo (CDP's slowest slope) pauses twice as long.
PAUSE_TEMPO = 2


def excursion(states: np.ndarray) -> float:
    """How far a sequence of pose states ``(n, D)`` moves from rest: the mean over its
    states of the RMS distance to the nearer of its first and last state
    (:func:`~streamrec.kernels.body_cdp.excursion`)."""
    return float(_excursion(np.ascontiguousarray(states, dtype=np.float64)))


class BodySpotter:
    """Spots the motions of ``references`` in a stream of body states (module docstring).

    ``step_s`` and the origin convert step indices to seconds; ``horizon`` is in steps;
    the offsets (learned in training) are added to each detected span's start and end.
    """

    def __init__(
        self,
        references: Sequence[BodyReference],
        distances: np.ndarray | None = None,
        rest: np.ndarray | None = None,
        *,
        cdp: ColumnsCdp | None = None,
        step_s: float,
        horizon: int = 10,
        overlap: float = 0.3,
        start_offset_s: float = 0.0,
        end_offset_s: float = 0.0,
        hold: bool = False,
        cover: bool = False,
        rank: str = "ratio",
        unexplained: float = 1.0,
        min_moving: float = 0.0,
        hold_progress: float = 0.0,
        hold_margin: float = np.inf,
        candidates: bool = False,
        candidate_progress: float = 0.5,
        moving_share: float = 1.0,
        anchor_gap: int = 0,
        anchor_factor: float = 1.5,
        min_excursion: float = 0.0,
        reject: bool = False,
    ) -> None:
        if not references:
            raise ConfigError("body spotting needs at least one reference")
        if horizon < 0:
            raise ConfigError(f"body spotter horizon must be >= 0 steps, got {horizon}")
        if not 0.0 <= overlap < 1.0:
            raise ConfigError(f"body spotter overlap must be in [0, 1), got {overlap}")
        thresholds = np.array([r.threshold for r in references], dtype=np.float64)
        if not np.all(np.isfinite(thresholds) & (thresholds > 0)):
            raise ConfigError("every body reference needs a positive finite threshold")
        self.references = list(references)
        self.step_s = float(step_s)
        self.horizon = int(horizon)
        self.overlap = float(overlap)
        self.start_offset_s = float(start_offset_s)
        self.end_offset_s = float(end_offset_s)
        self.hold = bool(hold)
        self.cover = bool(cover)
        if rank not in ("ratio", "score"):
            raise ConfigError(f"body spotter rank must be 'ratio' or 'score', got {rank!r}")
        if not (np.isfinite(unexplained) and unexplained > 0):
            raise ConfigError(f"body spotter unexplained cost must be > 0, got {unexplained!r}")
        self.rank = rank
        self.unexplained = float(unexplained)
        if not 0.0 <= min_moving <= 1.0:
            raise ConfigError(f"body spotter min_moving must be in [0, 1], got {min_moving!r}")
        self.min_moving = float(min_moving)
        # a candidate needs min_moving times its reference's share of moving steps (with
        # moving_share < 1, a share pulled towards 1)
        if not 0.0 <= moving_share <= 1.0:
            raise ConfigError(f"body spotter moving_share must be in [0, 1], got {moving_share!r}")
        share = np.array([r.moving for r in self.references])
        self._need_moving = self.min_moving * (share + (1.0 - moving_share) * (1.0 - share))
        if not 0.0 <= hold_progress < 1.0:
            raise ConfigError(
                f"body spotter hold_progress must be in [0, 1), got {hold_progress!r}"
            )
        self.hold_progress = float(hold_progress)
        if not hold_margin > 0:
            raise ConfigError(f"body spotter hold_margin must be > 0, got {hold_margin!r}")
        self.hold_margin = float(hold_margin)
        if not 0.0 <= candidate_progress <= 1.0:
            raise ConfigError(
                f"body spotter candidate_progress must be in [0, 1], got {candidate_progress!r}"
            )
        self.candidates = bool(candidates)
        self.candidate_progress = float(candidate_progress)
        self._labels = [r.label for r in self.references]
        self._inv_thr = 1.0 / thresholds
        if cdp is None:
            if distances is None or rest is None:
                raise ConfigError("body spotting needs symbol distance tables or a cdp")
            cdp = BodyCdp([r.states for r in references], distances, rest)
        if cdp.cell.shape[0] != len(self.references):
            raise ConfigError(
                f"the cdp has {cdp.cell.shape[0]} references, the spotter {len(self.references)}"
            )
        self._cdp = cdp
        self._longest = int(self._cdp.lengths.max())
        if anchor_gap < 0:
            raise ConfigError(f"body spotter anchor_gap must be >= 0 steps, got {anchor_gap}")
        if not (np.isfinite(anchor_factor) and anchor_factor > 0):
            raise ConfigError(f"body spotter anchor_factor must be > 0, got {anchor_factor!r}")
        self.anchor_factor = float(anchor_factor)
        #: an activity no reference explains whole drops the sub-span matches inside it
        self.reject = bool(reject)
        self._activity: ActivityTracker | None = None
        self._whole = np.array([r.whole for r in self.references], dtype=bool)
        self._pauses = np.array([r.pause for r in self.references], dtype=np.int64)
        self._inv_anchor = self._inv_thr / self.anchor_factor
        if anchor_gap > 0 and not isinstance(cdp, PoseCdp):
            raise ConfigError("whole-activity matching (anchor_gap) needs pose references")
        whole = [int(n) for n, r in zip(self._cdp.lengths, self.references, strict=True) if r.whole]
        if anchor_gap > 0 and whole:  # no whole reference: no motion is one activity
            self._activity = ActivityTracker(anchor_gap, 2 * max(whole))
        self._from_start: PoseCdp | None = None
        if self._activity is not None and isinstance(cdp, PoseCdp):
            self._from_start = cdp.follower()
        if not (np.isfinite(min_excursion) and min_excursion >= 0):
            raise ConfigError(f"body spotter min_excursion must be >= 0, got {min_excursion!r}")
        if min_excursion > 0 and not isinstance(cdp, PoseCdp):
            raise ConfigError("the excursion check (min_excursion) needs pose references")
        self.min_excursion = float(min_excursion)
        self._excursion = np.array([excursion(r.states) for r in self.references])
        # the last states, for whole-activity matches and the excursion check
        self._keep = 0
        if isinstance(cdp, PoseCdp) and (self._activity is not None or self.min_excursion > 0):
            self._keep = 2 * self._longest + 2
            if self._activity is not None:
                self._keep = max(self._keep, self._activity.max_steps + self._activity.gap + 2)

        self.origin = 0.0
        self.reset()

    def reset(self, origin: float = 0.0) -> None:
        self._cdp.reset()
        self.origin = float(origin)
        self._moving = np.zeros(1024, dtype=np.int64)  # moving steps before step k
        self._next: tuple[np.ndarray, bool] | None = None  # (prepare)
        self._pending: list[Match] = []
        self._still_run = 0  # still steps in a row up to the last one
        self._emitted: list[tuple[int, int, str]] = []  # recent emitted spans (steps), label
        self._just: list[Match] = []  # emitted at the last step
        self._open: OpenCandidate | None = None
        if self._activity is not None:
            self._activity.reset()
        if self._keep:
            assert isinstance(self._cdp, PoseCdp)
            self._recent = np.zeros((2 * self._keep, self._cdp.dims))  # the last states
            self._n_recent = 0

    def _overlaps(self, a0: int, a1: int, b0: int, b1: int) -> bool:
        inter = min(a1, b1) - max(a0, b0) + 1
        shorter = min(a1 - a0, b1 - b0) + 1
        return inter > self.overlap * shorter

    def _clashes(self, c: Match) -> bool:
        """Whether ``c`` overlaps an emitted event: by more than ``overlap`` of the shorter
        span, or at all for an event of its own label (one motion fires once)."""
        label = self.references[c.ref].label
        for a, b, name in self._emitted:
            if name == label and min(c.end, b) >= max(c.start, a):
                return True
            if self._overlaps(c.start, c.end, a, b):
                return True
        return False

    def prepare(self, x: np.ndarray, *, moving: bool = True) -> None:
        """:meth:`update` in three parts, as the segment decoder's (the pose method spreads
        them over frames): this keeps the state, :meth:`step` does nothing, and
        :meth:`decide` updates."""
        self._next = (x, moving)

    def step(self, part: str = "whole") -> None:
        """(:meth:`prepare`)"""

    def decide(self, decided_at: float) -> list[Detection | Candidate | Cancel]:
        """:meth:`update` of the state :meth:`prepare` kept."""
        assert self._next is not None, "prepare() gives the state of a step"
        x, moving = self._next
        return self.update(x, decided_at, checked=False, moving=moving)

    def update(
        self, x: np.ndarray, decided_at: float, *, checked: bool = True, moving: bool = True
    ) -> list[Detection | Candidate | Cancel]:
        """Consume the next body state; the events confirmed at this step. ``checked=False``
        skips validating ``x`` (for states from :class:`~streamrec.stages.body_states.BodyStates`);
        ``moving`` says whether the body moves at this step: a candidate needs
        ``min_moving`` times its reference's share of moving steps (a match of rest is no
        motion)."""
        k = self._cdp.t
        if k + 1 >= self._moving.size:
            self._moving = np.concatenate([self._moving, np.zeros_like(self._moving)])
        self._moving[k + 1] = self._moving[k] + bool(moving)
        self._still_run = 0 if moving else self._still_run + 1
        scores, starts = self._cdp.step(x) if checked else self._cdp.step_trusted(x)
        if self._keep:
            self._remember(x)
        gated = self.rank != "ratio"  # the best raw score among those under threshold
        if self.min_moving > 0:  # matches of mostly still steps are rest, not motion
            r, q = least_moving(
                scores, self._inv_thr, starts, self._moving, self._need_moving, k, gated
            )
        elif gated:
            r, q = least_gated(scores, self._inv_thr)
        else:
            r, q = least_ratio(scores, self._inv_thr)
        found = q < np.inf if gated else q < 1.0
        if found and self.min_excursion > 0:
            found = self._moves_enough(r, int(starts[r]), k, k)
        if found:
            self._offer(Match(q, r, int(starts[r]), k))
        if self._activity is not None:
            done = self._track_activity(k, bool(moving))
            if done is not None:
                self._anchor(done, k)
        out: list[Detection | Candidate | Cancel] = list(self._confirm(k, decided_at))
        if self.candidates:
            out.extend(self._track_candidates(k, decided_at))
        return out

    def flush(self, decided_at: float) -> list[Detection | Candidate | Cancel]:
        """End of stream: every pending candidate is confirmed; an open early candidate
        that none of them ends is cancelled; an open activity is closed and matched."""
        if self._activity is not None:
            done = self._activity.close()
            if done is not None:
                self._anchor(done, self._cdp.t - 1)
        out: list[Detection | Candidate | Cancel] = list(self._confirm(None, decided_at))
        if self.candidates and self._open is not None:
            if not self._closes(self._open):
                out.append(Cancel(self._open.label, self._step_time(self._open.start), decided_at))
            self._open = None
        return out

    def _moving_enough(self, starts: np.ndarray, k: int) -> np.ndarray:
        """Per reference, whether its match from ``starts`` (``-1``: none) to step ``k`` has
        at least ``min_moving`` times the reference's share of moving steps."""
        moved = self._moving[k + 1] - self._moving[np.maximum(starts, 0)]
        return (starts >= 0) & (moved >= self._need_moving * (k - starts + 1))

    def _offer(self, c: Match) -> None:
        if self._clashes(c):
            return
        rivals = [p for p in self._pending if self._overlaps(c.start, c.end, p.start, p.end)]
        if all(self._wins(c, p) for p in rivals):
            self._pending = [p for p in self._pending if p not in rivals]
            self._pending.append(c)

    def _confirm(self, k: int | None, decided_at: float) -> list[Detection]:
        out: list[Detection] = []
        self._just = []
        keep: list[Match] = []
        partial: np.ndarray | None = None
        for p in sorted(self._pending, key=lambda p: p.end):
            # a whole-activity match was judged when its activity closed: the pause that
            # closed it is its horizon
            if k is not None and k - p.end < (0 if p.anchored else self.horizon):
                keep.append(p)
                continue
            if k is not None and self._awaits_activity(p):
                keep.append(p)
                continue
            if k is not None and self.hold and k - p.end < self.horizon + 2 * self._longest:
                if partial is None:
                    partial = self._cdp.partial_starts(self._inv_thr, self.hold_progress)
                if self._held_anchored(p, partial) if p.anchored else self._held(p, k, partial):
                    keep.append(p)
                    continue
            if self._clashes(p):
                trimmed = self._after_own(p)
                if trimmed is None:
                    continue
                p = trimmed
            self._emitted.append((p.start, p.end, self.references[p.ref].label))
            self._just.append(p)
            out.append(self._detection(p, decided_at))
        self._pending = keep
        if k is not None:  # a new candidate starts at most 2 * longest steps back
            self._emitted = [e for e in self._emitted if e[1] >= k - 2 * self._longest]
        return out

    def _after_own(self, p: Match) -> Match | None:
        """``p`` started after the emitted events of its label it touches, where it only
        touches them (by less than ``overlap`` of the shorter span: two repetitions that
        waited together share a boundary) and keeps at least half its steps; else None."""
        label = self.references[p.ref].label
        start = p.start
        for a, b, name in self._emitted:
            if self._overlaps(p.start, p.end, a, b):
                return None
            if name == label and min(p.end, b) >= max(p.start, a):
                start = max(start, b + 1)
        if 2 * (p.end - start + 1) < p.end - p.start + 1:
            return None
        return Match(p.q, p.ref, start, p.end, p.anchored)

    def _wins(self, c: Match, p: Match) -> bool:
        """Whether candidate ``c`` replaces the overlapping pending ``p``."""
        if c.anchored:  # it won against what was pending when its activity closed
            return True
        if p.anchored:  # a sub-span match replaces a whole-activity match only where it
            # explains more of the movement around it at less cost
            return self._moving_cost([c], p) < self._moving_cost([p], c)
        if self.cover and self.references[c.ref].label != self.references[p.ref].label:
            return covers_better(c, p, self.unexplained)
        return better(c, p)

    def _held(self, p: Match, k: int, partial: np.ndarray) -> bool:
        """Whether ``p`` may be the first part of a motion still under way: a partial
        match about as good per step of a longer motion of another label overlapping
        its span (unless the body has paused longer than that motion does,
        :meth:`_still_under_way`), or of its own label that began with it (a motion held
        still half way, as a squat at the bottom, whose first half matches alone before
        the hold ends)."""
        label = self.references[p.ref].label
        n = self._cdp.lengths[p.ref]
        # with raw scores, only a partial match about as good per step as p can replace it
        limit = self.hold_margin * p.q if self.rank == "score" else np.inf
        scores = self._cdp.partial_scores
        under_way = self._still_under_way()
        for r in np.flatnonzero(partial >= 0).tolist():
            if scores[r] >= limit:
                continue
            b = int(partial[r])
            if self.references[r].label == label:
                if abs(b - p.start) <= 2:
                    return True
            elif self._cdp.lengths[r] > n and self._overlaps(p.start, p.end, b, k) and under_way[r]:
                return True
        return False

    def _still_under_way(self) -> np.ndarray:
        """Per reference, whether its motion may still be under way after the body's
        current still steps: no more of them than its example paused inside, at half its
        tempo (:data:`PAUSE_TEMPO`; a pause not known: yes)."""
        return (self._pauses < 0) | (self._still_run <= PAUSE_TEMPO * self._pauses)

    def _detection(self, c: Match, decided_at: float) -> Detection:
        ref = self.references[c.ref]
        return Detection(
            ref.label,
            "body",
            self.origin + c.start * self.step_s + self.start_offset_s,
            self.origin + c.end * self.step_s + self.end_offset_s,
            float(c.q * ref.threshold) if self.rank == "ratio" else float(c.q),
            decided_at,
        )

    # -- whole activities (pose references only) and early candidates -------------------

    def _kept_states(self, start: int, end: int, k: int) -> np.ndarray:
        """The kept states of steps ``start..end`` (``k``: the last step)."""
        first = self._n_recent - 1 - (k - start)
        return self._recent[first : first + end - start + 1]

    def _moves_enough(self, r: int, start: int, end: int, k: int) -> bool:
        """Whether steps ``start..end`` move about as much as reference ``r`` does: their
        excursion from their own end poses (:func:`excursion`) is at least
        ``min_excursion`` times the reference'self. A shift of weight or a posture change
        between two motions lies as close to some reference as people lie to each other,
        but moves far less."""
        return (
            excursion(self._kept_states(start, end, k)) >= self.min_excursion * self._excursion[r]
        )

    def _remember(self, x: np.ndarray) -> None:
        """Keep state ``x`` among the last ones (enough for the longest activity)."""
        buf = self._recent
        if self._n_recent == len(buf):  # full: keep the newer half
            half = len(buf) // 2
            buf[:half] = buf[half:]
            self._n_recent = half
        buf[self._n_recent] = x
        self._n_recent += 1

    def _awaits_activity(self, p: Match) -> bool:
        """Whether the sub-span match ``p`` waits for the open activity it reaches."""
        return not p.anchored and self._activity is not None and self._activity.waits_for(p.end)

    def _track_activity(self, k: int, moving: bool) -> Activity | None:
        """Step ``k`` of the activity tracker and of the CDP anchored at the open
        activity's start; an activity no whole-activity reference can still explain
        (none has a match from its start, partial or full, under ``anchor_factor`` times
        its threshold) is given up: what waits for it goes on at once."""
        act = self._activity
        assert act is not None and self._from_start is not None
        opened = act.start is None and moving
        done = act.step(k, moving)
        if opened:
            self._from_start.reset()
        if act.start is not None and not act.long:
            assert isinstance(self._cdp, PoseCdp)
            f = self._from_start
            f.follow(self._cdp)
            inv = self._inv_anchor
            if not f.any_under(inv, self._whole):
                act.long = True
        return done

    def _anchor(self, a: Activity, k: int) -> None:
        """Match the closed activity ``a`` whole (references of half to twice its length:
        the tempo range of CDP's slopes). The best, if close enough and a cheaper
        explanation of the activity than the sub-span matches pending over it (their
        ``q`` per step they cover, ``unexplained`` per step they leave), replaces them."""
        assert isinstance(self._cdp, PoseCdp)
        n = a.end - a.start + 1
        lengths = self._cdp.lengths
        fits = (2 * lengths >= n) & (lengths <= 2 * n)
        scores = self._cdp.anchored(self._kept_states(a.start, a.end, k), fits)
        r = int(np.argmin(scores))
        threshold = self.references[r].threshold
        if not scores[r] <= self.anchor_factor * threshold:
            if self.reject:
                self._reject_inside(a)
            return
        if self.min_excursion > 0 and not self._moves_enough(r, a.start, a.end, k):
            return
        q = float(scores[r]) if self.rank == "score" else float(scores[r]) / threshold
        c = Match(q, r, a.start, a.end, anchored=True)
        if self._clashes(c):
            return
        # every pending match it touches: one left pending would make it clash later
        rivals = [p for p in self._pending if min(c.end, p.end) >= max(c.start, p.start)]
        if rivals and self._moving_cost(rivals, c) <= self._moving_cost([c], *rivals):
            return
        self._pending = [p for p in self._pending if p not in rivals]
        self._pending.append(c)

    def _reject_inside(self, a: Activity) -> None:
        """Drop the pending sub-span matches that lie mostly (over half their steps) inside
        activity ``a``, which no reference matches whole: a motion the model was not taught,
        or one too unlike every example, whose pieces would otherwise pass for motions."""
        self._pending = [
            p
            for p in self._pending
            if p.anchored
            or 2 * (min(p.end, a.end) - max(p.start, a.start) + 1) <= p.end - p.start + 1
        ]

    def _moving_cost(self, mine: Sequence[Match], *others: Match) -> float:
        """What the matches ``mine`` cost as the explanation of the union of their spans
        and ``others``': ``q`` per step they cover, ``unexplained`` per *moving* step of the
        union they leave (cover's count, where still steps need no explaining)."""
        lo = min(p.start for p in (*mine, *others))
        hi = max(p.end for p in (*mine, *others))
        moving = np.diff(self._moving[lo : hi + 2]).astype(bool)
        covered = np.zeros(hi - lo + 1, dtype=bool)
        for p in mine:
            covered[p.start - lo : p.end - lo + 1] = True
        cost = sum(p.q * (p.end - p.start + 1) for p in mine)
        return cost + self.unexplained * int(np.count_nonzero(moving & ~covered))

    def _held_anchored(self, p: Match, partial: np.ndarray) -> bool:
        """Whether a whole-activity match ``p`` may be the first part of a longer motion
        (one with a pause in it): a partial match under its threshold, of a reference
        longer than ``p``'s span, began with it, at most ``hold_margin`` times ``p``'s
        score per step (with raw scores), while the body has been still no longer than
        :data:`PAUSE_TEMPO` times the longest pause inside that reference's example."""
        longer = self._cdp.lengths > p.end - p.start + 1
        began = longer & (partial >= 0) & (partial <= p.start + 2)
        if self.rank == "score":
            began &= self._cdp.partial_scores <= self.hold_margin * p.q
        began &= self._still_under_way()
        return bool(np.any(began))

    def _step_time(self, step: int) -> float:
        return self.origin + step * self.step_s + self.start_offset_s

    def _closes(self, o: OpenCandidate) -> bool:
        """Whether a detection emitted at this step ends the open candidate ``o``: one of
        its label overlapping it. (One of another label over it cancels it.)"""
        return any(self._labels[p.ref] == o.label and p.end >= o.start for p in self._just)

    def _track_candidates(self, k: int, decided_at: float) -> list[Candidate | Cancel]:
        """The candidate state machine after step ``k`` (docs/RECOGNITION.md)."""
        out: list[Candidate | Cancel] = []
        o = self._open
        if o is not None:
            if self._closes(o):
                o = None
            elif any(p.end >= o.start for p in self._just):
                out.append(Cancel(o.label, self._step_time(o.start), decided_at))
                o = None
        partial = self._cdp.partial_starts(self._inv_thr, self.candidate_progress)
        scores = self._cdp.partial_scores
        ok = partial >= 0
        if self.min_moving > 0 and ok.any():
            ok &= self._moving_enough(partial, k)
        if o is not None:
            alive = any(self._labels[p.ref] == o.label for p in self._pending) or any(
                self._labels[r] == o.label for r in np.flatnonzero(ok).tolist()
            )
            if alive:
                o.alive = k
            elif k - o.alive > self.horizon:
                out.append(Cancel(o.label, self._step_time(o.start), decided_at))
                o = None
        if o is None:
            best: tuple[float, str, int, float] | None = None
            for p in self._pending:  # full matches waiting for confirmation
                score = p.q if self.rank == "score" else p.q * self.references[p.ref].threshold
                if best is None or score < best[0]:
                    best = (score, self._labels[p.ref], p.start, 1.0)
            for r in np.flatnonzero(ok).tolist():
                c = Match(float(scores[r]), r, int(partial[r]), k)
                if self._clashes(c):
                    continue  # the rest of a motion already emitted
                if best is None or scores[r] < best[0]:
                    best = (float(scores[r]), self._labels[r], int(partial[r]),
                            float(self._cdp.partial_progress[r]))  # fmt: skip
            if best is not None:
                o = OpenCandidate(best[1], best[2], k)
                out.append(
                    Candidate(best[1], self._step_time(best[2]), best[0], best[3], decided_at)
                )
        self._open = o
        return out
