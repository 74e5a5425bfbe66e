"""BVH (Biovision hierarchy) motion files: joint rotations, turned into joint positions.

A BVH file has a ``HIERARCHY`` of joints (``ROOT`` / ``JOINT`` with an ``OFFSET`` from
their parent and ``CHANNELS``; ``End Site`` leaves with an ``OFFSET`` only) and a
``MOTION`` section: ``Frames: N``, ``Frame Time: DT`` and one line of channel values per
frame, in the order the channels were declared. Rotations are in degrees and apply in the
order of their channels (``Zrotation Xrotation Yrotation`` means R = Rz @ Rx @ Ry); a
joint's frame is its parent's, moved by its offset, then rotated. Position channels give
the joint's place in its parent's frame whole, in place of the offset (as MotionBuilder
writes them on every joint, and Blender and bvhio read them); a joint's positions equal
bvhio's (``tests/test_bvh_trc.py``).

Each joint becomes a marker at the origin of its frame (``LeftLeg`` is the knee), named
as in the file; each end site a marker ``PARENT_end`` (the tip of the head, a toe). The
unit is what the file was written in, usually centimetres (``units``, default ``cm``);
positions come out in metres. Recordings made this way match the ``bvh`` skeleton preset
(CMU, Mixamo, Rokoko, MotionBuilder names; a ``mixamorig:`` prefix is ignored).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import require_file
from streamrec.recording import Recording, unit_scale
from streamrec.rotations import axis_rotations

_AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    first: int = 0  # index of its first channel in a frame line


def read_bvh(path: str | os.PathLike[str], *, units: str | None = None) -> Recording:
    """Joint positions (metres) of every frame of a BVH file; see the module docstring."""
    p = require_file(path)
    scale = unit_scale(units or "cm")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    head, sep, motion = text.partition("MOTION")
    if not head.lstrip().startswith("HIERARCHY") or not sep:
        raise RecordingError(f"{p}: not a BVH file (no HIERARCHY ... MOTION sections)")
    joints, ends = _hierarchy(p, head)
    n_channels = sum(len(j.channels) for j in joints)
    values, dt = _motion(p, motion, n_channels)
    positions = _forward(joints, ends, values) * scale
    names = tuple(j.name for j in joints) + tuple(f"{joints[i].name}_end" for i, _ in ends)
    if len(set(names)) != len(names):
        raise RecordingError(f"{p}: joint names repeat")
    times = np.arange(values.shape[0]) * dt
    return Recording(positions, times, names, 1.0 / dt, units or "cm", p.stem)


def _hierarchy(p: os.PathLike[str], head: str) -> tuple[list[_Joint], list[tuple[int, np.ndarray]]]:
    tokens = head.split()
    joints: list[_Joint] = []
    ends: list[tuple[int, np.ndarray]] = []
    stack: list[int] = []  # the open blocks: a joint's index, or -2 for an End Site
    pending: int | None = None  # the block the next "{" opens
    first = 0
    i = 1
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                parent = next((j for j in reversed(stack) if j >= 0), -1)
                joints.append(_Joint(tokens[i + 1], parent, np.zeros(3)))
                pending, i = len(joints) - 1, i + 2
            elif tok == "End":
                ends.append((next(j for j in reversed(stack) if j >= 0), np.zeros(3)))
                pending, i = -2, i + 2  # "End Site"
            elif tok == "{":
                if pending is None:
                    raise RecordingError(f"{p}: '{{' opens nothing in the HIERARCHY")
                stack.append(pending)
                pending, i = None, i + 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                off = np.array([float(x) for x in tokens[i + 1 : i + 4]])
                if stack[-1] == -2:
                    ends[-1] = (ends[-1][0], off)
                else:
                    joints[stack[-1]].offset = off
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                names = tokens[i + 2 : i + 2 + n]
                bad = [c for c in names if not re.fullmatch(r"[XYZ](position|rotation)", c)]
                if bad or len(names) != n:
                    raise RecordingError(f"{p}: bad channels {names}")
                joint = joints[stack[-1]]
                joint.channels, joint.first = names, first
                first += n
                i += 2 + n
            else:
                raise RecordingError(f"{p}: unexpected {tok!r} in the HIERARCHY")
    except (IndexError, ValueError, StopIteration) as exc:
        raise RecordingError(f"{p}: malformed HIERARCHY ({exc})") from None
    if not joints or stack:
        raise RecordingError(f"{p}: malformed HIERARCHY (no joint, or braces do not match)")
    return joints, ends


def _motion(p: os.PathLike[str], motion: str, n_channels: int) -> tuple[np.ndarray, float]:
    lines = [ln.strip() for ln in motion.strip().splitlines() if ln.strip()]
    try:
        frames = int(lines[0].split(":")[1])
        dt = float(lines[1].split(":")[1])
    except (IndexError, ValueError):
        raise RecordingError(f"{p}: MOTION needs 'Frames: N' and 'Frame Time: DT'") from None
    if not dt > 0 or frames < 1:
        raise RecordingError(f"{p}: {frames} frames of {dt} s: nothing to read")
    rows = lines[2 : 2 + frames]
    if len(rows) < frames:
        raise RecordingError(f"{p}: says {frames} frames, has {len(rows)}")
    for k, r in enumerate(rows):
        if len(r.split()) != n_channels:
            raise RecordingError(
                f"{p}: frame {k} has {len(r.split())} values; frame lines need {n_channels} "
                "values each"
            )
    try:
        values = np.array([[float(x) for x in r.split()] for r in rows])
    except ValueError as exc:
        raise RecordingError(f"{p}: a frame line is not numbers ({exc})") from None
    return values, dt


def _forward(
    joints: list[_Joint], ends: list[tuple[int, np.ndarray]], values: np.ndarray
) -> np.ndarray:
    n = values.shape[0]
    rot = np.empty((len(joints), n, 3, 3))
    pos = np.empty((len(joints), n, 3))
    for k, j in enumerate(joints):
        local_t = np.broadcast_to(j.offset, (n, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for c, name in enumerate(j.channels):
            v = values[:, j.first + c]
            axis = _AXIS[name[0].lower()]
            if name.endswith("position"):  # (the place itself, not added to the offset)
                local_t[:, axis] = v
            else:
                local_r = local_r @ axis_rotations(axis, v)
        if j.parent < 0:
            rot[k], pos[k] = local_r, local_t
        else:
            rot[k] = rot[j.parent] @ local_r
            pos[k] = pos[j.parent] + np.einsum("nij,nj->ni", rot[j.parent], local_t)
    tips = [pos[i] + np.einsum("nij,j->ni", rot[i], off) for i, off in ends]
    return np.stack([*pos, *tips], axis=1)
