"""Early candidates of the body spotter: the state machine possible / began -> ended (a
:class:`~streamrec.events.Detection`) | cancelled (docs/RECOGNITION.md). Functions of the
:class:`~streamrec.spotting.body.spotter.BodySpotter` whose state they read and move."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from streamrec.events import Cancel, Candidate
from streamrec.spotting.body.matches import Match, OpenCandidate

if TYPE_CHECKING:
    from streamrec.spotting.body.spotter import BodySpotter

__all__ = ["closes", "step_time", "track_candidates"]


def step_time(s: BodySpotter, step: int) -> float:
    return s.origin + step * s.step_s + s.start_offset_s


def closes(s: BodySpotter, o: OpenCandidate) -> bool:
    """Whether a detection emitted at this step ends the open candidate ``o``: one of
    its label overlapping it. (One of another label over it cancels it.)"""
    return any(s._labels[p.ref] == o.label and p.end >= o.start for p in s._just)


def track_candidates(s: BodySpotter, k: int, decided_at: float) -> list[Candidate | Cancel]:
    """The candidate state machine after step ``k`` (docs/RECOGNITION.md)."""
    out: list[Candidate | Cancel] = []
    o = s._open
    if o is not None:
        if closes(s, o):
            o = None
        elif any(p.end >= o.start for p in s._just):
            out.append(Cancel(o.label, step_time(s, o.start), decided_at))
            o = None
    partial = s._cdp.partial_starts(s._inv_thr, s.candidate_progress)
    scores = s._cdp.partial_scores
    ok = partial >= 0
    if s.min_moving > 0 and ok.any():
        ok &= s._moving_enough(partial, k)
    if o is not None:
        alive = any(s._labels[p.ref] == o.label for p in s._pending) or any(
            s._labels[r] == o.label for r in np.flatnonzero(ok).tolist()
        )
        if alive:
            o.alive = k
        elif k - o.alive > s.horizon:
            out.append(Cancel(o.label, step_time(s, o.start), decided_at))
            o = None
    if o is None:
        best: tuple[float, str, int, float] | None = None
        for p in s._pending:  # full matches waiting for confirmation
            score = p.q if s.rank == "score" else p.q * s.references[p.ref].threshold
            if best is None or score < best[0]:
                best = (score, s._labels[p.ref], p.start, 1.0)
        for r in np.flatnonzero(ok).tolist():
            c = Match(float(scores[r]), r, int(partial[r]), k)
            if s._clashes(c):
                continue  # the rest of a motion already emitted
            if best is None or scores[r] < best[0]:
                best = (float(scores[r]), s._labels[r], int(partial[r]),
                        float(s._cdp.partial_progress[r]))  # fmt: skip
        if best is not None:
            o = OpenCandidate(best[1], best[2], k)
            out.append(Candidate(best[1], step_time(s, best[2]), best[0], best[3], decided_at))
    s._open = o
    return out
