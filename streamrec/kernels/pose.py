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
