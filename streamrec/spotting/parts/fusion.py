"""Per-part detections -> whole-body events: a score-weighted vote over parts.

Every body part runs its own spotter and emits :class:`~streamrec.events.Detection` s with
``part`` set to its marker; they arrive late and out of order across parts. :class:`Fusion`
groups the votes that cover the same stretch of time, waits ``window_s`` seconds (stream
time) for the other parts, then emits one ``part="body"`` event per group, once, never
retracted. The rules, exactly:

**Overlap.** ``overlap(a, b) = |a ∩ b| / min(|a|, |b|)``, the intersection over the
*shorter* span (the overlap coefficient): 1 when one span lies inside the other, 0 when they
are disjoint or only touch. A zero-length span overlaps ``b`` by 1 if it lies inside ``b``
(ends included), else 0. Parts move for different stretches of one motion (the wrist
longer than the shoulder), which is why the shorter span, not the union (IoU), is the
reference.

**Grouping.** A group is *open* until its close time
``close = decided_at of its first vote + window_s``; when every part of ``parts`` has voted,
it closes early at the latest ``decided_at`` of its votes. A vote ``d`` joins an open group
when ``d.decided_at <= close``, its part has not voted in the group yet, and it overlaps
*every* vote of the group by at least ``min_overlap`` (no chaining); among several such
groups it joins the one whose smallest overlap is largest (ties: the oldest group).

**Late votes.** A vote that cannot join and overlaps, by at least ``min_overlap``, the span
of a group that closed at most ``late_s`` seconds before ``d.decided_at`` came after the
window of its motion: it is dropped and counted in ``stats["late"]`` (the motion was already
decided; emitting it again would duplicate it). Any other vote opens a new group.

**Active parts.** Given ``active_parts`` (label -> the parts that move in that motion,
learned in training), one part may vote once per *label* in a group (a stroke shared by
two motions votes for both), and labels are ranked by ``coverage - intrusion_weight *
intrusion`` instead of total strength: coverage is the mean over the label's active parts
of their strongest vote for it (0 for a part that did not vote), intrusion the share of
the *other* parts that voted in the group at all (they moved, which the label does not
expect). A label needs ``min_parts_by_label[label]`` (else ``min_parts``) supporting
active parts.

**Vote.** Vote ``i`` (part ``p``, score ``s``) has strength ``v_i = w_p * (1 - clip(s, 0,
1))`` (score 0 = exact match, 1 = every symbol wrong); ``w_p`` is ``weights[p]`` (default 1).
The winning label has the largest total strength; ties go to more supporting parts, then the
lower mean score, then the alphabetically first label. If it has fewer than ``min_parts``
supporting parts the group is dropped and counted (``stats["dropped_groups"]``,
``stats["dropped_votes"]``); otherwise one event is emitted with

- ``start`` / ``end``: the weighted medians of the winning votes' starts / ends, weights
  ``v_i`` (the part weights ``w_p`` if every ``v_i`` is 0). Weighted median: sort the
  values; it is the first value at which the cumulative weight exceeds half the total, or
  the mean of that value and the next one when the cumulative weight equals exactly half
  (so equal weights give the ordinary median);
- ``score``: the mean of the winning votes' scores weighted by ``w_p``;
- ``start_frame`` / ``end_frame``: the same weighted medians of the votes' frames (rounded
  down / up) when every winning vote has frames, else -1;
- ``decided_at``: the group's close time, the stream time from which no vote can change
  it. The stage hands the event out at the first :meth:`Fusion.update` or
  :meth:`Fusion.tick` with a later time (or at :meth:`Fusion.flush`).

Emitted events come out in order of ``(decided_at, start, end, label)``. The result depends
only on the detections and their ``decided_at``, not on when ``tick`` is called, provided
every detection is fed before any tick past its ``decided_at`` (the pipeline does this:
the spotters and the fusion run on the same frame clock). :func:`fuse` is the batch form.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from streamrec.errors import InputError
from streamrec.events import Detection
from streamrec.spotting.parts.fusion_options import BODY, check_fusion_options
from streamrec.spotting.parts.spans import overlap, weighted_median

__all__ = ["BODY", "Fusion", "fuse", "overlap", "weighted_median"]


_STAT_KEYS = (
    "detections",
    "late",
    "groups",
    "events",
    "dropped_groups",
    "dropped_votes",
    "winning_votes",
    "outvoted_votes",
)


@dataclass
class _Group:
    seq: int
    close: float
    votes: list[Detection] = field(default_factory=list)
    parts: set[str] = field(default_factory=set)
    # set when the group closes: the consensus span of its best label
    span: tuple[float, float] | None = None


class Fusion:
    """Score-weighted vote of the per-part detections of ``parts`` into body events.

    ``min_parts`` is the least number of parts that must support the winning label: an int
    ``>= 1``, or a float in ``(0, 1]`` meaning that fraction of ``parts`` (rounded up).
    ``window_s`` is how long (stream seconds, after the first vote's ``decided_at``) a group
    waits for the other parts; ``late_s`` how long after a group closes a vote overlapping
    it is still recognised as late (and dropped) rather than opening a new group; this also
    bounds the memory. ``min_overlap`` in ``(0, 1]`` is the overlap a vote needs with every
    vote of a group to join it. ``weights`` maps parts to vote weights ``> 0`` (unlisted
    parts weigh 1). ``min_parts_by_label`` overrides ``min_parts`` per label (the model
    asks for about half of the parts that take part in each motion). ``active_parts`` maps
    a label to the parts that move in it; with it, labels are ranked by *coverage minus
    intrusion* (module docstring) instead of total strength. See the module docstring for
    the exact rules.
    """

    def __init__(
        self,
        parts: Sequence[str],
        *,
        min_parts: int | float = 1,
        window_s: float = 0.5,
        weights: Mapping[str, float] | None = None,
        min_overlap: float = 0.5,
        late_s: float = 10.0,
        min_parts_by_label: Mapping[str, int] | None = None,
        active_parts: Mapping[str, Sequence[str]] | None = None,
        intrusion_weight: float = 1.0,
    ) -> None:
        self.parts = tuple(parts)
        self.min_parts_by_label = dict(min_parts_by_label or {})
        self.active_parts = {k: tuple(v) for k, v in (active_parts or {}).items()}
        self.intrusion_weight = intrusion_weight
        self.min_parts = min_parts
        self.window_s = window_s
        self.weights = dict(weights) if weights is not None else None
        self.min_overlap = min_overlap
        self.late_s = late_s
        self._need, self._w = check_fusion_options(
            self.parts,
            min_parts=min_parts,
            window_s=window_s,
            weights=self.weights,
            min_overlap=min_overlap,
            late_s=late_s,
            min_parts_by_label=self.min_parts_by_label,
            active_parts=self.active_parts,
            intrusion_weight=intrusion_weight,
        )
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next detection starts a new stream."""
        self._open: list[_Group] = []
        self._closed: list[_Group] = []  # recently closed, kept for the late-vote rule
        self._seq = 0
        self._time = -math.inf  # stream time reached (ticks and votes' decided_at)
        self._last_tick = -math.inf
        self._flushed = False
        self._stats = dict.fromkeys(_STAT_KEYS, 0)

    def __repr__(self) -> str:
        return (
            f"Fusion(parts={list(self.parts)!r}, min_parts={self.min_parts!r}, "
            f"window_s={self.window_s!r}, weights={self.weights!r}, "
            f"min_overlap={self.min_overlap!r}, late_s={self.late_s!r})"
        )

    @property
    def required_parts(self) -> int:
        """``min_parts`` as a number of parts."""
        return self._need

    @property
    def stats(self) -> dict[str, int]:
        """Counts since the last reset (a copy).

        ``detections`` votes received; ``late`` votes dropped as late; ``groups`` groups
        closed; ``events`` body events emitted; ``dropped_groups`` / ``dropped_votes``
        groups (and their votes) dropped for too few supporting parts; ``winning_votes`` /
        ``outvoted_votes`` votes of emitted groups for the winning / a losing label. Every
        vote is in exactly one of ``late``, ``dropped_votes``, ``winning_votes``,
        ``outvoted_votes`` or :attr:`n_pending`.
        """
        return dict(self._stats)

    @property
    def n_pending(self) -> int:
        """Votes in groups that are still open."""
        return sum(len(g.votes) for g in self._open)

    @property
    def next_close(self) -> float | None:
        """Earliest close time of the open groups (``None`` if there is none): the next
        group falls due at the first :meth:`update` or :meth:`tick` with a later time."""
        return min((g.close for g in self._open), default=None)

    def update(self, detection: Detection) -> list[Detection]:
        """Feed one per-part vote; returns the events of groups that closed before its
        ``decided_at`` (the stream has reached that time)."""
        self._check_open()
        d = detection
        if d.part not in self._w:
            raise InputError(
                f"detection of part {d.part!r}: fusion takes the parts {list(self.parts)}"
            )
        for name in ("start", "end", "score", "decided_at"):
            if not math.isfinite(getattr(d, name)):
                raise InputError(f"detection {d.label!r} of {d.part!r}: {name} is not finite")
        if d.end < d.start:
            raise InputError(
                f"detection {d.label!r} of {d.part!r}: end {d.end} precedes start {d.start}"
            )
        self._stats["detections"] += 1
        out = self._advance(d.decided_at)
        self._place(d)
        return out

    def tick(self, time: float) -> list[Detection]:
        """The stream has reached ``time`` seconds: emit the groups that closed before it."""
        self._check_open()
        if not math.isfinite(time):
            raise InputError(f"fusion tick time must be finite, got {time!r}")
        if time < self._last_tick:
            raise InputError(
                f"fusion tick times must not go back (last {self._last_tick:.6f} s, got "
                f"{time:.6f} s)"
            )
        self._last_tick = time
        return self._advance(time)

    def flush(self) -> list[Detection]:
        """End of stream: close every open group. A second flush returns nothing."""
        if self._flushed:
            return []
        self._flushed = True
        out = self._close(self._open)
        self._open = []
        self._closed = []
        return out

    # -- internals ---------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._flushed:
            raise InputError("fusion was flushed; call reset() before feeding a new stream")

    def _advance(self, time: float) -> list[Detection]:
        if time <= self._time:
            return []
        self._time = time
        due = [g for g in self._open if g.close < time]
        if due:
            self._open = [g for g in self._open if g.close >= time]
        out = self._close(due)
        self._closed = [g for g in self._closed if g.close >= time - self.late_s]
        return out

    def _close(self, groups: Iterable[_Group]) -> list[Detection]:
        events: list[tuple[tuple[float, float, float, str, int], Detection]] = []
        for g in groups:
            self._stats["groups"] += 1
            event = self._decide(g)
            self._closed.append(g)
            if event is not None:
                key = (event.decided_at, event.start, event.end, event.label, g.seq)
                events.append((key, event))
        events.sort(key=lambda item: item[0])
        return [e for _, e in events]

    def _place(self, d: Detection) -> None:
        best: _Group | None = None
        best_ov = -1.0
        for g in self._open:  # creation order, so ties keep the oldest group
            if d.decided_at > g.close or any(
                v.part == d.part and v.label == d.label for v in g.votes
            ):
                continue
            ov = min(overlap(d.start, d.end, v.start, v.end) for v in g.votes)
            if ov >= self.min_overlap and ov > best_ov:
                best, best_ov = g, ov
        if best is not None:
            best.votes.append(d)
            best.parts.add(d.part)
            if len(best.parts) == len(self.parts):
                best.close = max(v.decided_at for v in best.votes)
            return
        for g in self._closed:  # every group with close < d.decided_at is closed by now
            if (
                g.span is not None
                and g.close < d.decided_at <= g.close + self.late_s
                and overlap(d.start, d.end, *g.span) >= self.min_overlap
            ):
                self._stats["late"] += 1
                return
        g = _Group(self._seq, d.decided_at + self.window_s, [d], {d.part})
        self._seq += 1
        if len(self.parts) == 1:
            g.close = d.decided_at
        self._open.append(g)

    def _decide(self, g: _Group) -> Detection | None:
        strength: dict[str, float] = {}
        by_label: dict[str, list[Detection]] = {}
        for v in g.votes:
            by_label.setdefault(v.label, []).append(v)
            strength[v.label] = strength.get(v.label, 0.0) + self._strength(v)

        def support(label: str) -> float:
            act = self.active_parts.get(label)
            if act is None:
                return strength[label]
            best: dict[str, float] = {}
            for v in by_label[label]:
                if v.part in act:
                    best[v.part] = max(best.get(v.part, 0.0), self._strength(v))
            others = [p for p in self.parts if p not in act]
            intrusion = sum(1 for p in others if p in g.parts) / max(1, len(others))
            return math.fsum(best.values()) / len(act) - self.intrusion_weight * intrusion

        def rank(label: str) -> tuple[float, int, float, str]:
            votes = by_label[label]
            mean_score = math.fsum(v.score for v in votes) / len(votes)
            return (-support(label), -len(votes), mean_score, label)

        label = min(by_label, key=rank)
        votes = by_label[label]
        ws = [self._strength(v) for v in votes]
        if not any(w > 0 for w in ws):
            ws = [self._w[v.part] for v in votes]
        start = weighted_median([v.start for v in votes], ws)
        end = weighted_median([v.end for v in votes], ws)
        g.span = (start, end)
        supporting = {v.part for v in votes if v.part in self.active_parts.get(label, self.parts)}
        if len(supporting) < self.min_parts_by_label.get(label, self._need):
            self._stats["dropped_groups"] += 1
            self._stats["dropped_votes"] += len(g.votes)
            return None
        pw = [self._w[v.part] for v in votes]
        score = math.fsum(w * v.score for w, v in zip(pw, votes, strict=True)) / math.fsum(pw)
        start_frame = end_frame = -1
        if all(v.start_frame >= 0 and v.end_frame >= 0 for v in votes):
            start_frame = math.floor(weighted_median([float(v.start_frame) for v in votes], ws))
            end_frame = math.ceil(weighted_median([float(v.end_frame) for v in votes], ws))
        self._stats["events"] += 1
        self._stats["winning_votes"] += len(votes)
        self._stats["outvoted_votes"] += len(g.votes) - len(votes)
        return Detection(label, BODY, start, end, score, g.close, start_frame, end_frame)

    def _strength(self, v: Detection) -> float:
        return self._w[v.part] * (1.0 - min(1.0, max(0.0, v.score)))


def fuse(
    detections: Iterable[Detection],
    parts: Sequence[str],
    *,
    min_parts: int | float = 1,
    window_s: float = 0.5,
    weights: Mapping[str, float] | None = None,
    min_overlap: float = 0.5,
    late_s: float = 10.0,
    min_parts_by_label: Mapping[str, int] | None = None,
    active_parts: Mapping[str, Sequence[str]] | None = None,
    intrusion_weight: float = 1.0,
) -> list[Detection]:
    """Batch form of :class:`Fusion`: the body events of ``detections`` of ``parts``.

    The detections are fed in order of ``(decided_at, part order, start, end, label,
    score)``, each fed at its ``decided_at``, then the stage is flushed; the options are
    those of :class:`Fusion`. Gives what a stream fed at the same times gives.
    """
    fusion = Fusion(
        parts,
        min_parts=min_parts,
        window_s=window_s,
        weights=weights,
        min_overlap=min_overlap,
        late_s=late_s,
        min_parts_by_label=min_parts_by_label,
        active_parts=active_parts,
        intrusion_weight=intrusion_weight,
    )
    rank = {p: i for i, p in enumerate(fusion.parts)}
    ordered = sorted(
        detections,
        key=lambda d: (d.decided_at, rank.get(d.part, -1), d.start, d.end, d.label, d.score),
    )
    out: list[Detection] = []
    for d in ordered:
        out.extend(fusion.update(d))
    out.extend(fusion.flush())
    return out
