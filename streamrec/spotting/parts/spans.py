"""Span arithmetic of the fusion vote (:mod:`streamrec.spotting.parts.fusion`).

:func:`overlap` is the overlap coefficient by which votes are grouped; :func:`weighted_median`
gives a body event's consensus span from its votes. The exact rules are in the
:mod:`streamrec.spotting.parts.fusion` module docstring.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def overlap(a_start: float, a_end: float, b_start: float, b_end: float) -> float:
    """Intersection of ``[a_start, a_end]`` and ``[b_start, b_end]`` over the shorter length.

    A zero-length span gives 1 if it lies inside the other span (ends included), else 0.
    """
    la, lb = a_end - a_start, b_end - b_start
    if la <= 0 or lb <= 0:
        if la <= 0:
            return 1.0 if b_start <= a_start <= b_end else 0.0
        return 1.0 if a_start <= b_start <= a_end else 0.0
    inter = min(a_end, b_end) - max(a_start, b_start)
    return max(0.0, inter) / min(la, lb)


def weighted_median(values: Sequence[float], weights: Sequence[float]) -> float:
    """Weighted median as defined in the :mod:`~streamrec.spotting.parts.fusion` module
    docstring (weights >= 0, not all 0)."""
    order = sorted(range(len(values)), key=lambda i: (values[i], i))
    total = math.fsum(weights)
    half = total / 2.0
    cum = 0.0
    for k, i in enumerate(order):
        cum += weights[i]
        if math.isclose(cum, half, rel_tol=1e-12, abs_tol=0.0) and k + 1 < len(order):
            return (values[i] + values[order[k + 1]]) / 2.0
        if cum > half:
            return values[i]
    return values[order[-1]]
