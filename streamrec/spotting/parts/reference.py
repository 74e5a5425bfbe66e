"""Reference motions of the per-part spotter, their thresholds and the spotter's options.

A :class:`Reference` is a motion's symbol string with its acceptance threshold;
:func:`calibrate_threshold` puts that threshold between the scores the reference should
and should not accept; :func:`check_spotter_options` checks the options of
:class:`~streamrec.spotting.parts.spotter.Spotter` (ALGORITHM.md §4-5).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from streamrec.errors import ConfigError

MODES = ("spotting", "sequential")


@dataclass(frozen=True)
class Reference:
    """A reference motion: ``label``, its symbol string, and its acceptance threshold.

    ``threshold`` is the largest normalised CDP score ``A_r`` (0 = exact match, 1 = every
    symbol wrong) at which the reference is detected; see :func:`calibrate_threshold`.
    """

    label: str
    symbols: tuple[int, ...]
    threshold: float

    def __post_init__(self) -> None:
        if not isinstance(self.label, str) or not self.label:
            raise ConfigError(f"reference label must be a non-empty string, got {self.label!r}")
        where = f"reference {self.label!r}"
        try:
            symbols = tuple(self.symbols)
        except TypeError:
            raise ConfigError(
                f"{where}: symbols must be a sequence of ints, got {self.symbols!r}"
            ) from None
        if not symbols:
            raise ConfigError(f"{where}: symbols must hold at least 1 symbol, got none")
        bad = [s for s in symbols if isinstance(s, bool | np.bool_) or not is_int(s)]
        if bad:
            raise ConfigError(f"{where}: symbols must be ints, got {bad[0]!r}")
        thr = self.threshold
        if not is_real(thr) or not 0.0 <= float(thr) <= 1.0:
            raise ConfigError(
                f"{where}: threshold must be a score in [0, 1] (0 = exact match, 1 = every "
                f"symbol wrong), got {self.threshold!r}"
            )
        object.__setattr__(self, "symbols", tuple(int(s) for s in symbols))
        object.__setattr__(self, "threshold", float(thr))


def calibrate_threshold(
    own_scores: Iterable[float],
    other_scores: Iterable[float] = (),
    *,
    position: float = 0.5,
    floor: float = 0.05,
    ceiling: float = 0.5,
    own_quantile: float = 1.0,
    other_quantile: float = 0.0,
) -> float:
    """A reference's threshold, put between the scores it should and should not accept.

    Scores are normalised CDP scores ``A_r``: 0 is an exact match, 1 means every symbol
    was wrong (``inf``, no match at all, counts as 1). ``own_scores`` are the best scores
    the reference gets on training spans labelled with its own motion: how well it matches
    performances of itself (small is good). ``other_scores`` are its best scores on spans
    of other labels and on unlabelled stretches: what it must not fire on (large is good).

    ``lo`` is the ``own_quantile`` of the own scores (default 1.0: the worst, so every own
    span is accepted) and ``hi`` the ``other_quantile`` of the others (default 0.0: the
    best, so none is accepted; ``ceiling`` if there are none). The threshold lies at
    ``position`` of the way from ``lo`` to ``hi`` (default: half way); if the two groups
    overlap (``hi < lo``) it still lies between them and some errors cannot be avoided.
    The result is finally kept within ``[floor, ceiling]``: the floor lets near-exact
    matches pass even after perfect training (one wrong symbol in a 10-symbol reference
    scores about 0.03-0.05), the ceiling stops a reference from accepting matches with
    about half of the symbols wrong.
    """
    own = _scores("own_scores", own_scores)
    other = _scores("other_scores", other_scores)
    if own.size == 0:
        raise ConfigError("own_scores must hold at least one score, got none")
    for name, value in (("floor", floor), ("ceiling", ceiling), ("position", position)):
        if not is_real(value) or not 0.0 <= value <= 1.0:
            raise ConfigError(f"{name} must be a number in [0, 1], got {value!r}")
    for name, value in (("own_quantile", own_quantile), ("other_quantile", other_quantile)):
        if not is_real(value) or not 0.0 <= value <= 1.0:
            raise ConfigError(f"{name} must be a quantile in [0, 1], got {value!r}")
    if floor > ceiling:
        raise ConfigError(f"floor ({floor}) must not exceed ceiling ({ceiling})")
    lo = float(np.quantile(own, own_quantile))
    hi = float(np.quantile(other, other_quantile)) if other.size else float(ceiling)
    theta = lo + position * (hi - lo)
    return float(min(max(theta, floor), ceiling))


def check_spotter_options(
    part: str,
    references: Sequence[Reference],
    mode: str,
    horizon: int,
    timeout_frames: int,
    min_len: int,
    fps: float | None,
) -> None:
    """Raise :class:`~streamrec.errors.ConfigError` unless these are valid options of a
    :class:`~streamrec.spotting.parts.spotter.Spotter` (``references`` already a tuple)."""
    if not isinstance(part, str) or not part:
        raise ConfigError(f"spotter option part must be a non-empty string, got {part!r}")
    if not references:
        raise ConfigError("spotter option references must hold at least 1 Reference, got 0")
    for k, ref in enumerate(references):
        if not isinstance(ref, Reference):
            raise ConfigError(
                f"spotter option references[{k}] must be a Reference, got {type(ref).__name__}"
            )
    if mode not in MODES:
        raise ConfigError(f"spotter option mode must be one of {MODES}, got {mode!r}")
    for name, value in (
        ("horizon", horizon),
        ("timeout_frames", timeout_frames),
        ("min_len", min_len),
    ):
        if isinstance(value, bool) or not is_int(value) or value < 1:
            raise ConfigError(f"spotter option {name} must be an int >= 1, got {value!r}")
    if fps is not None and not (is_real(fps) and math.isfinite(fps) and fps > 0):
        raise ConfigError(f"spotter option fps must be a number > 0 or None, got {fps!r}")


def is_int(value: object) -> bool:
    return isinstance(value, int | np.integer)


def is_real(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _scores(name: str, values: Iterable[float]) -> np.ndarray:
    try:
        arr = np.asarray(list(values), dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be numbers, got {values!r}") from None
    if arr.ndim != 1 or np.any(np.isnan(arr)) or np.any(arr < 0):
        raise ConfigError(f"{name} must be scores >= 0 (inf allowed), got {arr.tolist()!r}")
    return np.minimum(arr, 1.0)
