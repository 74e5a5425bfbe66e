"""What the stages emit: frozen dataclasses, one per kind of event."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .kernels import breakpoints as _bp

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
    ``decided_at`` is the stream frame at which it was confirmed.
    """

    part: str
    frame: int
    time: float
    kind: int
    decided_at: int

    @property
    def kinds(self) -> tuple[str, ...]:
        return kind_names(self.kind)


@dataclass(frozen=True, eq=False)
class Segment:
    """The trajectory of one body part between two consecutive breakpoints.

    ``positions`` is ``(end_frame - start_frame + 1, 3)`` metres, short gaps filled;
    ``times`` the frame times; ``rest`` is true for a segment inside a rest.
    """

    part: str
    start_frame: int
    end_frame: int
    start: float
    end: float
    positions: np.ndarray
    times: np.ndarray
    rest: bool
    decided_at: int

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
