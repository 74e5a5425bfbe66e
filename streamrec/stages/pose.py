"""Stage: body-frame positions in, *pose vectors* on a fixed time grid out.

The pose method's CDP (:class:`~streamrec.spotting.body.spotter.PoseCdp`) compares the performer's
pose itself, not the primitive-motion symbols of it: on real Kinect captures the symbols
of two people doing the same motion differ far more than their body-frame trajectories.

Step ``k`` (time ``tau_k = origin + k * step_s``, ``origin`` the stream's first frame
time) collects the frames with ``tau_k - step_s < time <= tau_k`` (step 0: the frames at
the origin). Its pose is, per part, the mean of the part's valid (not NaN) positions in
those frames, which also averages out sensor jitter faster than the step; a part with no
valid position keeps its last pose (zeros before its first). The vector is the poses of
every part, then their velocities over ``velocity_steps`` steps: ``D = 6 * n_parts``
values. With ``velocity_scale = 0`` a velocity ``v`` counts as ``velocity_weight * v``
(seconds: ``0.5`` compares a 1 m/s difference like a 0.5 m one). With ``velocity_scale =
s > 0`` it counts as ``velocity_weight * v / (|v| + s)`` per part: the *direction* a part
moves in, full length ``velocity_weight`` once it moves much faster than ``s`` m/s, and
fading to zero as it stops. That is the same for a slow and a fast performance of one
motion (tempo is DTW's job), where the plain velocity makes a slow jumping jack look like
an arm raise. A step is decided by the first frame after it (its time
exceeds ``tau_k``) or at :meth:`PoseStates.flush`, so feeding frames one by one gives
exactly what one block gives.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels.pose import close_step
from streamrec.limits import SMALL_BLOCK
from streamrec.stages.body_states import TIME_EPS


@dataclass(frozen=True)
class PoseOptions:
    """The pose grid: ``step_s`` seconds per step, velocities over ``velocity_steps``
    steps weighted by ``velocity_weight`` (seconds, or metres of direction where
    ``velocity_scale`` > 0: module docstring); ``center`` takes positions relative to
    the mean of the parts (where no root marker puts them in the body frame)."""

    step_s: float = 0.1
    velocity_weight: float = 0.5
    velocity_steps: int = 2
    #: m/s: 0 for plain velocities; > 0 for directions that fade out below about this speed
    velocity_scale: float = 0.0
    #: positions relative to the mean of the parts (for marker sets with no known root)
    center: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_s) and self.step_s > 0):
            raise ConfigError(f"pose step_s must be a number of seconds > 0, got {self.step_s!r}")
        if not (math.isfinite(self.velocity_weight) and self.velocity_weight >= 0):
            raise ConfigError(
                f"pose velocity_weight must be a number >= 0, got {self.velocity_weight!r}"
            )
        if not (math.isfinite(self.velocity_scale) and self.velocity_scale >= 0):
            raise ConfigError(
                f"pose velocity_scale must be a number of m/s >= 0, got {self.velocity_scale!r}"
            )
        if not (isinstance(self.velocity_steps, int) and self.velocity_steps >= 1):
            raise ConfigError(
                f"pose velocity_steps must be a whole number >= 1, got {self.velocity_steps!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PoseOptions:
        return cls(
            step_s=float(d["step_s"]),
            velocity_weight=float(d["velocity_weight"]),
            velocity_steps=int(d["velocity_steps"]),
            center=bool(d.get("center", False)),
            velocity_scale=float(d.get("velocity_scale", 0.0)),
        )


@dataclass(frozen=True)
class PoseStep:
    """One decided step: its index, its pose vector, and the block frame that decided it
    (``-1``: decided at flush)."""

    index: int
    pose: np.ndarray
    frame: int


class PoseStates:
    """Pose vectors of ``n_parts`` body-frame parts every ``options.step_s`` (module
    docstring). :meth:`update_block` takes ``(n, n_parts, 3)`` positions and their times."""

    def __init__(self, n_parts: int, options: PoseOptions | None = None) -> None:
        if n_parts < 1:
            raise ConfigError("pose states need at least one body part")
        self.n_parts = int(n_parts)
        self.options = options if options is not None else PoseOptions()
        self.reset()

    @property
    def dims(self) -> int:
        return 6 * self.n_parts

    @property
    def origin(self) -> float | None:
        """The first frame's time (``None`` before the first frame)."""
        return self._origin

    def reset(self) -> None:
        self._origin: float | None = None
        self._open = -1  # the step collecting frames (-1: none yet)
        self._frames = np.empty((8, self.n_parts, 3))  # the open step's frames so far
        self._n = 0
        self._last = np.zeros((self.n_parts, 3))
        # the last velocity_steps poses, a ring: (how many, the oldest's slot)
        self._history = np.zeros((self.options.velocity_steps, self.n_parts, 3))
        self._ring = np.zeros(2, dtype=np.int64)
        self._last_time = -math.inf

    def update_block(
        self, positions: np.ndarray, times: np.ndarray, *, checked: bool = False
    ) -> list[PoseStep]:
        """Frames in; the steps they decide, in order. ``checked=True``: the caller checked
        them (the recognizer's entry): ``(n, n_parts, 3)`` positions at times that do not
        decrease from the last ones."""
        if checked:
            return self._update(positions, times)
        n = times.shape[0]
        if positions.shape != (n, self.n_parts, 3):
            raise InputError(
                f"pose input has shape {positions.shape}, expected ({n}, {self.n_parts}, 3)"
            )
        if n == 0:
            return []
        if n <= SMALL_BLOCK:  # (live frames, a few at a time: Python floats, no array work)
            xs = times.tolist()
            falls = xs[0] < self._last_time or any(b < a for a, b in pairwise(xs))
        else:
            falls = bool(times[0] < self._last_time or np.any(np.diff(times) < 0))
        if falls:
            raise InputError("pose input times must not decrease")
        return self._update(positions, times)

    def _update(self, positions: np.ndarray, times: np.ndarray) -> list[PoseStep]:
        n = times.shape[0]
        if n == 0:
            return []
        if self._origin is None:
            self._origin = float(times[0])
        if n <= SMALL_BLOCK:  # (the same steps, no array work)
            steps: list[PoseStep] = []
            for i in range(n):
                steps += self._update_one(positions[i : i + 1], float(times[i]), i)
            return steps
        self._last_time = float(times[-1])
        step = self.options.step_s
        bins = np.ceil((times - self._origin) / step - TIME_EPS).astype(np.int64)
        np.maximum(bins, 0, out=bins)
        firsts = np.flatnonzero(np.diff(bins, prepend=bins[0] - 1)).tolist()
        out: list[PoseStep] = []
        for g, first in enumerate(firsts):
            k = int(bins[first])
            if k != self._open:
                if self._open >= 0:
                    self._close(out, first, k)
                self._open = k
            last = firsts[g + 1] if g + 1 < len(firsts) else n
            self._keep(positions[first:last])
        return out

    def _update_one(self, positions: np.ndarray, time: float, index: int = 0) -> list[PoseStep]:
        """:meth:`update_block` of one checked frame (the same float operations, in Python), the
        block's frame ``index``."""
        self._last_time = time
        assert self._origin is not None
        k = max(0, math.ceil((time - self._origin) / self.options.step_s - TIME_EPS))
        out: list[PoseStep] = []
        if k != self._open:
            if self._open >= 0:
                self._close(out, index, k)
            self._open = k
        self._keep(positions)
        return out

    def _keep(self, frames: np.ndarray) -> None:
        """The open step's next frames."""
        n, m = self._n, frames.shape[0]
        if n + m > self._frames.shape[0]:
            grown = np.empty((2 * (n + m), self.n_parts, 3))
            grown[:n] = self._frames[:n]
            self._frames = grown
        self._frames[n : n + m] = frames
        self._n = n + m

    def flush(self) -> list[PoseStep]:
        """End of stream: the open step is decided. A second flush returns nothing."""
        out: list[PoseStep] = []
        if self._open >= 0:
            self._close(out, -1, self._open + 1)
            self._open = -1
        return out

    def _close(self, out: list[PoseStep], frame: int, upto: int) -> None:
        """Decide the open step and the empty steps before ``upto`` (held poses), in one
        kernel each (:func:`~streamrec.kernels.pose.close_step`): the same sums however
        the frames were split into blocks."""
        o = self.options
        n = self._n
        self._n = 0
        for k in range(self._open, upto):
            vector = np.empty(self.dims)
            close_step(self._frames, n, self._last, self._history, self._ring, o.center,
                       o.step_s, o.velocity_weight, o.velocity_scale, vector)  # fmt: skip
            out.append(PoseStep(k, vector, frame))
            n = 0  # (the steps after the first held no frame)


def part_speeds(poses: np.ndarray, n_parts: int, options: PoseOptions) -> np.ndarray:
    """Per step, the speed of the fastest part (m/s) from pose vectors ``(K, 6 * n_parts)``
    (the velocities undone: ``|u| = w |v| / (|v| + s)`` gives ``|v| = s |u| / (w - |u|)``)."""
    w, s = options.velocity_weight, options.velocity_scale
    if w <= 0 or len(poses) == 0:
        return np.full(len(poses), np.inf)
    v = poses[:, 3 * n_parts :].reshape(len(poses), n_parts, 3)
    u = np.sqrt((v * v).sum(axis=2)).max(axis=1)  # (np.linalg.norm's own sums)
    if s <= 0:
        return u / w
    with np.errstate(divide="ignore"):
        return s * u / np.maximum(w - u, 0.0)


def pose_sequence(
    positions: np.ndarray, times: np.ndarray, options: PoseOptions | None = None
) -> np.ndarray:
    """All pose vectors ``(K, 6 * n_parts)`` of a recording's body-frame positions."""
    states = PoseStates(positions.shape[1], options)
    steps = states.update_block(positions, times) + states.flush()
    if not steps:
        return np.zeros((0, states.dims))
    return np.stack([s.pose for s in steps])


def projection_scale(basis: np.ndarray) -> float:
    """``sqrt(d / D)`` of a ``(D, d)`` basis (:func:`project`)."""
    return float(np.sqrt(basis.shape[1] / basis.shape[0]))
