"""Skeletons: which markers of a capture system make streamrec's body points.

A skeleton (a TOML file; presets in ``streamrec/skeletons/``) names, for each of
streamrec's canonical points (:data:`CANONICAL`, the synthetic performers' set), the
capture system's markers whose mean is that point, and the world's up axis::

    name = "vicon-plug-in-gait"
    description = "Vicon Plug-in Gait full body"
    up = "z"            # x, y, z, or -x, -y, -z for a sensor whose axis points down
    units = "mm"        # what its recordings are usually in (the default for CSV files)
    [points]
    pelvis = ["LASI", "RASI", "LPSI", "RPSI", "SACR"]
    l_wrist = ["LWRA", "LWRB"]
    ...

A point is the mean of those of its markers the recording has (per frame, of those not
missing), so a marker set with only part of a preset's markers still matches where the
points it needs are there (:data:`REQUIRED`: the body frame's and the default parts').
Names match without case and without a ``Subject:`` prefix (Vicon Nexus, Motive).
:meth:`Skeleton.bind` gives the :class:`SkeletonMap` from one recording's markers to the
points; the model keeps it, and the recognizer applies it to every frame.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.errors import ConfigError
from streamrec.marker_names import marker_key

__all__ = [
    "CANONICAL",
    "REQUIRED",
    "Skeleton",
    "SkeletonMap",
    "detect_skeleton",
    "load_skeleton",
    "preset_names",
]

#: streamrec's body points: the synthetic performers' markers.
CANONICAL: tuple[str, ...] = (
    "head_top", "head", "neck", "chest", "spine", "pelvis",
    "l_shoulder", "l_elbow", "l_wrist", "l_hand", "r_shoulder", "r_elbow", "r_wrist", "r_hand",
    "l_hip", "l_knee", "l_ankle", "l_heel", "l_toe", "r_hip", "r_knee", "r_ankle", "r_heel",
    "r_toe",
)  # fmt: skip
#: Points a recording must give: the body frame's (root, heading, size) and the parts.
REQUIRED: tuple[str, ...] = (
    "pelvis", "neck", "l_hip", "r_hip", "l_wrist", "r_wrist", "l_elbow", "r_elbow",
    "l_knee", "r_knee", "l_ankle", "r_ankle",
)  # fmt: skip
_UP = ("x", "y", "z", "-x", "-y", "-z")


@dataclass(frozen=True)
class Skeleton:
    """A marker set: ``points`` maps canonical points to the markers averaged into each."""

    name: str
    points: dict[str, tuple[str, ...]]
    up: str = "z"
    units: str | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.up not in _UP:
            raise ConfigError(f"skeleton {self.name!r}: up must be one of {_UP}, got {self.up!r}")
        unknown = sorted(set(self.points) - set(CANONICAL))
        if unknown:
            raise ConfigError(
                f"skeleton {self.name!r}: unknown points {unknown}; the points are {CANONICAL}"
            )
        for point, names in self.points.items():
            if not names or not all(isinstance(n, str) and n for n in names):
                raise ConfigError(f"skeleton {self.name!r}: point {point!r} names no marker")

    @classmethod
    def from_toml(cls, text: str, origin: str) -> Skeleton:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"skeleton {origin}: not valid TOML: {exc}") from None
        points = doc.get("points")
        if not isinstance(points, dict) or not points:
            raise ConfigError(f"skeleton {origin}: no [points] table")
        fixed: dict[str, tuple[str, ...]] = {}
        for point, names in points.items():
            names = [names] if isinstance(names, str) else names
            if not isinstance(names, list):
                raise ConfigError(f"skeleton {origin}: point {point!r} must list marker names")
            fixed[point] = tuple(names)
        units = doc.get("units")
        if units is not None and units not in ("m", "cm", "mm"):
            raise ConfigError(f"skeleton {origin}: units must be m, cm or mm, got {units!r}")
        return cls(
            str(doc.get("name") or Path(origin).stem),
            fixed,
            str(doc.get("up", "z")),
            units,
            str(doc.get("description", "")),
        )

    def missing(self, markers: tuple[str, ...] | list[str]) -> list[str]:
        """Required points none of whose markers are among ``markers``."""
        have = {marker_key(m) for m in markers}
        points = self.points
        return [p for p in REQUIRED if not any(marker_key(n) in have for n in points.get(p, ()))]

    def bind(self, markers: tuple[str, ...] | list[str]) -> SkeletonMap:
        """The map from frames of ``markers`` to the points this skeleton gives for them."""
        gone = self.missing(markers)
        if gone:
            raise ConfigError(
                f"skeleton {self.name!r}: the markers give no {', '.join(gone)} (each needs one "
                f"of: {'; '.join(f'{p}: ' + ', '.join(self.points.get(p, ())) for p in gone)})"
            )
        by_key: dict[str, str] = {}
        wanted = {marker_key(n) for names in self.points.values() for n in names}
        for m in markers:
            k = marker_key(m)
            if k in wanted and k in by_key:
                raise ConfigError(
                    f"skeleton {self.name!r}: markers {by_key[k]!r} and {m!r} are the same "
                    "point (two subjects in one recording?); select one subject's markers"
                )
            by_key[k] = m
        sources: dict[str, tuple[str, ...]] = {}
        for point in CANONICAL:
            keys = (marker_key(n) for n in self.points.get(point, ()))
            found = tuple(by_key[k] for k in keys if k in by_key)
            if found:
                sources[point] = tuple(dict.fromkeys(found))
        used = {m for names in sources.values() for m in names}
        return SkeletonMap(self.name, self.up, sources, tuple(m for m in markers if m in used))


class SkeletonMap:
    """Frames of ``inputs`` (the markers used, in the recording's order) -> frames of
    ``outputs`` (canonical points), each the NaN-aware mean of its sources; a sensor
    whose up axis points down (``-y``) is turned 180 degrees about another axis."""

    def __init__(
        self,
        name: str,
        up: str,
        sources: dict[str, tuple[str, ...]],
        inputs: tuple[str, ...] | None = None,
    ) -> None:
        if up not in _UP:
            raise ConfigError(f"skeleton map {name!r}: up must be one of {_UP}, got {up!r}")
        self.name = name
        self.up = up
        self.sources = {p: tuple(s) for p, s in sources.items() if p in CANONICAL and s}
        self.outputs = tuple(p for p in CANONICAL if p in self.sources)
        used = tuple(dict.fromkeys(m for p in self.outputs for m in self.sources[p]))
        self.inputs = used if inputs is None else tuple(inputs)
        if set(self.inputs) != set(used) or len(set(self.inputs)) != len(self.inputs):
            raise ConfigError(f"skeleton map {name!r}: its inputs are not the markers it uses")
        col = {m: i for i, m in enumerate(self.inputs)}
        self._weights = np.zeros((len(self.outputs), len(self.inputs)))
        for o, p in enumerate(self.outputs):
            for m in self.sources[p]:
                self._weights[o, col[m]] = 1.0
        single = all(len(self.sources[p]) == 1 for p in self.outputs)
        self._index = np.array([col[self.sources[p][0]] for p in self.outputs]) if single else None
        self._flip = np.ones(3)
        if up.startswith("-"):
            axis = "xyz".index(up[1])
            self._flip[axis] = self._flip[(axis + 1) % 3] = -1.0
        self.identity = (
            single and self.inputs == self.outputs and not up.startswith("-")
        )  # fmt: skip

    @property
    def up_axis(self) -> str:
        """The up axis of the mapped frames."""
        return self.up.lstrip("-")

    def apply(self, positions: np.ndarray) -> np.ndarray:
        """``(..., len(inputs), 3)`` -> ``(..., len(outputs), 3)`` metres."""
        if self.identity:
            return positions
        if self._index is not None:
            out = positions[..., self._index, :]
        else:
            valid = np.isfinite(positions).all(axis=-1)
            x = np.where(valid[..., None], positions, 0.0)
            total = np.einsum("oi,...ic->...oc", self._weights, x)
            count = valid.astype(np.float64) @ self._weights.T
            with np.errstate(invalid="ignore", divide="ignore"):
                out = total / count[..., None]
        return out * self._flip if self.up.startswith("-") else np.ascontiguousarray(out)

    def to_dict(self) -> dict[str, Any]:
        sources = {p: list(s) for p, s in self.sources.items()}
        return {"name": self.name, "up": self.up, "sources": sources, "inputs": list(self.inputs)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SkeletonMap:
        sources = {p: tuple(s) for p, s in d["sources"].items()}
        return cls(str(d["name"]), str(d["up"]), sources, tuple(d["inputs"]))


@cache
def preset_names() -> tuple[str, ...]:
    """The names of the presets shipped in ``streamrec/skeletons/`` (package data: read
    once)."""
    folder = resources.files("streamrec") / "skeletons"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_skeleton(name_or_path: str | Path) -> Skeleton:
    """A preset by name (``vicon-plug-in-gait``) or a TOML file by path."""
    text = str(name_or_path)
    if text in preset_names():
        res = resources.files("streamrec") / "skeletons" / f"{text}.toml"
        return Skeleton.from_toml(res.read_text(encoding="utf-8"), text)
    path = Path(text)
    if path.suffix.lower() == ".toml" or path.exists():
        try:
            return Skeleton.from_toml(path.read_text(encoding="utf-8"), str(path))
        except OSError as exc:
            raise ConfigError(f"skeleton {path}: cannot read: {exc.strerror or exc}") from None
    raise ConfigError(
        f"unknown skeleton {text!r}: give a preset ({', '.join(preset_names())}) or a .toml file"
    )


def detect_skeleton(markers: tuple[str, ...] | list[str]) -> tuple[Skeleton | None, str]:
    """The preset that gives every required point from ``markers`` (the one that gives
    the most points), and a sentence saying which, or why none did."""
    best: tuple[int, Skeleton] | None = None
    closest: tuple[int, Skeleton, list[str]] | None = None
    for name in preset_names():
        sk = load_skeleton(name)
        gone = sk.missing(markers)
        if not gone:
            n = len(sk.bind(markers).outputs)
            if best is None or n > best[0]:
                best = (n, sk)
        elif closest is None or len(gone) < closest[0]:
            closest = (len(gone), sk, gone)
    if best is not None:
        sk = best[1]
        return sk, f"skeleton {sk.name} ({sk.description}): {best[0]} points from the markers"
    assert closest is not None
    return None, (
        f"no skeleton preset matches these markers (closest: {closest[1].name}, which lacks "
        f"{', '.join(closest[2])}); training on world coordinates. Give --skeleton FILE "
        "(docs/SKELETONS.md) to name the points"
    )
