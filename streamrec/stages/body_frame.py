"""Body-part trajectories in the performer's own frame: position, heading and size invariance.

The paper blames most of its errors on performers of different size; positions relative
to a root marker, turned to the performer's heading and scaled by a measured body size,
make one model fit people it has never seen. Everything is causal (streaming equals
batch). With every marker option unset the parts keep their world coordinates, which is
the paper's setting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels import bodyframe as kbf

AXES = ("x", "y", "z")

#: Marker names of known skeletons: (root, left, right, size_a, size_b, up axis).
PRESETS: dict[str, tuple[str, str, str, str, str, str]] = {
    "streamrec-synth": ("pelvis", "l_hip", "r_hip", "pelvis", "neck", "z"),
    "kinect-v1": ("HipCenter", "HipLeft", "HipRight", "HipCenter", "ShoulderCenter", "y"),
}


@dataclass(frozen=True)
class BodyFrameOptions:
    """Which markers define the body frame. ``None`` switches a feature off.

    ``root``: origin marker; ``left`` / ``right``: their line gives the heading (smoothed
    causally with time constant ``heading_tau_s``); ``size``: two markers whose mean
    distance over the first ``size_s`` seconds measures the performer, and coordinates are
    scaled so that distance becomes ``nominal_size_m`` (thresholds stay in metres of an
    average body); ``up``: the world's vertical axis.
    """

    root: str | None = None
    left: str | None = None
    right: str | None = None
    size: tuple[str, str] | None = None
    up: str = "z"
    nominal_size_m: float = 0.5
    heading_tau_s: float = 0.5
    size_s: float = 2.0

    def __post_init__(self) -> None:
        if self.up not in AXES:
            raise ConfigError(f"body frame up axis must be one of x, y, z, got {self.up!r}")
        if (self.left is None) != (self.right is None):
            raise ConfigError("body frame needs both left and right markers for the heading")
        if self.size is not None and len(self.size) != 2:
            raise ConfigError(f"body frame size needs two markers, got {self.size!r}")
        for name in ("nominal_size_m", "size_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"body frame {name} must be > 0, got {getattr(self, name)!r}")
        if not self.heading_tau_s >= 0:
            raise ConfigError(f"body frame heading_tau_s must be >= 0, got {self.heading_tau_s}")

    @classmethod
    def detect(cls, markers: Sequence[str]) -> BodyFrameOptions:
        """The preset whose markers are all present, else world coordinates."""
        have = set(markers)
        for root, left, right, a, b, up in PRESETS.values():
            if {root, left, right, a, b} <= have:
                return cls(root=root, left=left, right=right, size=(a, b), up=up)
        return cls()

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["size"] = list(self.size) if self.size else None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BodyFrameOptions:
        d = dict(d)
        d["size"] = tuple(d["size"]) if d.get("size") else None
        return cls(**d)


class BodyFrame:
    """Stage: frames of all ``markers`` in, body-frame positions of ``parts`` out."""

    def __init__(
        self,
        markers: Sequence[str],
        parts: Sequence[str],
        fps: float,
        options: BodyFrameOptions | None = None,
    ) -> None:
        self.markers = tuple(markers)
        self.parts = tuple(parts)
        self.fps = float(fps)
        self.options = options if options is not None else BodyFrameOptions()
        index = {m: i for i, m in enumerate(self.markers)}

        def col(name: str | None) -> int:
            if name is None:
                return -1
            if name not in index:
                raise ConfigError(
                    f"body frame marker {name!r} is not among the markers {list(self.markers)}"
                )
            return index[name]

        o = self.options
        size = o.size or (None, None)
        self._cols = np.array(
            [col(o.root), col(o.left), col(o.right), col(size[0]), col(size[1])], np.int64
        )
        self._parts = np.array([col(p) for p in self.parts], np.int64)
        self._up = AXES.index(o.up)
        self._size_frames = max(1, round(o.size_s * self.fps))
        self.reset()

    def reset(self) -> None:
        self._state = kbf.new_state()

    def update_block(
        self, positions: np.ndarray, times: np.ndarray, *, checked: bool = False
    ) -> np.ndarray:
        """``(n, n_markers, 3)`` world positions at ``times`` -> ``(n, n_parts, 3)``.
        ``checked=True``: the caller checked them (the recognizer's entry): float64
        positions and ``(n,)`` times."""
        if checked:
            return self._update(positions, times)
        if positions.ndim != 3 or positions.shape[1:] != (len(self.markers), 3):
            raise InputError(
                f"frames have shape {positions.shape}, expected (n, {len(self.markers)}, 3)"
            )
        if times.shape != (positions.shape[0],):  # the kernel reads one time per frame
            raise InputError(f"{positions.shape[0]} frames but times has shape {times.shape}")
        return self._update(positions, times)

    def flush(self) -> np.ndarray:
        """End of stream: nothing is pending (each frame's output is decided at once)."""
        return np.empty((0, len(self.parts), 3), np.float64)

    def _update(self, positions: np.ndarray, times: np.ndarray) -> np.ndarray:
        out = np.empty((positions.shape[0], len(self.parts), 3), np.float64)
        kbf.body_frame(
            positions,
            times,
            self._cols,
            self._parts,
            self._up,
            self.options.nominal_size_m,
            self.options.heading_tau_s,
            self._size_frames,
            self._state,
            out,
        )
        return out
