"""Rotations about a coordinate axis, vectorised over frames (synthesis and BVH)."""

from __future__ import annotations

import numpy as np

__all__ = ["axis_rotations"]


def axis_rotations(axis: int, degrees: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` rotations by ``degrees`` ``(n,)`` about the x (0), y (1) or z (2) axis."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((a.shape[0], 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r[:, axis, axis] = 1.0
    r[:, i, i] = c
    r[:, j, j] = c
    r[:, i, j] = -s
    r[:, j, i] = s
    return r
