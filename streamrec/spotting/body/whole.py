"""Whole-activity matching of the body spotter (pose references only): the body's
activities are tracked (:mod:`streamrec.spotting.body.activity`), matches that reach an
open activity wait for it to close, and the closed activity is matched whole (with
``reject``, an activity no reference matches whole drops the sub-span matches inside
it); and the excursion check, which compares how far a span moves with how far its
reference does.
Functions of the :class:`~streamrec.spotting.body.spotter.BodySpotter` whose state they
read and move."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from streamrec.kernels.body_cdp import excursion as _excursion
from streamrec.spotting.body.activity import Activity
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.matches import Match

if TYPE_CHECKING:
    from streamrec.spotting.body.spotter import BodySpotter

__all__ = [
    "PAUSE_TEMPO",
    "anchor",
    "awaits_activity",
    "excursion",
    "held_anchored",
    "kept_states",
    "moves_enough",
    "moving_cost",
    "reject_inside",
    "remember",
    "track_activity",
]


#: How much longer than in its example a pause inside a motion may last: a performer at
#: half the tempo (CDP's slowest slope) pauses twice as long.
PAUSE_TEMPO = 2


def excursion(states: np.ndarray) -> float:
    """How far a sequence of pose states ``(n, D)`` moves from rest: the mean over its
    states of the RMS distance to the nearer of its first and last state
    (:func:`~streamrec.kernels.body_cdp.excursion`)."""
    return float(_excursion(np.ascontiguousarray(states, dtype=np.float64)))


def kept_states(s: BodySpotter, start: int, end: int, k: int) -> np.ndarray:
    """The kept states of steps ``start..end`` (``k``: the last step)."""
    first = s._n_recent - 1 - (k - start)
    return s._recent[first : first + end - start + 1]


def moves_enough(s: BodySpotter, r: int, start: int, end: int, k: int) -> bool:
    """Whether steps ``start..end`` move about as much as reference ``r`` does: their
    excursion from their own end poses (:func:`excursion`) is at least
    ``min_excursion`` times the reference's. A shift of weight or a posture change
    between two motions lies as close to some reference as people lie to each other,
    but moves far less."""
    return excursion(kept_states(s, start, end, k)) >= s.min_excursion * s._excursion[r]


def remember(s: BodySpotter, x: np.ndarray) -> None:
    """Keep state ``x`` among the last ones (enough for the longest activity)."""
    buf = s._recent
    if s._n_recent == len(buf):  # full: keep the newer half
        half = len(buf) // 2
        buf[:half] = buf[half:]
        s._n_recent = half
    buf[s._n_recent] = x
    s._n_recent += 1


def awaits_activity(s: BodySpotter, p: Match) -> bool:
    """Whether the sub-span match ``p`` waits for the open activity it reaches."""
    return not p.anchored and s._activity is not None and s._activity.waits_for(p.end)


def track_activity(s: BodySpotter, k: int, moving: bool) -> Activity | None:
    """Step ``k`` of the activity tracker and of the CDP anchored at the open
    activity's start; an activity no whole-activity reference can still explain
    (none has a match from its start, partial or full, under ``anchor_factor`` times
    its threshold) is given up: what waits for it goes on at once."""
    act = s._activity
    assert act is not None and s._from_start is not None
    opened = act.start is None and moving
    done = act.step(k, moving)
    if opened:
        s._from_start.reset()
    if act.start is not None and not act.long:
        assert isinstance(s._cdp, PoseCdp)
        f = s._from_start
        f.follow(s._cdp)
        inv = s._inv_anchor
        if not f.any_under(inv, s._whole):
            act.long = True
    return done


def anchor(s: BodySpotter, a: Activity, k: int) -> None:
    """Match the closed activity ``a`` whole (references of half to twice its length:
    the tempo range of CDP's slopes). The best, if close enough and a cheaper
    explanation of the activity than the sub-span matches pending over it (their
    ``q`` per step they cover, ``unexplained`` per step they leave), replaces them."""
    assert isinstance(s._cdp, PoseCdp)
    n = a.end - a.start + 1
    lengths = s._cdp.lengths
    fits = (2 * lengths >= n) & (lengths <= 2 * n)
    scores = s._cdp.anchored(kept_states(s, a.start, a.end, k), fits)
    r = int(np.argmin(scores))
    threshold = s.references[r].threshold
    if not scores[r] <= s.anchor_factor * threshold:
        if s.reject:
            reject_inside(s, a)
        return
    if s.min_excursion > 0 and not moves_enough(s, r, a.start, a.end, k):
        return
    q = float(scores[r]) if s.rank == "score" else float(scores[r]) / threshold
    c = Match(q, r, a.start, a.end, anchored=True)
    if s._clashes(c):
        return
    # every pending match it touches: one left pending would make it clash later
    rivals = [p for p in s._pending if min(c.end, p.end) >= max(c.start, p.start)]
    if rivals and moving_cost(s, rivals, c) <= moving_cost(s, [c], *rivals):
        return
    s._pending = [p for p in s._pending if p not in rivals]
    s._pending.append(c)


def reject_inside(s: BodySpotter, a: Activity) -> None:
    """Drop the pending sub-span matches that lie mostly (over half their steps) inside
    activity ``a``, which no reference matches whole: a motion the model was not taught,
    or one too unlike every example, whose pieces would otherwise pass for motions."""
    s._pending = [
        p
        for p in s._pending
        if p.anchored or 2 * (min(p.end, a.end) - max(p.start, a.start) + 1) <= p.end - p.start + 1
    ]


def moving_cost(s: BodySpotter, mine: Sequence[Match], *others: Match) -> float:
    """What the matches ``mine`` cost as the explanation of the union of their spans
    and ``others``': ``q`` per step they cover, ``unexplained`` per *moving* step of the
    union they leave (cover's count, where still steps need no explaining)."""
    lo = min(p.start for p in (*mine, *others))
    hi = max(p.end for p in (*mine, *others))
    moving = np.diff(s._moving[lo : hi + 2]).astype(bool)
    covered = np.zeros(hi - lo + 1, dtype=bool)
    for p in mine:
        covered[p.start - lo : p.end - lo + 1] = True
    cost = sum(p.q * (p.end - p.start + 1) for p in mine)
    return cost + s.unexplained * int(np.count_nonzero(moving & ~covered))


def held_anchored(s: BodySpotter, p: Match, partial: np.ndarray) -> bool:
    """Whether a whole-activity match ``p`` may be the first part of a longer motion
    (one with a pause in it): a partial match under its threshold, of a reference
    longer than ``p``'s span, began with it, at most ``hold_margin`` times ``p``'s
    score per step (with raw scores), while the body has been still no longer than
    :data:`PAUSE_TEMPO` times the longest pause inside that reference's example."""
    longer = s._cdp.lengths > p.end - p.start + 1
    began = longer & (partial >= 0) & (partial <= p.start + 2)
    if s.rank == "score":
        began &= s._cdp.partial_scores <= s.hold_margin * p.q
    began &= s._still_under_way()
    return bool(np.any(began))
