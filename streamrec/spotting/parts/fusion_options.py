"""Checking the options of :class:`~streamrec.spotting.parts.fusion.Fusion`.

The rules the options stand for are in the :mod:`streamrec.spotting.parts.fusion` module
docstring; :data:`BODY` is the part of the events the fusion emits, so never an input part.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from streamrec.errors import ConfigError

#: ``part`` of the events :class:`Fusion` emits.
BODY = "body"


def check_fusion_options(
    parts: tuple[str, ...],
    *,
    min_parts: int | float,
    window_s: float,
    weights: dict[str, float] | None,
    min_overlap: float,
    late_s: float,
    min_parts_by_label: dict[str, int],
    active_parts: Mapping[str, tuple[str, ...]],
    intrusion_weight: float,
) -> tuple[int, dict[str, float]]:
    """Raise :class:`~streamrec.errors.ConfigError` unless these are valid options of a
    :class:`~streamrec.spotting.parts.fusion.Fusion` (as it holds them); returns
    ``min_parts`` as a number of parts and every part's vote weight."""
    if not parts:
        raise ConfigError("fusion needs at least one body part")
    if len(set(parts)) != len(parts):
        dupes = sorted({p for p in parts if parts.count(p) > 1})
        raise ConfigError(f"fusion parts must be distinct; repeated: {dupes}")
    if BODY in parts:
        raise ConfigError(f"{BODY!r} is the part of fused events, not an input part")
    required = _required_parts(min_parts, len(parts))
    for label, act in active_parts.items():
        unknown = sorted(set(act) - set(parts))
        if unknown or not act:
            raise ConfigError(
                f"fusion active_parts[{label!r}] must be a non-empty subset of the parts, "
                f"got {list(act)}"
            )
    if not _is_number(intrusion_weight) or not intrusion_weight >= 0:
        raise ConfigError(f"fusion intrusion_weight must be >= 0, got {intrusion_weight!r}")
    n_parts = len(parts)
    for label, need in min_parts_by_label.items():
        if isinstance(need, bool) or not isinstance(need, int) or not 1 <= need <= n_parts:
            raise ConfigError(
                f"fusion min_parts_by_label[{label!r}] must be an int between 1 and "
                f"{len(parts)}, got {need!r}"
            )
    for name, value in (("window_s", window_s), ("late_s", late_s)):
        if not _is_number(value) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"fusion {name} must be a finite number >= 0, got {value!r}")
    if not _is_number(min_overlap) or not 0 < min_overlap <= 1:
        raise ConfigError(f"fusion min_overlap must be in (0, 1], got {min_overlap!r}")
    vote_w = {p: 1.0 for p in parts}
    if weights is not None:
        unknown = sorted(set(weights) - set(parts))
        if unknown:
            raise ConfigError(
                f"fusion weights name parts {unknown} that are not among {list(parts)}"
            )
        for p, w in weights.items():
            if not _is_number(w) or not math.isfinite(w) or w <= 0:
                raise ConfigError(
                    f"fusion weight of part {p!r} must be a finite number > 0, got {w!r}"
                )
            vote_w[p] = float(w)
    return required, vote_w


def _required_parts(min_parts: int | float, n: int) -> int:
    if isinstance(min_parts, bool) or not _is_number(min_parts):
        raise ConfigError(f"fusion min_parts must be an int or a fraction, got {min_parts!r}")
    if isinstance(min_parts, int):
        if not 1 <= min_parts <= n:
            raise ConfigError(
                f"fusion min_parts must be between 1 and the {n} parts, got {min_parts}"
            )
        return min_parts
    if not (math.isfinite(min_parts) and 0 < min_parts <= 1):
        raise ConfigError(
            f"fusion min_parts as a fraction of the parts must be in (0, 1], got {min_parts}"
        )
    return max(1, math.ceil(min_parts * n - 1e-9))


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
