"""What the body spotter decides about: a :class:`Match` of one reference over a span of
steps, the open early candidate, and the two rules that choose between overlapping
matches."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Match", "OpenCandidate", "better", "covers_better"]


@dataclass
class OpenCandidate:
    """The open early candidate: its label, start step and the last step it was alive."""

    label: str
    start: int
    alive: int


@dataclass(frozen=True)
class Match:
    """Reference ``ref`` matched steps ``start..end`` at cost ``q`` (its score, or its
    score over its threshold)."""

    q: float
    ref: int
    start: int
    end: int
    #: a whole-activity match (:mod:`streamrec.spotting.body.activity`): CDP's sub-span
    #: matches never replace it
    anchored: bool = False


def better(c: Match, p: Match) -> bool:
    """Lower ``q`` wins; at equal ``q`` the longer match (it explains more)."""
    return c.q < p.q or (c.q == p.q and c.end - c.start > p.end - p.start)


def covers_better(c: Match, p: Match, unexplained: float = 1.0) -> bool:
    """Whether ``c`` explains the union of the two spans at less cost than ``p``: a
    candidate costs its ``q`` per step it covers and ``unexplained`` (1, the most a
    candidate's ``q`` can be) per step of the union it leaves unexplained. Ties:
    :func:`better`."""
    union = max(c.end, p.end) - min(c.start, p.start) + 1
    n_c = c.end - c.start + 1
    n_p = p.end - p.start + 1
    cost_c = c.q * n_c + unexplained * (union - n_c)
    cost_p = p.q * n_p + unexplained * (union - n_p)
    return cost_c < cost_p or (cost_c == cost_p and better(c, p))
