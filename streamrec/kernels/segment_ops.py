"""Small array kernels: even resampling of a segment in time, its largest extent, and a
scan for infinite values (one pass, no temporary arrays)."""

from __future__ import annotations

import numpy as np

from streamrec.kernels.config import jit_noalloc


@jit_noalloc
def resample_into(positions: np.ndarray, out: np.ndarray) -> None:
    """``out[k]`` = ``positions`` (``(n, 3)``) at ``x_k = k·(n-1)/(P-1)``, ``P = len(out)``,
    by linear interpolation between frames ``i = min(floor(x_k), n-2)`` and ``i + 1``
    (the instants of ``numpy.linspace(0, n - 1, P)``, last one exactly ``n - 1``). A
    one-frame segment is repeated."""
    n = positions.shape[0]
    points = out.shape[0]
    if n == 1:
        for k in range(points):
            for c in range(3):
                out[k, c] = positions[0, c]
        return
    step = (n - 1.0) / (points - 1.0) if points > 1 else 0.0
    for k in range(points):
        x = k * step if k < points - 1 else n - 1.0
        i = min(int(x), n - 2)
        w = x - i
        for c in range(3):
            out[k, c] = positions[i, c] * (1.0 - w) + positions[i + 1, c] * w


@jit_noalloc
def max_extent(positions: np.ndarray) -> float:
    """Largest ``max - min`` of the points of ``positions`` (``(n, 3)``) over the three axes."""
    best = 0.0
    for c in range(3):
        lo = positions[0, c]
        hi = lo
        for j in range(1, positions.shape[0]):
            v = positions[j, c]
            if v < lo:
                lo = v
            if v > hi:
                hi = v
        if hi - lo > best:
            best = hi - lo
    return best


@jit_noalloc
def any_beyond(values: np.ndarray, limit: float) -> bool:
    """Whether a value of the 1-D ``values`` is beyond ``limit`` in magnitude, infinities
    included (NaN does not count)."""
    for v in values:  # noqa: SIM110 (a generator in any() does not compile in nopython)
        if v > limit or v < -limit:
            return True
    return False


@jit_noalloc
def any_infinite(values: np.ndarray) -> bool:
    """Whether the 1-D ``values`` hold ``+inf`` or ``-inf`` (NaN does not count)."""
    for v in values:  # noqa: SIM110 (a generator in any() does not compile in nopython)
        if v == np.inf or v == -np.inf:
            return True
    return False
