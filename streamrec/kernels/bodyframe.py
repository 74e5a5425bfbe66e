"""Marker positions in the performer's own frame (numba).

For every frame: origin at the root marker; the lateral axis is the left-to-right marker
line projected on the horizontal plane and smoothed causally (time constant ``tau``);
forward = up x lateral; up is a fixed world axis. Coordinates are scaled by
``nominal / size``, where ``size`` is the mean distance between two size markers over the
first ``size_frames`` frames in which both were seen (the running mean until then).
The plain reference is ``tests/naive_bodyframe.py``.
"""

import numpy as np

from streamrec.kernels.config import jit_noalloc

# columns of the `cols` parameter
C_ROOT = 0
C_LEFT = 1
C_RIGHT = 2
C_SIZE_A = 3
C_SIZE_B = 4
# state
B_LAT = 0  # 3 values: smoothed lateral axis
B_HASLAT = 3
B_SIZE_SUM = 4
B_SIZE_N = 5
B_LAST_T = 6
N_BSTATE = 7


def new_state() -> np.ndarray:
    state = np.zeros(N_BSTATE, np.float64)
    state[B_LAST_T] = np.nan
    return state


@jit_noalloc
def body_frame(positions, times, cols, parts, up, nominal, tau, size_frames, state, out):
    """Write ``out[i, k]`` = part ``parts[k]`` of frame ``i`` in body coordinates.

    A negative column switches that feature off (no root: world origin; no left/right:
    world axes; no size markers: scale 1). Frames whose needed markers are missing give
    NaN for the parts they affect; the heading and size keep their last values.
    """
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    if up == 0:
        u0 = 1.0
    elif up == 1:
        u1 = 1.0
    else:
        u2 = 1.0
    for i in range(positions.shape[0]):
        t = times[i]
        # size
        if cols[C_SIZE_A] >= 0 and state[B_SIZE_N] < size_frames:
            d2 = 0.0
            for k in range(3):
                d = positions[i, cols[C_SIZE_A], k] - positions[i, cols[C_SIZE_B], k]
                d2 += d * d
            if np.isfinite(d2) and d2 > 0.0:
                state[B_SIZE_SUM] += np.sqrt(d2)
                state[B_SIZE_N] += 1.0
        scale = 1.0
        if cols[C_SIZE_A] >= 0:
            if state[B_SIZE_N] > 0:
                scale = nominal / (state[B_SIZE_SUM] / state[B_SIZE_N])
            else:
                scale = np.nan
        # heading
        if cols[C_LEFT] >= 0:
            l0 = positions[i, cols[C_RIGHT], 0] - positions[i, cols[C_LEFT], 0]
            l1 = positions[i, cols[C_RIGHT], 1] - positions[i, cols[C_LEFT], 1]
            l2 = positions[i, cols[C_RIGHT], 2] - positions[i, cols[C_LEFT], 2]
            dot = l0 * u0 + l1 * u1 + l2 * u2
            l0 -= dot * u0
            l1 -= dot * u1
            l2 -= dot * u2
            norm = np.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
            if np.isfinite(norm) and norm > 1e-9:
                l0 /= norm
                l1 /= norm
                l2 /= norm
                if state[B_HASLAT] == 0.0:
                    state[B_LAT] = l0
                    state[B_LAT + 1] = l1
                    state[B_LAT + 2] = l2
                    state[B_HASLAT] = 1.0
                else:
                    a = 1.0
                    if tau > 0.0 and np.isfinite(state[B_LAST_T]):
                        a = 1.0 - np.exp(-(t - state[B_LAST_T]) / tau)
                    state[B_LAT] += a * (l0 - state[B_LAT])
                    state[B_LAT + 1] += a * (l1 - state[B_LAT + 1])
                    state[B_LAT + 2] += a * (l2 - state[B_LAT + 2])
            state[B_LAST_T] = t
        if cols[C_LEFT] < 0:  # world axes: lateral is the axis after `up`
            x0 = 1.0 if up == 2 else 0.0
            x1 = 1.0 if up == 0 else 0.0
            x2 = 1.0 if up == 1 else 0.0
        elif state[B_HASLAT] == 0.0:
            x0 = np.nan
            x1 = np.nan
            x2 = np.nan
        else:
            x0 = state[B_LAT]
            x1 = state[B_LAT + 1]
            x2 = state[B_LAT + 2]
            norm = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            x0 /= norm
            x1 /= norm
            x2 /= norm
        # forward = up x lateral
        y0 = u1 * x2 - u2 * x1
        y1 = u2 * x0 - u0 * x2
        y2 = u0 * x1 - u1 * x0
        o0 = 0.0
        o1 = 0.0
        o2 = 0.0
        if cols[C_ROOT] >= 0:
            o0 = positions[i, cols[C_ROOT], 0]
            o1 = positions[i, cols[C_ROOT], 1]
            o2 = positions[i, cols[C_ROOT], 2]
        for k in range(parts.shape[0]):
            d0 = positions[i, parts[k], 0] - o0
            d1 = positions[i, parts[k], 1] - o1
            d2 = positions[i, parts[k], 2] - o2
            out[i, k, 0] = (d0 * x0 + d1 * x1 + d2 * x2) * scale
            out[i, k, 1] = (d0 * y0 + d1 * y1 + d2 * y2) * scale
            out[i, k, 2] = (d0 * u0 + d1 * u1 + d2 * u2) * scale
