"""The in-memory recording: marker positions over time, and the labels that go with it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from streamrec.errors import RecordingError
from streamrec.marker_names import MarkerIndex

#: Units a recording may have been read from, and their factor to metres.
UNIT_SCALE: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def unit_scale(units: str) -> float:
    """Factor that converts ``units`` to metres; raises :class:`RecordingError` if unknown."""
    try:
        return UNIT_SCALE[units]
    except KeyError:
        known = ", ".join(UNIT_SCALE)
        raise RecordingError(f"unknown units {units!r}: expected one of {known}") from None


@dataclass(frozen=True, eq=False)
class Recording:
    """Marker positions of one take.

    ``positions`` is ``(T, P, 3)`` float64 in **metres**, NaN where a marker was missing;
    ``times`` is ``(T,)`` seconds, strictly increasing but not necessarily uniform (trackers
    skip frames); ``markers`` names the ``P`` markers; ``fps`` is the nominal frame rate;
    ``units`` records the units of the source file (positions are already converted).
    """

    positions: np.ndarray
    times: np.ndarray
    markers: tuple[str, ...]
    fps: float
    units: str = "m"
    name: str = ""
    #: How ``units`` were settled where they were detected, not given (else empty).
    units_note: str = field(default="", compare=False)
    _index: MarkerIndex = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        where = f"recording {self.name!r}" if self.name else "recording"
        pos = np.asarray(self.positions, dtype=np.float64)
        times = np.asarray(self.times, dtype=np.float64)
        markers = tuple(str(m) for m in self.markers)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise RecordingError(
                f"{where}: positions must be (frames, markers, 3), got {pos.shape}"
            )
        if times.shape != (pos.shape[0],):
            raise RecordingError(
                f"{where}: {pos.shape[0]} frames of positions but times has shape {times.shape}"
            )
        if len(markers) != pos.shape[1]:
            raise RecordingError(
                f"{where}: {pos.shape[1]} markers in positions but {len(markers)} names"
            )
        if len(set(markers)) != len(markers):
            dupes = sorted({m for m in markers if markers.count(m) > 1})
            raise RecordingError(f"{where}: duplicate marker names {dupes}")
        if not np.all(np.isfinite(times)):
            raise RecordingError(f"{where}: frame times contain NaN or infinity")
        if times.size > 1 and np.any(np.diff(times) <= 0):
            bad = int(np.argmax(np.diff(times) <= 0)) + 1
            raise RecordingError(
                f"{where}: frame times must increase; frame {bad} has time {times[bad]:.6f} s "
                f"after {times[bad - 1]:.6f} s"
            )
        if np.any(np.isinf(pos)):
            raise RecordingError(f"{where}: positions contain infinity")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise RecordingError(f"{where}: frame rate must be positive, got {self.fps}")
        unit_scale(self.units)
        pos.setflags(write=False)
        times.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "_index", MarkerIndex(markers))

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_markers(self) -> int:
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    def marker_index(self, name: str) -> int:
        """Column of marker ``name`` (or of the one marker with its name under another
        subject prefix, :mod:`~streamrec.marker_names`); the error lists the markers there
        are."""
        i = self._index.get(name)
        if i is None:
            raise RecordingError(
                f"recording {self.name!r} has no marker {self._index.why_missing([name])}; it "
                f"has {list(self.markers)}"
            )
        return i

    def missing(self, names: Sequence[str]) -> list[str]:
        """Those of the markers ``names`` the recording does not have."""
        return self._index.missing(names)

    def why_missing(self, names: Sequence[str]) -> str:
        """The markers of ``names`` it lacks, for an error message."""
        return self._index.why_missing(names)

    def select(self, names: Sequence[str]) -> Recording:
        """A recording with only the markers ``names``, in that order and by those names
        (a marker found under another subject prefix takes the name asked for)."""
        cols = [self.marker_index(n) for n in names]
        return Recording(
            self.positions[:, cols, :], self.times, tuple(names), self.fps, self.units, self.name
        )

    def frames(self, start: int, stop: int) -> Recording:
        """Frames ``start:stop`` as a recording of their own (times kept)."""
        return Recording(
            self.positions[start:stop],
            self.times[start:stop],
            self.markers,
            self.fps,
            self.units,
            self.name,
        )

    def frame_at(self, t: float) -> int:
        """Index of the first frame at or after time ``t`` (clamped to the recording)."""
        i = int(np.searchsorted(self.times, t, side="left"))
        return min(i, max(self.n_frames - 1, 0))


@dataclass(frozen=True)
class Label:
    """One labelled motion: ``label`` performed from ``start`` to ``end`` (seconds)."""

    label: str
    start: float
    end: float

    def __post_init__(self) -> None:
        if not self.label:
            raise RecordingError("label with an empty name")
        if not (np.isfinite(self.start) and np.isfinite(self.end)) or self.end < self.start:
            raise RecordingError(
                f"label {self.label!r}: end {self.end} must not precede start {self.start}"
            )
