"""Training of the pose method: every labelled span as a sequence of pose vectors.

The references are the pose vectors (:mod:`streamrec.pose`) of the steps inside each
labelled span, in the body frame of the model. Thresholds and span offsets are
calibrated exactly as the body method's (:func:`streamrec.train_body.body_references`):
from the scores each reference gets on the other performances of its own motion (other
recordings first), on the other motions and on unlabelled time, so a capture stage's few
examples in one take calibrate themselves without anybody else's data.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .body_spotter import BodyReference, PoseCdp
from .features import BodyFrame, BodyFrameOptions
from .pose import PoseOptions, pose_sequence
from .recording import Label, Recording
from .train_body import body_references

#: Defaults of the model's ``pose`` section: the grid (:class:`~streamrec.pose.PoseOptions`),
#: the decisions (as the body spotter's), and ``parts`` (``None``: every marker).
POSE_DEFAULTS: dict[str, Any] = {
    "step_s": 0.1,
    "velocity_weight": 0.5,
    "velocity_steps": 2,
    "horizon_s": 0.3,
    "overlap": 0.3,
    "hold": True,
    "cover": True,
    "snap_s": 0.0,
    "rank": "score",
    "unexplained_factor": 2.5,
    "still_speed": 0.5,
    "min_moving": 0.7,
    "parts": None,
}


def pose_options(section: Mapping[str, Any]) -> PoseOptions:
    """The grid options of a model's ``pose`` section."""
    return PoseOptions(
        step_s=float(section["step_s"]),
        velocity_weight=float(section["velocity_weight"]),
        velocity_steps=int(section["velocity_steps"]),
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


def part_speeds(poses: np.ndarray, n_parts: int, velocity_weight: float) -> np.ndarray:
    """Per step, the speed of the fastest part (m/s) from pose vectors ``(K, 6 * n_parts)``."""
    if velocity_weight <= 0 or len(poses) == 0:
        return np.full(len(poses), np.inf)
    v = poses[:, 3 * n_parts :].reshape(len(poses), n_parts, 3) / velocity_weight
    return np.linalg.norm(v, axis=2).max(axis=1)


def _trim(lab: Label, moving: np.ndarray, origin: float, step_s: float) -> Label:
    """``lab`` without the still steps at its ends (the rest a labelled span often holds,
    which would match any other rest); kept whole where that leaves under 3 steps."""
    a = max(0, int(np.ceil((lab.start - origin) / step_s - 1e-9)))
    b = min(len(moving) - 1, int(np.floor((lab.end - origin) / step_s + 1e-9)))
    idx = a + np.flatnonzero(moving[a : b + 1])
    if idx.size == 0 or idx[-1] - idx[0] < 2:
        return lab
    return Label(lab.label, origin + idx[0] * step_s, origin + idx[-1] * step_s)


def pose_references(
    takes: Sequence[tuple[Recording, Sequence[Label]]],
    parts: Sequence[str],
    body_frame: BodyFrameOptions,
    fps: float,
    options: PoseOptions,
    calibration: Mapping[str, Any],
    progress: Callable[[str, int, int], None] | None = None,
) -> tuple[list[BodyReference], int, tuple[float, float]]:
    """Calibrated pose references of every labelled span, how many spans were left out,
    and the median span offsets ``(start, end)`` in seconds."""
    poses = []
    trimmed = []
    for n, (rec, labels) in enumerate(takes):
        if progress:
            progress("pose states", n, len(takes))
        x = recording_poses(rec, parts, body_frame, fps, options)
        poses.append(x)
        speed = part_speeds(x, len(parts), options.velocity_weight)
        moving = speed >= float(calibration.get("still_speed", 0.0))
        origin = float(rec.times[0])
        trimmed.append([_trim(lab, moving, origin, options.step_s) for lab in labels])
    return body_references(
        poses,
        [float(rec.times[0]) for rec, _ in takes],
        trimmed,
        [rec.name for rec, _ in takes],
        PoseCdp,
        {**calibration, "step_s": options.step_s, "drop": False, "other_inside": True},
        progress,
        stage="calibrate pose",
        offset_labels=[list(labels) for _, labels in takes],
    )
