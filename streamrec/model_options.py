"""The model's method sections, typed: what training chose and learned, what the
recognizer reads. One set of defaults: these dataclasses' (training starts from them,
the recognizer has no fallbacks of its own).

- :class:`PoseMethodOptions`: the pose method (grid, decision rules, calibration,
  and what training learned: ``parts``, ``center``, the span offsets, ``unexplained``);
- :class:`BodyMethodOptions`: the body method, and ``method``, the model's default;
- :class:`SpotterOptions`: the paper's per-part spotters;
- :class:`FusionOptions`: their fusion (with what training learned per label).

:func:`section` reads one from a model file's JSON (names the unknown key or the value
that does not fit its type); :meth:`to_dict` writes it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from streamrec.errors import ConfigError
from streamrec.stages.pose import PoseOptions

__all__ = [
    "BODY_DEFAULTS",
    "FINE_GRID",
    "POSE_CALIBRATION",
    "POSE_DEFAULTS",
    "POSE_LEARNED",
    "V2_MISSING",
    "V3_MISSING",
    "BodyMethodOptions",
    "FusionOptions",
    "PoseMethodOptions",
    "SpotterOptions",
    "check_body_options",
    "check_pose_options",
    "pose_options",
    "rate_grid",
    "section",
]

T = TypeVar("T")


class _Section:
    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)  # type: ignore[call-overload]
        for k, v in out.items():  # JSON: tuples as lists
            if isinstance(v, tuple):
                out[k] = list(v)
        return out


@dataclass(frozen=True)
class DecisionOptions(_Section):
    """What the pose and body methods share: the grid their decisions are made on
    (``step_s``), how the body spotter decides on it (a match is decided ``horizon_s``
    after its end; matches overlapping more than ``overlap`` compete; ``hold``: a better
    match under way holds it; ``cover``: a longer one that explains it better replaces
    it), the window its boundaries snap to segment ends (``snap_s``) and the span
    offsets training learns (the median differences of matched spans to the labels)."""

    step_s: float = 0.1
    horizon_s: float = 0.3
    overlap: float = 0.3
    hold: bool = True
    cover: bool = True
    snap_s: float = 0.0
    # learned in training
    start_offset_s: float = 0.0
    end_offset_s: float = 0.0

    def spotter_options(self) -> dict[str, Any]:
        """The :class:`~streamrec.spotting.body.spotter.BodySpotter` keywords it sets."""
        step = self.step_s
        return {
            "step_s": step,
            "horizon": max(0, round(self.horizon_s / step)),
            "overlap": self.overlap,
            "start_offset_s": self.start_offset_s,
            "end_offset_s": self.end_offset_s,
            "hold": self.hold,
            "cover": self.cover,
        }


def check_decision_options(options: Mapping[str, Any], what: str) -> None:
    """A clear :class:`ConfigError` for a bad :class:`DecisionOptions` key of the ``what``
    section (``pose`` or ``body``)."""
    _switches(options, what, ("hold", "cover"))
    _number(options, what, "step_s", 0, above=True)
    _number(options, what, "overlap", 0, 1)
    for key in ("horizon_s", "snap_s"):
        _number(options, what, key, 0)


#: the decision keys (:class:`DecisionOptions`) that training learns
DECISIONS_LEARNED = ("start_offset_s", "end_offset_s")


@dataclass(frozen=True)
class PoseMethodOptions(DecisionOptions):
    """The pose method (docs/RECOGNITION.md): its :class:`DecisionOptions` and its own.
    ``parts=None`` before training chose them."""

    velocity_weight: float = 0.5
    velocity_steps: int = 2
    velocity_scale: float = 0.0
    rank: str = "score"
    unexplained_factor: float = 2.5
    #: try other factors too, keep the one that spots the training takes best
    #: (:mod:`streamrec.training.decisions`)
    fit_unexplained: bool = True
    still_speed: float = 0.5
    min_moving: float = 0.8
    moving_share: float = 1.0
    hold_margin: float = 1.0
    hold_progress: float = 0.5
    variance: float = 0.9
    position: float = 0.5
    alone_position: float = 1.0
    other_inside: bool = True
    idle: bool = False
    max_components: int = 32
    anchor_gap_s: float = 0.1
    anchor_factor: float = 1.5
    min_excursion: float = 0.5
    reject: bool = True
    parts: tuple[str, ...] | None = None
    metric: bool = True
    metric_shrink: float = 0.8
    #: sources at this rate (Hz) or faster train on :data:`FINE_GRID`
    #: where the grid options are left at their defaults
    fine_rate_hz: float = 60.0
    #: ``segments``: the segment decoder (:mod:`streamrec.spotting.body.decoder`);
    #: ``spotter``: CDP's best sub-span matches and whole activities (the body spotter)
    decoder: str = "segments"
    #: the segment decoder's costs, in units of the references' median threshold: a moving
    #: step no reference explains (``filler``), a still one (``rest_filler``), a segment
    #: (``segment_cost``), a reference state held or skipped one step more
    filler: float = 3.0
    rest_filler: float = 0.05
    segment_cost: float = 5.0
    hold_cost: float = 0.2
    skip_cost: float = 0.2
    #: a segment lasts 1 / stretch to stretch times its reference
    stretch: float = 2.0
    #: each reference's distances count (median threshold / its threshold) ** this: 0,
    #: every reference alike; 1, each on the scale of its own threshold
    threshold_weight: float = 0.0
    #: a segment is confirmed once it stood first in the best hypothesis this long (its
    #: ends within ``tolerance_s``), and ended this long ago (0.3 s, not 0.2: the MSR
    #: clips chained with no pause are decided sooner, p90 1.27 -> 1.15 s, every F1 kept;
    #: the fine grid keeps its 0.1 s, :data:`FINE_GRID`)
    confirm_s: float = 0.3
    tolerance_s: float = 0.3
    #: try other filler and segment costs too, keep those that decode the training takes
    #: best (:mod:`streamrec.training.decisions`)
    fit_filler: bool = True
    #: in that fit, what an event counts where a take is decoded as an untaught motion
    #: (the references of its labels left out): 0, nothing; 1, a false event
    untaught_weight: float = 0.0
    #: a motion with at most ``variants_up_to`` examples also gets references of each
    #: example played ``tempo_variant`` times as fast and as slow, and its powers up to
    #: ``tempo_steps`` (1.25 and 1.5625 by default; 1 or 0: none), which stand in for the
    #: tempi of the people not seen (docs/RECOGNITION.md)
    tempo_variant: float = 1.25
    tempo_steps: int = 2
    variants_up_to: int = 5
    # learned in training
    center: bool = False
    unexplained: float = 1.0
    #: the median offsets of the decoder's segments against the labels (seconds)
    segment_start_offset_s: float = 0.0
    segment_end_offset_s: float = 0.0
    #: labels whose pieces back to back are one event (a run of repetitions)
    runs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_pose_options({k: getattr(self, k) for k in POSE_DEFAULTS})
        _finite(self, "start_offset_s", "end_offset_s", "segment_start_offset_s",
                "segment_end_offset_s")  # fmt: skip
        _positive(self, "unexplained")


@dataclass(frozen=True)
class BodyMethodOptions(DecisionOptions):
    """The body method (:mod:`streamrec.training.body`): its :class:`DecisionOptions` (a
    later decision and a wider snap than the pose method's) and its own."""

    horizon_s: float = 0.7
    snap_s: float = 0.4
    scale: float = 0.1
    window: int = 3
    idle_chunk: int = 30
    own_quantile: float = 0.5
    other_quantile: float = 0.05
    position: float = 0.5

    def __post_init__(self) -> None:
        check_body_options(
            {k: getattr(self, k) for k in self.to_dict() if not k.endswith("offset_s")}
        )
        _finite(self, "start_offset_s", "end_offset_s")


@dataclass(frozen=True)
class SpotterOptions(_Section):
    """The paper's per-part spotters (:class:`~streamrec.spotting.parts.spotter.Spotter`)."""

    mode: str = "spotting"
    horizon: int = 2
    timeout_s: float = 0.6
    skip_still: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("spotting", "sequential"):
            raise ConfigError(f"spotter mode must be spotting or sequential, got {self.mode!r}")
        if self.horizon < 0:
            raise ConfigError(f"spotter horizon must be >= 0 symbols, got {self.horizon!r}")
        _positive(self, "timeout_s")


@dataclass(frozen=True)
class FusionOptions(_Section):
    """The fusion of per-part detections (:class:`~streamrec.spotting.parts.fusion.Fusion`;
    ``part_fraction`` and ``active_share`` are training's, the per-label tables learned)."""

    min_parts: int | float = 1
    window_s: float = 1.5
    part_fraction: float = 0.5
    active_share: float = 0.5
    weights: dict[str, float] | None = None
    min_overlap: float = 0.5
    late_s: float = 10.0
    intrusion_weight: float = 1.0
    min_parts_by_label: dict[str, int] = field(default_factory=dict)
    active_parts: dict[str, list[str]] = field(default_factory=dict)

    def fusion_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :class:`~streamrec.spotting.parts.fusion.Fusion`."""
        out = self.to_dict()
        del out["part_fraction"], out["active_share"]
        return out


@dataclass(frozen=True)
class ThresholdOptions(_Section):
    """Training's calibration of the paper's per-part thresholds
    (:func:`~streamrec.training.parts.calibrated_patterns`; not saved in the model): a
    reference's threshold lies at ``position`` between the ``own_quantile`` of its scores
    on its own motion and the ``other_quantile`` of its scores on everything else; one
    whose others' quantile is under ``min_other`` is left out."""

    own_quantile: float = 0.5
    other_quantile: float = 0.05
    position: float = 0.0
    min_other: float = 0.1

    def __post_init__(self) -> None:
        for key in ("own_quantile", "other_quantile", "position"):
            _number(self.to_dict(), "threshold", key, 0, 1)
        _number(self.to_dict(), "threshold", "min_other", 0)


def settable(options: PoseMethodOptions | BodyMethodOptions) -> dict[str, Any]:
    """The options of a pose or body section one sets (:data:`POSE_DEFAULTS` /
    :data:`BODY_DEFAULTS` keys), as a dict training completes with what it learns."""
    keys = POSE_DEFAULTS if isinstance(options, PoseMethodOptions) else BODY_DEFAULTS
    return {k: getattr(options, k) for k in keys}


def _finite(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v)):
            raise ConfigError(f"{name} must be a finite number, got {v!r}")


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ConfigError(f"{name} must be a number > 0, got {v!r}")


def section(cls: type[T], data: Mapping[str, Any], what: str, **missing: Any) -> T:
    """``cls`` from a model file's ``what`` section: every key must be one of its fields
    (else :class:`ConfigError` naming it); ``missing`` gives the values of keys an older
    file may lack (else the field's default)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"model section {what!r} must be a JSON object, got {data!r}")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"model section {what!r} has unknown options {unknown}")
    values = {**{k: v for k, v in missing.items() if k in names}, **data}
    for k, v in values.items():
        if isinstance(v, list) and k in ("parts", "runs"):
            values[k] = tuple(v)
    return cls(**values)


#: What the recognizer of version-2 files assumed for a key missing from a section.
V2_MISSING: dict[str, dict[str, Any]] = {
    "pose": {"hold": False, "cover": False, "snap_s": 0.0, "rank": "ratio", "unexplained": 1.0,
             "min_moving": 0.0, "hold_progress": 0.0, "hold_margin": math.inf,
             "moving_share": 1.0, "anchor_gap_s": 0.0, "anchor_factor": 1.5,
             "min_excursion": 0.0, "still_speed": 0.0, "velocity_scale": 0.0, "center": False,
             "reject": False, "decoder": "spotter",
             "start_offset_s": 0.0, "end_offset_s": 0.0},
    "body": {"method": "body", "hold": False, "cover": False, "snap_s": 0.0,
             "start_offset_s": 0.0, "end_offset_s": 0.0},
    "spotter": {"mode": "spotting", "horizon": 2, "timeout_s": 0.6, "skip_still": False},
    "fusion": {"window_s": 0.5},  # (Fusion's own default)
}  # fmt: skip
#: What the recognizer of version-3 files written before a key existed assumed for it.
V3_MISSING: dict[str, dict[str, Any]] = {
    "pose": {"reject": False, "decoder": "spotter", "tolerance_s": 0.2}
}


# -- the sections' option checks, defaults and derived grids -----------------------------

#: What training learns into the ``pose`` section (not options one sets).
POSE_LEARNED = (*DECISIONS_LEARNED, "center", "unexplained", "segment_start_offset_s",
                "segment_end_offset_s", "runs")  # fmt: skip
#: Defaults of the pose options (those of :class:`~streamrec.model_options.PoseMethodOptions`,
#: the one set): the grid (:class:`~streamrec.stages.pose.PoseOptions`), the decisions (as
#: the body spotter's), the calibration, and ``parts`` (``None``: every marker).
POSE_DEFAULTS: dict[str, Any] = {
    f.name: f.default for f in dataclasses.fields(PoseMethodOptions) if f.name not in POSE_LEARNED
}


#: The grid where the source runs at ``fine_rate_hz`` or faster (optical systems: 3 and
#: more frames a step at 0.05 s, millimetre jitter), in place of the defaults, which suit
#: 15-30 Hz skeleton trackers (at 0.05 s a 15 Hz step would often hold no frame at all).
#: Half-length steps resolve short beats: a clap at the top of an arm raise is 2 steps
#: at 0.1 s. An activity there ends after 0.15 s still (3 steps; 0.2 s is 2 steps at
#: 0.1 s): its stillness test sees velocities over 0.1 s, not 0.2 s (synthetic splits
#: 0.899 -> 0.914). An option given at its default value counts as left: to keep the
#: 0.1 s grid for a fast source, give ``fine_rate_hz`` above its rate.
FINE_GRID: dict[str, float] = {"step_s": 0.05, "anchor_gap_s": 0.15, "tolerance_s": 0.1}


def rate_grid(pose: Mapping[str, Any], fps: float) -> tuple[dict[str, Any], str]:
    """``pose`` with the grid of a ``fps`` source (:data:`FINE_GRID` at ``fine_rate_hz``
    or above where ``step_s`` is left at its default, for each of its options left at
    its default) and a line saying which."""
    out = dict(pose)
    rate = float(pose["fine_rate_hz"])
    if fps < rate:
        why = f"a {fps:g} Hz source, under fine_rate_hz {rate:g}"
    elif pose["step_s"] != POSE_DEFAULTS["step_s"]:
        why = "step_s as given"
    else:
        out.update({k: v for k, v in FINE_GRID.items() if pose[k] == POSE_DEFAULTS[k]})
        why = f"the fine grid of a {fps:g} Hz source: fine_rate_hz {rate:g}"
    return out, (
        f"pose grid: {out['step_s']:g} s steps, activities end after {out['anchor_gap_s']:g} s "
        f"still ({why})"
    )


#: The pose options that calibrate thresholds (they override the body section's).
POSE_CALIBRATION = (
    "still_speed",
    "variance",
    "max_components",
    "position",
    "alone_position",
    "other_inside",
    "idle",
    "anchor_gap_s",
    "metric",
    "metric_shrink",
)


def check_pose_options(pose: Mapping[str, Any]) -> None:
    """A clear :class:`ConfigError` for a bad option of the pose section."""
    unknown = sorted(set(pose) - set(POSE_DEFAULTS))
    if unknown:
        raise ConfigError(f"unknown pose options {unknown}; known: {sorted(POSE_DEFAULTS)}")
    if pose["decoder"] not in ("segments", "spotter"):
        raise ConfigError(
            f"pose option decoder must be 'segments' or 'spotter', got {pose['decoder']!r}"
        )
    check_decision_options(pose, "pose")
    _switches(pose, "pose", ("other_inside", "idle", "metric", "reject", "fit_unexplained",
                             "fit_filler"))  # fmt: skip
    if pose["rank"] not in ("score", "ratio"):
        raise ConfigError(f"pose option rank must be 'score' or 'ratio', got {pose['rank']!r}")
    ranges = {"still_speed": (0, None),
              "min_moving": (0, 1), "moving_share": (0, 1), "hold_margin": (0, None),
              "hold_progress": (0, 1),
              "variance": (0, 1), "max_components": (1, None), "position": (0, 1),
              "alone_position": (0, 1), "anchor_gap_s": (0, None),
              "anchor_factor": (0, None), "min_excursion": (0, None),
              "metric_shrink": (0, 1), "fine_rate_hz": (0, None),
              "filler": (0, None), "rest_filler": (0, None), "segment_cost": (0, None),
              "hold_cost": (0, None), "skip_cost": (0, None), "stretch": (1, None),
              "confirm_s": (0, None), "tolerance_s": (0, None),
              "threshold_weight": (0, 2), "untaught_weight": (0, 10),
              "tempo_variant": (1, 3), "tempo_steps": (0, 4),
              "variants_up_to": (0, None)}  # fmt: skip
    for key, (lo, hi) in ranges.items():
        _number(pose, "pose", key, lo, hi)
    for key, default in POSE_DEFAULTS.items():  # (counts: the options whose default is one)
        v = pose[key]
        count = isinstance(default, int) and not isinstance(default, bool)
        if count and not (isinstance(v, int | float) and float(v).is_integer()):
            raise ConfigError(f"pose option {key} must be a whole number, got {v!r}")
    # (a cost: at zero, dropping any match would be free)
    _number(pose, "pose", "unexplained_factor", 0, above=True)
    pose_options(pose)  # the grid options check themselves


def pose_options(section: Mapping[str, Any] | PoseMethodOptions) -> PoseOptions:
    """The grid options of a model's ``pose`` section (or of pose options being trained)."""
    o = section.to_dict() if isinstance(section, PoseMethodOptions) else section
    return PoseOptions(
        step_s=float(o["step_s"]),
        velocity_weight=float(o["velocity_weight"]),
        velocity_steps=int(o["velocity_steps"]),
        center=bool(o.get("center", False)),
        velocity_scale=float(o.get("velocity_scale", 0.0)),
    )


#: Defaults of the model's ``body`` section.
BODY_DEFAULTS: dict[str, Any] = {
    f.name: f.default
    for f in dataclasses.fields(BodyMethodOptions)
    if f.name not in DECISIONS_LEARNED
}


def check_body_options(body: Mapping[str, Any]) -> None:
    """A clear :class:`ConfigError` for a bad option of the body spotter's section."""
    unknown = sorted(set(body) - set(BODY_DEFAULTS))
    if unknown:
        raise ConfigError(f"unknown body options {unknown}; known: {sorted(BODY_DEFAULTS)}")
    check_decision_options(body, "body")
    _number(body, "body", "scale", 0, above=True)


def _switches(options: Mapping[str, Any], what: str, keys: tuple[str, ...]) -> None:
    for key in keys:
        if not isinstance(options[key], bool | np.bool_):
            raise ConfigError(f"{what} option {key} must be true or false, got {options[key]!r}")


def _number(options: Mapping[str, Any], what: str, key: str, lo: float,
            hi: float | None = None, *, above: bool = False) -> None:  # fmt: skip
    """A :class:`ConfigError` unless ``options[key]`` is a finite number ``>= lo`` (``> lo``
    if ``above``) and ``<= hi`` where given."""
    v = options[key]
    ok = isinstance(v, int | float) and math.isfinite(v)
    ok = ok and (v > lo if above else v >= lo) and (hi is None or v <= hi)
    if not ok:
        within = f"> {lo}" if above else f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigError(f"{what} option {key} must be a number {within}, got {v!r}")
