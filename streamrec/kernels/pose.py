"""The pose method's per-step arithmetic on one pose vector, without numpy's per-call cost
(a step at 120 Hz spent more time in small numpy calls than in its CDP)."""

from __future__ import annotations

import numpy as np

from streamrec.kernels.config import jit_noalloc


@jit_noalloc
def fastest_speed(pose: np.ndarray, n_parts: int, weight: float, scale: float) -> float:
    """:func:`streamrec.stages.pose.part_speeds` of one pose vector ``(6 * n_parts,)``: the speed
    (m/s) of its fastest part, its velocities undone (``scale`` > 0: directions)."""
    if weight <= 0:
        return np.inf
    u = 0.0
    base = 3 * n_parts
    for p in range(n_parts):
        a = pose[base + 3 * p]
        b = pose[base + 3 * p + 1]
        c = pose[base + 3 * p + 2]
        s = np.sqrt(a * a + b * b + c * c)
        if s > u:
            u = s
    if scale <= 0:
        return u / weight
    d = weight - u
    return scale * u / d if d > 0 else np.inf


@jit_noalloc
def project_into(
    pose: np.ndarray, mean: np.ndarray, basis: np.ndarray, scale: float, out: np.ndarray
) -> None:
    """``out = (pose - mean) @ basis * scale`` (:func:`streamrec.training.pose.project` of
    one vector; the sums in another order, so equal to about 1e-15)."""
    n_in, n_out = basis.shape
    for j in range(n_out):
        out[j] = 0.0
    for k in range(n_in):
        e = pose[k] - mean[k]
        row = basis[k]
        for j in range(n_out):
            out[j] += e * row[j]
    for j in range(n_out):
        out[j] *= scale


@jit_noalloc
def close_step(
    frames: np.ndarray,
    n: int,
    last: np.ndarray,
    history: np.ndarray,
    ring: np.ndarray,
    center: bool,
    step_s: float,
    weight: float,
    scale: float,
    out: np.ndarray,
) -> None:
    """One pose step of :class:`~streamrec.stages.pose.PoseStates` (its module docstring):
    the mean of each part's valid positions in ``frames[:n]`` ``(n, P, 3)`` into ``last``
    ``(P, 3)`` (a part with none keeps its pose), then the pose vector ``(6 P,)`` into
    ``out``: the poses (less their mean where ``center``), then their velocities against
    the oldest of the last poses (``history`` ``(V, P, 3)``, ``ring`` = ``(how many,
    oldest)``, where this pose goes), times ``weight`` (directions where ``scale`` > 0).
    The same sums, in the same order, as numpy's over the same frames."""
    n_parts = last.shape[0]
    for p in range(n_parts):
        count = 0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for i in range(n):
            a = frames[i, p, 0]
            b = frames[i, p, 1]
            c = frames[i, p, 2]
            if np.isnan(a) or np.isnan(b) or np.isnan(c):
                continue
            s0 += a
            s1 += b
            s2 += c
            count += 1
        if count > 0:
            last[p, 0] = s0 / count
            last[p, 1] = s1 / count
            last[p, 2] = s2 / count
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    if center:
        for p in range(n_parts):
            m0 += last[p, 0]
            m1 += last[p, 1]
            m2 += last[p, 2]
        m0 /= n_parts
        m1 /= n_parts
        m2 /= n_parts
    have, oldest = ring[0], ring[1]
    span = have * step_s
    base = 3 * n_parts
    slot = (oldest + have) % history.shape[0]  # (full: the oldest's slot)
    for p in range(n_parts):
        x0 = last[p, 0] - m0 if center else last[p, 0]
        x1 = last[p, 1] - m1 if center else last[p, 1]
        x2 = last[p, 2] - m2 if center else last[p, 2]
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        if have > 0:
            v0 = (x0 - history[oldest, p, 0]) / span
            v1 = (x1 - history[oldest, p, 1]) / span
            v2 = (x2 - history[oldest, p, 2]) / span
            if scale > 0:
                d = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) + scale
                v0 /= d
                v1 /= d
                v2 /= d
        out[3 * p] = x0
        out[3 * p + 1] = x1
        out[3 * p + 2] = x2
        out[base + 3 * p] = weight * v0
        out[base + 3 * p + 1] = weight * v1
        out[base + 3 * p + 2] = weight * v2
        history[slot, p, 0] = x0
        history[slot, p, 1] = x1
        history[slot, p, 2] = x2
    if have < history.shape[0]:
        ring[0] = have + 1
    else:
        ring[1] = (oldest + 1) % history.shape[0]
