"""Stage helper: the body's *activities*, for whole-span matching.

An activity is a run of moving steps (the fastest part at ``still_speed`` or more) in
which no more than ``gap`` still steps follow each other. It closes at the ``gap + 1``-th
still step in a row. Where performers rest between motions (a capture stage's takes, a
clip of a dataset), an activity is one motion, and matching it whole against every
reference (:func:`~streamrec.kernels.pose_cdp.anchored_dtw`) tells motions apart far
better than CDP's best sub-span per reference, which lets a short reference win on a
piece of a longer motion (MSR Action3D cross-subject: 81 % against 55 % of clips).
An activity longer than ``max_steps`` (repetitions with no rest between them) is left to
CDP alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from streamrec.errors import ConfigError


@dataclass(frozen=True)
class Activity:
    """A closed activity: its first and last moving step."""

    start: int
    end: int


class ActivityTracker:
    """Opens, grows and closes activities from one moving flag per step (module docstring).
    Only activities of ``min_steps`` to ``max_steps`` steps are returned."""

    def __init__(self, gap: int, max_steps: int, min_steps: int = 3) -> None:
        if gap < 0:
            raise ConfigError(f"activity gap must be >= 0 steps, got {gap}")
        if not 1 <= min_steps <= max_steps:
            raise ConfigError(
                f"activity lengths must satisfy 1 <= min ({min_steps}) <= max ({max_steps})"
            )
        self.gap = int(gap)
        self.max_steps = int(max_steps)
        self.min_steps = int(min_steps)
        self.reset()

    def reset(self) -> None:
        self.start: int | None = None  # first moving step of the open activity
        self.last = -1  # its last moving step so far
        self.long = False  # it outgrew max_steps

    def step(self, k: int, moving: bool) -> Activity | None:
        """Step ``k`` (one after another); the activity it closes, if one of the allowed
        length."""
        if moving:
            if self.start is None:
                self.start = k
            self.last = k
            if k - self.start + 1 > self.max_steps:
                self.long = True
            return None
        if self.start is None or k - self.last <= self.gap:
            return None
        return self.close()

    def close(self) -> Activity | None:
        """Close the open activity now (end of stream); it, if one of the allowed length."""
        if self.start is None:
            return None
        done = Activity(self.start, self.last)
        long = self.long
        self.reset()
        if long or done.end - done.start + 1 < self.min_steps:
            return None
        return done

    def waits_for(self, end: int) -> bool:
        """Whether a match ending at step ``end`` should wait for the open activity's
        whole-span match: the activity is open, not too long, and the match reaches it."""
        return self.start is not None and not self.long and end >= self.start
