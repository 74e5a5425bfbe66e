"""The frame gate: the one judge of a session's frames, for sources, the live pipeline and
the recognizer alike.

A frame is ``(n_markers, 3)`` metres (NaN: a missing marker; a coordinate beyond
:data:`~streamrec.limits.MAX_COORDINATE_M`, or infinite, is refused) at a finite time.
After the session's last frame it is the next frame of its take (its time later, by at
most ``max_gap``), the first of a new take (the clock jumped forward more than
``max_gap`` or back more than ``back_gap``: a restarted sender, a replay started again),
a duplicate (the same time again) or late (earlier, within ``back_gap``). Sources drop
duplicates and late frames, the pipeline skips and counts frames the recognizer cannot
take, the recognizer refuses them with an :class:`~streamrec.errors.InputError`; each
asks the gate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.limits import (
    BACK_GAP_S,
    FAR_WHY,
    MAX_GAP_S,
    SMALL_BLOCK,
    back_gap_for,
    far_markers,
)

__all__ = ["FrameGate", "Order"]


class Order(Enum):
    """Where a frame's time stands after the session's last frame."""

    NEXT = "next"
    NEW_TAKE = "new take"
    DUPLICATE = "duplicate"
    LATE = "late"


@dataclass(frozen=True)
class FrameGate:
    """The rule for one stream's frames (module docstring). ``n_markers`` None: frames of
    any marker count (a source that does not know the marker set)."""

    n_markers: int | None = None
    max_gap: float = MAX_GAP_S
    back_gap: float = BACK_GAP_S

    def __post_init__(self) -> None:
        for name in ("max_gap", "back_gap"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0) or math.isnan(v):
                raise ConfigError(f"{name} must be a positive number of seconds, got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def of_stream(
        cls, n_markers: int, fps: float, max_gap: float, back_gap: float | None = None
    ) -> FrameGate:
        """The gate of a ``fps`` stream of ``n_markers`` markers: ``back_gap`` where given,
        else ten frame intervals (:func:`~streamrec.limits.back_gap_for`)."""
        return cls(n_markers, max_gap, back_gap_for(fps) if back_gap is None else back_gap)

    def order(self, last: float | None, time: float) -> Order:
        """Where a frame at ``time`` stands after one at ``last`` (None: the first)."""
        if last is None:
            return Order.NEXT
        if time - last > self.max_gap or last - time > self.back_gap:
            return Order.NEW_TAKE
        if time > last:
            return Order.NEXT
        return Order.DUPLICATE if time == last else Order.LATE

    def fault(self, positions: object, time: float, last: float | None) -> str | None:
        """Why one frame cannot be taken after one at ``last``, or None: its shape, its
        time, its order (not its coordinates: :meth:`far`, once for a block)."""
        if self.n_markers is not None:
            shape = getattr(positions, "shape", None)
            if not isinstance(positions, np.ndarray) or shape != (self.n_markers, 3):
                shown = shape if shape is not None else type(positions).__name__
                return f"positions of shape {shown}, expected ({self.n_markers}, 3)"
        if not math.isfinite(time):
            return f"time {time!r} is not finite"
        order = self.order(last, time)
        if order is Order.DUPLICATE or order is Order.LATE:
            return f"time {time:.6f} s does not increase (last {last:.6f} s)"
        return None

    @staticmethod
    def far(block: np.ndarray) -> np.ndarray | None:
        """Of frames ``(n, markers, 3)``: ``(n,)``, whether each has a coordinate beyond
        the limit (or an infinite one), or None where none has (:data:`FAR_WHY`)."""
        far = far_markers(block)
        return None if far is None else far.any(axis=1)

    def check_block(self, positions: np.ndarray, times: np.ndarray, names: tuple[str, ...]) -> None:
        """A block of frames' shapes, coordinates and finite times (``names``: the
        markers, to say which is wrong), else :class:`InputError`. Their order is
        :meth:`takes`'."""
        n = self.n_markers
        if positions.ndim != 3 or positions.shape[2] != 3 or n not in (None, positions.shape[1]):
            want = "markers" if n is None else n
            raise InputError(f"frames have shape {positions.shape}, expected (n, {want}, 3)")
        if times.shape != (positions.shape[0],):
            raise InputError(f"{positions.shape[0]} frames but times has shape {times.shape}")
        if times.size == 0:
            return
        far = far_markers(positions)
        if far is not None:
            f, m = (int(i[0]) for i in np.nonzero(far))
            raise InputError(
                f"frame {f} of the block has {FAR_WHY} (marker {names[m]!r}: "
                f"{positions[f, m].tolist()}); a missing marker is NaN"
            )
        if times.size <= SMALL_BLOCK:
            for x in times.tolist():
                if not math.isfinite(x):
                    raise InputError(f"frame time {x!r} is not finite")
        elif not np.isfinite(times).all():
            i = int(np.flatnonzero(~np.isfinite(times))[0])
            raise InputError(f"frame time {times[i]!r} is not finite")

    def takes(self, last: float | None, times: np.ndarray) -> tuple[list[int], float | None]:
        """The indices of a block of frame times where a new take starts after a frame at
        ``last`` (None: the stream's first), and the block's last time; a time that does
        not increase within a take is an :class:`InputError`."""
        if times.size == 0:
            return [], last
        if times.size <= SMALL_BLOCK:  # live frames, a few at a time: on floats
            cuts = []
            for i, x in enumerate(times.tolist()):
                order = self.order(last, x)
                if order is Order.NEW_TAKE:
                    cuts.append(i)
                elif order is not Order.NEXT:
                    raise InputError(
                        f"frame time {x:.6f} s does not increase (previous {last:.6f} s)"
                    )
                last = x
            return cuts, last
        prev = np.empty_like(times)
        prev[0] = times[0] - 1.0 if last is None else last
        prev[1:] = times[:-1]
        jump = (times - prev > self.max_gap) | (prev - times > self.back_gap)
        if last is None:
            jump[0] = False  # the stream's first frame follows nothing
        back = ~jump & (times <= prev)
        if back.any():
            i = int(np.flatnonzero(back)[0])
            raise InputError(
                f"frame time {times[i]:.6f} s does not increase (previous {prev[i]:.6f} s)"
            )
        return [int(i) for i in np.flatnonzero(jump)], float(times[-1])
