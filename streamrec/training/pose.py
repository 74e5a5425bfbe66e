"""Training of the pose method: every labelled span as a sequence of pose vectors.

The references are the pose vectors (:mod:`streamrec.stages.pose`) of the steps inside each
labelled span, in the body frame of the model. Thresholds and span offsets are
calibrated exactly as the body method's (:func:`streamrec.training.body.body_references`):
from the scores each reference gets on the other performances of its own motion (other
recordings first), on the other motions and on unlabelled time, so a capture stage's few
examples in one take calibrate themselves without anybody else's data.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from streamrec.errors import ConfigError
from streamrec.model_options import PoseMethodOptions
from streamrec.recording import Label, Recording
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.spotter import BodyReference
from streamrec.stages.body_frame import BodyFrame, BodyFrameOptions
from streamrec.stages.pose import PoseOptions, part_speeds, pose_sequence
from streamrec.training.body import body_references, label_steps, parse_option
from streamrec.training.metric import MotionMetric, motion_metric

#: What training learns into the ``pose`` section (not options one sets).
POSE_LEARNED = ("center", "start_offset_s", "end_offset_s", "unexplained",
                "segment_start_offset_s", "segment_end_offset_s", "runs")  # fmt: skip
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
    for key in ("hold", "cover", "other_inside", "idle", "metric", "reject", "fit_unexplained",
                "fit_filler"):  # fmt: skip
        if not isinstance(pose[key], bool | np.bool_):
            raise ConfigError(f"pose option {key} must be true or false, got {pose[key]!r}")
    if pose["rank"] not in ("score", "ratio"):
        raise ConfigError(f"pose option rank must be 'score' or 'ratio', got {pose['rank']!r}")
    ranges = {"horizon_s": (0, None), "overlap": (0, 1), "snap_s": (0, None),
              "still_speed": (0, None),
              "min_moving": (0, 1), "moving_share": (0, 1), "hold_margin": (0, None),
              "hold_progress": (0, 1),
              "variance": (0, 1), "max_components": (1, None), "position": (0, 1),
              "alone_position": (0, 1), "anchor_gap_s": (0, None),
              "anchor_factor": (0, None), "min_excursion": (0, None),
              "metric_shrink": (0, 1), "fine_rate_hz": (0, None),
              "filler": (0, None), "rest_filler": (0, None), "segment_cost": (0, None),
              "hold_cost": (0, None), "skip_cost": (0, None), "stretch": (1, None),
              "confirm_s": (0, None), "tolerance_s": (0, None),
              "threshold_weight": (0, 2), "untaught_weight": (0, 10)}  # fmt: skip
    for key, (lo, hi) in ranges.items():
        v = pose[key]
        if not (
            isinstance(v, int | float) and math.isfinite(v) and v >= lo and (hi is None or v <= hi)
        ):
            within = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise ConfigError(f"pose option {key} must be a number {within}, got {v!r}")
    factor = pose["unexplained_factor"]  # (a cost: at zero, dropping any match would be free)
    if not (isinstance(factor, int | float) and math.isfinite(factor) and factor > 0):
        raise ConfigError(f"pose option unexplained_factor must be a number > 0, got {factor!r}")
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


def recording_poses(
    recording: Recording,
    parts: Sequence[str],
    body_frame: BodyFrameOptions,
    fps: float,
    options: PoseOptions,
) -> np.ndarray:
    """Pose vectors of one recording, steps from its first frame."""
    bf = BodyFrame(recording.markers, parts, fps, body_frame)
    feats = bf.update_block(recording.positions, recording.times)
    return pose_sequence(feats, recording.times, options)


def _trim(lab: Label, moving: np.ndarray, origin: float, step_s: float) -> Label:
    """``lab`` without the still steps at its ends (the rest a labelled span often holds,
    which would match any other rest); kept whole where that leaves under 3 steps."""
    a, b = label_steps(lab, origin, step_s, len(moving))
    idx = a + np.flatnonzero(moving[a : b + 1])
    if idx.size == 0 or idx[-1] - idx[0] < 2:
        return lab
    return Label(lab.label, origin + idx[0] * step_s, origin + idx[-1] * step_s)


def fit_projection(
    poses: Sequence[np.ndarray], variance: float, max_components: int
) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of the training poses: ``(mean (D,), basis (D, d))`` with the fewest
    ``d <= max_components`` axes that keep ``variance`` of the variance. Comparing poses
    on them is cheaper, and drops the directions sensor noise lives in."""
    x = np.concatenate([p for p in poses if len(p)])
    mean = x.mean(axis=0)
    _, sv, vt = np.linalg.svd(x - mean, full_matrices=False)
    kept = np.cumsum(sv**2) / max(float(np.sum(sv**2)), 1e-300)
    d = min(int(np.searchsorted(kept, variance - 1e-12) + 1), max_components, vt.shape[0])
    return mean, np.ascontiguousarray(vt[:d].T)


def project(poses: np.ndarray, mean: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Poses ``(K, D)`` or ``(D,)`` on the axes: ``(x - mean) @ basis``, scaled by
    ``sqrt(d / D)`` so RMS differences keep about the scale of the unprojected ones."""
    return np.ascontiguousarray((poses - mean) @ basis * projection_scale(basis))


def projection_scale(basis: np.ndarray) -> float:
    """``sqrt(d / D)`` of a ``(D, d)`` basis (:func:`project`)."""
    return float(np.sqrt(basis.shape[1] / basis.shape[0]))


class PoseTraining(NamedTuple):
    """What :func:`pose_references` learned."""

    references: list[BodyReference]
    #: labelled spans left out
    dropped: int
    #: the median span offsets ``(start, end)``, seconds
    offsets: tuple[float, float]
    #: ``(mean, basis)`` the references' poses are on
    projection: tuple[np.ndarray, np.ndarray]
    #: ``None`` where the options ask for none
    metric: MotionMetric | None
    #: per recording: its steps' poses on the references' axes, and whether the body moves
    poses: list[np.ndarray]
    moving: list[np.ndarray]
    #: per reference: the recording (index) it comes from
    take_of: list[int]


def pose_references(
    takes: Sequence[tuple[Recording, Sequence[Label]]],
    parts: Sequence[str],
    body_frame: BodyFrameOptions,
    fps: float,
    options: PoseOptions,
    calibration: Mapping[str, Any],
    progress: Callable[[str, int, int], None] | None = None,
) -> PoseTraining:
    """Calibrated pose references of every labelled span (:class:`PoseTraining`). The
    projection is :func:`fit_projection` of every training step (with the ``variance``
    and ``max_components`` of ``calibration``), then, with ``calibration["metric"]``,
    the learned :func:`~streamrec.training.metric.motion_metric`."""
    poses = []
    trimmed = []
    moving_steps = []
    for n, (rec, labels) in enumerate(takes):
        if progress:
            progress("pose states", n, len(takes))
        x = recording_poses(rec, parts, body_frame, fps, options)
        poses.append(x)
        speed = part_speeds(x, len(parts), options)
        moving = speed >= float(calibration.get("still_speed", 0.0))
        moving_steps.append(moving)
        origin = float(rec.times[0])
        trimmed.append([_trim(lab, moving, origin, options.step_s) for lab in labels])
    projection = fit_projection(
        poses, float(calibration["variance"]), int(calibration["max_components"])
    )
    poses = [project(x, *projection) for x in poses]
    origins = [float(rec.times[0]) for rec, _ in takes]
    metric = None
    if calibration.get("metric", False):
        metric = motion_metric(
            poses, origins, trimmed, options.step_s, float(calibration["metric_shrink"]), progress
        )
    if metric is not None and metric.transform is not None:  # (folded into the projection's axes)
        projection = (projection[0], np.ascontiguousarray(projection[1] @ metric.transform))
        poses = [np.ascontiguousarray(x @ metric.transform) for x in poses]
    refs, dropped, offsets, take_of = body_references(
        poses,
        origins,
        trimmed,
        [rec.name for rec, _ in takes],
        PoseCdp,
        {
            **calibration,
            "step_s": options.step_s,
            "drop": False,
            "anchor_gap": round(float(calibration.get("anchor_gap_s", 0.0)) / options.step_s),
        },
        progress,
        stage="calibrate pose",
        offset_labels=[list(labels) for _, labels in takes],
        moving=moving_steps,
    )
    return PoseTraining(refs, dropped, offsets, projection, metric, poses, moving_steps, take_of)


def motion_summary(
    takes: Sequence[tuple[Recording, Sequence[Label]]], references: Sequence[BodyReference]
) -> list[str]:
    """One line per motion: its examples, its references and what few examples mean."""
    examples: dict[str, int] = {}
    takes_of: dict[str, set[int]] = {}
    for n, (_, labels) in enumerate(takes):
        for lab in labels:
            examples[lab.label] = examples.get(lab.label, 0) + 1
            takes_of.setdefault(lab.label, set()).add(n)
    lines = []
    for label in sorted(examples):
        mine = [r.threshold for r in references if r.label == label]
        line = f"  {label:<20} {examples[label]:>3} examples in {len(takes_of[label])} takes"
        if mine:
            line += f", {len(mine)} references, thresholds {min(mine):.3f}-{max(mine):.3f}"
        else:
            line += ", no reference: it will not be recognized"
        if examples[label] == 1:
            line += " (one example: its threshold comes from the other motions alone)"
        elif len(takes_of[label]) == 1 and len(takes) > 1:
            line += " (one take: own scores from the same performer, thresholds may be tight)"
        elif examples[label] < 3:
            line += " (fewer than 3 examples: 3-5 make thresholds that carry to other people)"
        lines.append(line)
    if references:
        whole = sum(r.whole for r in references)
        lines.append(
            f"  {whole} of {len(references)} examples had rest before and after them: where a "
            f"performer rests between motions, each movement is matched whole"
            + ("" if whole else " (none here: spotting by sub-spans alone)")
        )
    return lines


def parse_pose_option(pair: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as an option of the pose section
    (:func:`~streamrec.training.body.parse_option`)."""
    return parse_option(pair, POSE_DEFAULTS, "pose")
