"""Movements as data (moves, strokes, beats, exercises) and the timeline that renders them.

A :class:`Move` drives one DOF during a beat; a :class:`Stroke` is a named group of moves,
one primitive movement of one or more body parts (exercises that share a stroke share the
exact motion of those parts); a :class:`Beat` runs strokes concurrently for a duration; an
:class:`Exercise` is one repetition: a sequence of beats from and back to its start pose.

Timing inside a move is minimum-jerk (``10τ³ − 15τ⁴ + 6τ⁵``), so every DOF starts and stops
with zero velocity and acceleration: speed profiles have clear start, stop and reversal points.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from streamrec.errors import ConfigError
from streamrec.synth.body import (
    BOOKKEEPING_DOFS,
    DOF_INDEX,
    DOFS,
    LATERAL_DOFS,
    LIMITS,
    MARKER_INDEX,
    NEUTRAL,
    Performer,
    neutral_vector,
    skeleton,
)

_FEET = [MARKER_INDEX[m] for m in ("l_heel", "l_toe", "r_heel", "r_toe")]

#: Move kinds. ``to``: minimum-jerk to ``value``; ``early``/``late``: the same squeezed into
#: the first/last quarter of the beat (weight shifts before a foot lifts / after it lands);
#: ``lead``/``lag``: minimum-jerk ``s`` warped to ``1 − (1 − s)²`` / ``s²`` (a knee that
#: bends ahead of the hip lifts the foot straight up, one that straightens after it puts the
#: foot straight down);
#: ``bump``: out by ``value`` and back; ``sin``/``vers``: ``value·sin φ`` / ``value·(1−cos φ)/2``
#: with a minimum-jerk phase ``φ`` over one turn (two of them trace a circle); ``osc``:
#: ``cycles`` quick out-and-back oscillations of size ``value`` (scratching, shaking);
#: ``level``: minimum-jerk to the value that puts both feet at the same height once the
#: beat's other moves are done (a lunge's back knee), ``value`` if there is none.
KINDS: tuple[str, ...] = (
    "to", "early", "late", "lead", "lag", "bump", "sin", "vers", "osc", "level"
)  # fmt: skip
_TO_KINDS = frozenset({"to", "early", "late", "lead", "lag", "level"})


@dataclass(frozen=True)
class Move:
    """Drive DOF ``dof`` during a beat: see :data:`KINDS` for what ``value`` means."""

    dof: str
    value: float
    kind: str = "to"
    cycles: int = 1

    def __post_init__(self) -> None:
        if self.dof not in DOF_INDEX:
            raise ConfigError(f"move of unknown DOF {self.dof!r}: expected one of {DOFS}")
        if self.kind not in KINDS:
            raise ConfigError(f"move kind {self.kind!r}: expected one of {KINDS}")
        if self.cycles < 1:
            raise ConfigError(f"move cycles must be >= 1, got {self.cycles}")

    def mirrored(self) -> Move:
        """The same move on the other side of the body."""
        dof, value = self.dof, self.value
        if dof[:2] in ("l_", "r_"):
            dof = ("r_" if dof[0] == "l" else "l_") + dof[2:]
        elif dof in LATERAL_DOFS:
            value = -value
        elif dof == "support":
            value = 1.0 - value if self.kind in _TO_KINDS else -value
        return Move(dof, value, self.kind, self.cycles)


@dataclass(frozen=True)
class Stroke:
    """A named primitive movement: moves that run together for one beat."""

    name: str
    moves: tuple[Move, ...]

    def mirrored(self, name: str) -> Stroke:
        return Stroke(name, tuple(m.mirrored() for m in self.moves))


def moves(kind: str, values: Mapping[str, float], cycles: int = 1) -> tuple[Move, ...]:
    """One move of ``kind`` per DOF in ``values``."""
    return tuple(Move(d, float(v), kind, cycles) for d, v in values.items())


def stroke(name: str, *groups: tuple[Move, ...]) -> Stroke:
    """A stroke made of the given groups of moves."""
    return Stroke(name, tuple(m for g in groups for m in g))


@dataclass(frozen=True)
class Beat:
    """Strokes performed together for ``duration`` seconds (at tempo 1); none = a hold."""

    duration: float
    strokes: tuple[Stroke, ...] = ()

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ConfigError(f"beat duration must be positive, got {self.duration}")
        dofs = [m.dof for s in self.strokes for m in s.moves]
        if len(set(dofs)) != len(dofs):
            twice = sorted({d for d in dofs if dofs.count(d) > 1})
            raise ConfigError(f"beat of {[s.name for s in self.strokes]} moves {twice} twice")


@dataclass(frozen=True)
class Exercise:
    """One repetition of a movement: ``beats`` from the ``start`` pose back to it.

    ``start`` lists DOFs that differ from the neutral pose (e.g. a boxing guard); the
    performer moves into it before the first repetition and out of it after the last.
    """

    name: str
    beats: tuple[Beat, ...]
    start: Mapping[str, float] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if not self.beats or not self.beats[0].strokes or not self.beats[-1].strokes:
            raise ConfigError(f"exercise {self.name!r} must begin and end with a movement")
        for d in self.start:
            if d not in DOF_INDEX:
                raise ConfigError(f"exercise {self.name!r}: start pose of unknown DOF {d!r}")

    @property
    def duration(self) -> float:
        """Seconds of one repetition at tempo 1."""
        return float(sum(b.duration for b in self.beats))

    @property
    def strokes(self) -> tuple[str, ...]:
        """Names of the strokes, in order of performance (a stroke used twice appears twice)."""
        return tuple(s.name for b in self.beats for s in b.strokes)

    def start_pose(self) -> dict[str, float]:
        """The full start pose (neutral values where ``start`` says nothing)."""
        return {**NEUTRAL, **self.start}


@dataclass(frozen=True)
class Span:
    """A stretch of a generated timeline: ``kind`` is ``rep``, ``transition``, ``rest``,
    ``pause``, ``distractor`` or ``stroke``; ``name`` the exercise, distractor or stroke."""

    kind: str
    name: str
    start: float
    end: float


# --- profiles ------------------------------------------------------------------------------


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """``10τ³ − 15τ⁴ + 6τ⁵`` on ``τ`` clipped to [0, 1]."""
    x = np.clip(tau, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _shape(kind: str, tau: np.ndarray, cycles: np.ndarray) -> np.ndarray:
    if kind in ("to", "level"):
        return minimum_jerk(tau)
    if kind == "early":
        return minimum_jerk(tau / 0.25)
    if kind == "late":
        return minimum_jerk((tau - 0.75) / 0.25)
    if kind == "lead":
        return 1.0 - (1.0 - minimum_jerk(tau)) ** 2
    if kind == "lag":
        return minimum_jerk(tau) ** 2
    if kind == "bump":
        return 64.0 * tau**3 * (1.0 - tau) ** 3
    if kind == "sin":
        return np.sin(2.0 * np.pi * minimum_jerk(tau))
    if kind == "vers":
        return 0.5 * (1.0 - np.cos(2.0 * np.pi * minimum_jerk(tau)))
    if kind == "osc":
        return 0.5 * (1.0 - np.cos(2.0 * np.pi * cycles * tau))
    raise ConfigError(f"move kind {kind!r}: expected one of {KINDS}")


# --- the timeline --------------------------------------------------------------------------


def scale_value(dof: str, value: float, amplitude: float, kind: str = "to") -> float:
    """``value`` with its excursion from neutral scaled by ``amplitude``, inside the DOF's range."""
    if dof in BOOKKEEPING_DOFS:
        return value
    if kind not in _TO_KINDS:
        return amplitude * value
    neutral = NEUTRAL.get(dof, 0.0)
    lo, hi = LIMITS[dof]
    return float(np.clip(neutral + amplitude * (value - neutral), lo, hi))


class Timeline:
    """Builds DOF tracks beat by beat, then renders them at any frame times.

    Moves continue from wherever each DOF currently is, so the tracks are continuous by
    construction. Every beat, rest and transition is recorded in :attr:`spans`.
    """

    def __init__(self, performer: Performer | None = None) -> None:
        self.performer = Performer() if performer is None else performer
        self.t = 0.0
        self.state = neutral_vector()
        self.spans: list[Span] = []
        self._moves: list[list[tuple[float, float, str, float, float, int]]] = [[] for _ in DOFS]

    def beat(self, beat: Beat, *, tempo: float = 1.0, amplitude: float = 1.0) -> None:
        """Perform ``beat`` at ``tempo`` (speed factor) with joint excursions × ``amplitude``."""
        self.strokes(beat.strokes, beat.duration / tempo, amplitude)

    def strokes(self, strokes: Iterable[Stroke], seconds: float, amplitude: float = 1.0) -> None:
        """Perform ``strokes`` together over ``seconds``."""
        t0, t1 = self.t, self.t + seconds
        strokes = list(strokes)
        moves = [m for s in strokes for m in s.moves]
        for m in sorted(moves, key=lambda m: m.kind == "level"):
            self._move(m, t0, t1, amplitude)
        self.spans.extend(Span("stroke", s.name, t0, t1) for s in strokes)
        self.t = t1

    def _level(self, dof: str, guess: float) -> float:
        """The value of ``dof`` that levels the two feet in the current state (bisection)."""
        i = DOF_INDEX[dof]
        q = self.state[None, :].copy()
        lo, hi = LIMITS[dof]

        def gap(v: float) -> float:
            q[0, i] = v
            z = skeleton(q, self.performer.bones)[0, _FEET, 2]
            return float(z[:2].min() - z[2:].min())

        g_lo, g_hi = gap(lo), gap(hi)
        if g_lo * g_hi > 0:
            return guess
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            g_mid = gap(mid)
            if (g_mid > 0) == (g_lo > 0):
                lo, g_lo = mid, g_mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def _move(self, m: Move, t0: float, t1: float, amplitude: float) -> None:
        i = DOF_INDEX[m.dof]
        v0 = float(self.state[i])
        if m.kind == "level":
            target = self._level(m.dof, m.value)
        else:
            target = scale_value(m.dof, m.value, amplitude, m.kind)
        if m.kind in _TO_KINDS:
            self._moves[i].append((t0, t1, m.kind, v0, target - v0, m.cycles))
            self.state[i] = target
        else:
            self._moves[i].append((t0, t1, m.kind, v0, target, m.cycles))

    def hold(self, seconds: float, kind: str = "", name: str = "") -> None:
        """Stay in the current pose for ``seconds``; ``kind`` records the span if given."""
        if kind:
            self.spans.append(Span(kind, name or kind, self.t, self.t + seconds))
        self.t += seconds

    def to_pose(self, pose: Mapping[str, float], seconds: float, amplitude: float = 1.0) -> bool:
        """Move every DOF in ``pose`` (others: back to neutral) there; False if already there."""
        full = {**NEUTRAL, **pose}
        moves = []
        for d in DOFS:
            target = scale_value(d, full.get(d, 0.0), amplitude)
            if abs(target - self.state[DOF_INDEX[d]]) > 1e-9:
                moves.append(Move(d, target, "to"))
        if not moves:
            return False
        self.strokes([Stroke("transition", tuple(moves))], seconds, amplitude=1.0)
        self.spans.pop()  # transitions are recorded by the caller, not as strokes
        return True

    def render(self, times: np.ndarray) -> np.ndarray:
        """DOF values ``(T, len(DOFS))`` at ``times`` (seconds)."""
        times = np.asarray(times, dtype=np.float64)
        q = np.tile(neutral_vector(), (times.size, 1))
        for i, moves in enumerate(self._moves):
            if not moves:
                continue
            t0 = np.array([m[0] for m in moves])
            dt = np.array([m[1] - m[0] for m in moves])
            kinds = np.array([m[2] for m in moves])
            base = np.array([m[3] for m in moves])
            size = np.array([m[4] for m in moves])
            cycles = np.array([m[5] for m in moves], dtype=np.float64)
            idx = np.searchsorted(t0, times, side="right") - 1
            started = idx >= 0
            j = idx[started]
            tau = np.clip((times[started] - t0[j]) / dt[j], 0.0, 1.0)
            shape = np.empty_like(tau)
            for kind in np.unique(kinds[j]):
                sel = kinds[j] == kind
                shape[sel] = _shape(str(kind), tau[sel], cycles[j][sel])
            q[started, i] = base[j] + size[j] * shape
        return q
