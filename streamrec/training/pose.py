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
import re
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from streamrec.recording import Label, Recording
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.spotter import BodyReference
from streamrec.stages.body_frame import BodyFrame, BodyFrameOptions
from streamrec.stages.pose import PoseOptions, part_speeds, pose_sequence, projection_scale
from streamrec.training.body import body_references, label_steps
from streamrec.training.metric import MotionMetric, motion_metric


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


#: How a tempo variant's ``source`` ends: its example's, then ``@SPEEDx``.
_VARIANT = re.compile(r"@[0-9.]+x$")


def is_tempo_variant(reference: BodyReference) -> bool:
    """Whether ``reference`` is one of :func:`tempo_variants`' copies, not an example."""
    return bool(_VARIANT.search(reference.source))


def tempo_variants(
    references: Sequence[BodyReference], tempo: float, up_to: int, steps: int = 1
) -> list[BodyReference]:
    """``references`` and, for each label with at most ``up_to`` of them, each reference
    played ``tempo``, ``tempo**2``, ... ``tempo**steps`` times as fast and as slow (its
    states interpolated linearly along the steps; its threshold, label and the rest
    kept). ``tempo`` 1, ``up_to`` 0 or ``steps`` 0: none."""
    refs = list(references)
    if tempo == 1.0 or up_to <= 0 or steps <= 0:
        return refs
    count = Counter(r.label for r in references)
    speeds = [s for k in range(1, steps + 1) for s in (tempo**-k, tempo**k)]
    for r in references:
        if count[r.label] > up_to:
            continue
        n = len(r.states)
        for speed in speeds:
            at = np.linspace(0.0, n - 1.0, max(2, round(n / speed)))
            states = np.stack(
                [np.interp(at, np.arange(n), r.states[:, j]) for j in range(r.states.shape[1])],
                axis=1,
            )
            pause = r.pause if r.pause < 0 else round(r.pause / speed)
            refs.append(dataclasses.replace(
                r, states=np.ascontiguousarray(states), source=f"{r.source}@{speed:g}x",
                pause=pause,
            ))  # fmt: skip
    return refs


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
    variants = Counter(r.label for r in references if is_tempo_variant(r))
    references = [r for r in references if not is_tempo_variant(r)]
    lines = []
    for label in sorted(examples):
        mine = [r.threshold for r in references if r.label == label]
        line = f"  {label:<20} {examples[label]:>3} examples in {len(takes_of[label])} takes"
        if mine:
            line += f", {len(mine)} references, thresholds {min(mine):.3f}-{max(mine):.3f}"
            if variants[label]:
                line += f" (and {variants[label]} tempo variants)"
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
