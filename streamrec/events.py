"""What the stages emit: frozen dataclasses, one per kind of event.

The events a live pipeline sends carry an ``id`` (``RUN-N``: the run's random tag and
the event's number in it; not compared by ``==``). It is the same on every delivery of
the event, so a receiver that may see an event twice (MQTT QoS 1 is at-least-once) drops
the second by it. Events of the offline recognizer have none (``""``, left out of JSON).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from streamrec.kernels import breakpoints as _bp

_KIND_NAMES = (
    (_bp.SOFT, "soft"),
    (_bp.RUN_START, "run_start"),
    (_bp.RUN_END, "run_end"),
    (_bp.REST_ON, "rest_on"),
    (_bp.REST_OFF, "rest_off"),
    (_bp.FORCED, "forced"),
)


def kind_names(kind: int) -> tuple[str, ...]:
    """Names of the flags set in a breakpoint ``kind``."""
    return tuple(name for bit, name in _KIND_NAMES if kind & bit)


@dataclass(frozen=True)
class Breakpoint:
    """A confirmed boundary of body part ``part`` at ``frame`` (time ``time`` seconds).

    ``kind`` holds the flags of :mod:`streamrec.kernels.breakpoints` (``SOFT`` for a
    speed-change breakpoint, the others for run, rest and forced boundaries);
    ``decided_frame`` is the stream frame at which it was confirmed.
    """

    part: str
    frame: int
    time: float
    kind: int
    decided_frame: int

    @property
    def kinds(self) -> tuple[str, ...]:
        return kind_names(self.kind)


@dataclass(frozen=True, eq=False)
class Segment:
    """The trajectory of one body part between two consecutive breakpoints.

    ``positions`` is ``(end_frame - start_frame + 1, 3)`` metres, short gaps filled;
    ``times`` the frame times; ``rest`` is true for a segment inside a rest; ``end_kind``
    holds the flags of the breakpoint that ends it (``REST_ON``: a rest follows; ``RUN_END``:
    the marker is lost after it).
    """

    part: str
    start_frame: int
    end_frame: int
    start: float
    end: float
    positions: np.ndarray
    times: np.ndarray
    rest: bool
    decided_frame: int
    end_kind: int = 0

    @property
    def n_frames(self) -> int:
        return self.end_frame - self.start_frame + 1

    def to_json(self) -> dict[str, Any]:
        """The ``{"type": "segment", ...}`` object printed by ``streamrec segment``."""
        return {
            "type": "segment",
            "part": self.part,
            "start": round(self.start, 6),
            "end": round(self.end, 6),
            "n_frames": self.n_frames,
        }


@dataclass(frozen=True)
class Symbol:
    """A segment of ``part`` given the primitive-motion symbol ``symbol`` (cluster index).

    ``distance`` is the DTW distance to the nearest clustered segment; ``start_frame`` /
    ``end_frame`` and ``start`` / ``end`` (seconds) are the segment's; ``decided_frame`` is
    the stream frame at which it was emitted (frames are ``_frame``, seconds plain: a
    detection's ``decided_at`` is seconds); ``rest`` marks a segment inside a rest;
    ``end_kind`` is the segment's (the flags of its closing breakpoint).
    """

    part: str
    symbol: int
    start_frame: int
    end_frame: int
    start: float
    end: float
    distance: float
    rest: bool
    decided_frame: int
    end_kind: int = 0
    id: str = field(default="", compare=False)

    def to_json(self, names: dict[int, str] | None = None) -> dict[str, Any]:
        """``{"type": "segment", "part", "symbol", "start", "end"}``."""
        return {
            "type": "segment",
            "part": self.part,
            "symbol": names[self.symbol] if names else f"{self.part}:{self.symbol}",
            "start": round(self.start, 6),
            "end": round(self.end, 6),
        } | _id(self.id)


@dataclass(frozen=True)
class Detection:
    """A recognized motion ``label`` from ``start`` to ``end`` seconds on ``part``.

    ``part`` is ``"body"`` for fused whole-body events; ``score`` is the normalised CDP
    cost (0 = exact match, lower is better); ``decided_at`` the stream time (seconds) at
    which it was confirmed; frames give the same span in frames. ``repetitions``: for a
    motion taught as a run of repetitions (walk, wave), how many times its example matched
    back to back in this one event (its repetitions, where each example is one).
    """

    label: str
    part: str
    start: float
    end: float
    score: float
    decided_at: float
    start_frame: int = -1
    end_frame: int = -1
    id: str = field(default="", compare=False)
    repetitions: int = 1

    def to_json(self) -> dict[str, Any]:
        """``{"type": "motion", "label", "start", "end", "score", "part", "decided_at"}``,
        and ``"repetitions"`` where a run joined more than one."""
        out = {
            "type": "motion",
            "label": self.label,
            "start": round(self.start, 6),
            "end": round(self.end, 6),
            "score": round(self.score, 6),
            "part": self.part,
            "decided_at": round(self.decided_at, 6),
        } | _id(self.id)
        if self.repetitions != 1:
            out["repetitions"] = self.repetitions
        return out


@dataclass(frozen=True)
class Candidate:
    """An early, provisional event: a motion ``label`` that began at ``start`` seconds is
    under way (``progress`` of its reference matched so far, ``score`` as a Detection's).

    It is followed by exactly one :class:`Detection` of its label (the motion ended) or
    one :class:`Cancel` (it did not happen), like a touch gesture recognizer's
    possible / began -> ended | cancelled (docs/RECOGNITION.md).
    """

    label: str
    start: float
    score: float
    progress: float
    decided_at: float
    part: str = "body"
    id: str = field(default="", compare=False)

    def to_json(self) -> dict[str, Any]:
        """``{"type": "candidate", "label", "start", "score", "progress", "decided_at"}``."""
        return {
            "type": "candidate",
            "label": self.label,
            "start": round(self.start, 6),
            "score": round(self.score, 6),
            "progress": round(self.progress, 6),
            "decided_at": round(self.decided_at, 6),
        } | _id(self.id)


@dataclass(frozen=True)
class Cancel:
    """The :class:`Candidate` of ``label`` that began at ``start`` did not happen."""

    label: str
    start: float
    decided_at: float
    part: str = "body"
    id: str = field(default="", compare=False)

    def to_json(self) -> dict[str, Any]:
        """``{"type": "cancel", "label", "start", "decided_at"}``."""
        return {
            "type": "cancel",
            "label": self.label,
            "start": round(self.start, 6),
            "decided_at": round(self.decided_at, 6),
        } | _id(self.id)


def _id(event_id: str) -> dict[str, str]:
    """The ``"id"`` key of an event that has one (given by the live pipeline)."""
    return {"id": event_id} if event_id else {}


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of marker positions as a live source delivers it.

    ``positions`` is ``(n_markers, 3)`` metres in the order of the markers the source was
    built with, NaN for a marker that was missing; ``time`` is seconds on the sender's
    clock; ``frame`` the sender's frame number if it sent one (else -1); ``session`` names
    the performer / stream (MQTT topic level, OSC session prefix; ``"default"`` otherwise);
    ``received`` is the local ``time.perf_counter()`` at receipt, for latency figures.

    A frame with a non-empty ``end_of_take`` carries no positions (``(0, 3)``): it says
    that the sender ended the session's take (why), so its recognizer is flushed now and
    the next frame starts a new stream (:meth:`Frame.take_end`).

    A frame with a non-empty ``handover`` carries no positions either: a worker of a
    fleet takes the session over (``takeover``: a new recognizer, whose motions that end
    by ``time``, already reported by the worker before, are not sent again) or hands it
    to another (``release``: its recognizer is dropped unflushed; :mod:`streamrec.live.fleet`).
    """

    session: str
    time: float
    positions: np.ndarray
    frame: int = -1
    received: float = 0.0
    end_of_take: str = ""
    handover: str = ""
    #: on a takeover marker: per label, the end of the last motion the fleet reported
    reported: tuple[tuple[str, float], ...] = ()

    @property
    def is_marker(self) -> bool:
        """Whether this says something of the session instead of carrying a frame."""
        return bool(self.end_of_take or self.handover)

    @classmethod
    def takeover(
        cls, session: str, reported_until: float, reported: Mapping[str, float] | None = None
    ) -> Frame:
        """The marker before a taken-over session's replayed frames: its motions ending
        by ``reported_until`` seconds were reported already (``-inf``: none were); per
        label, ``reported`` gives the end of the last one."""
        ends = tuple(sorted((reported or {}).items()))
        return cls(session, reported_until, np.zeros((0, 3)), handover="takeover", reported=ends)

    @classmethod
    def release(cls, session: str) -> Frame:
        """The marker of a session another worker takes over: drop it, unflushed."""
        return cls(session, math.nan, np.zeros((0, 3)), handover="release")

    @classmethod
    def take_end(cls, session: str, why: str, received: float = 0.0) -> Frame:
        """The marker that ends ``session``'s take (``why``: what the sender said)."""
        return cls(session, math.nan, np.zeros((0, 3)), -1, received, why or "take ended")
