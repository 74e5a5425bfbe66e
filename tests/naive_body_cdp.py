"""Plain reference for CDP over body states (:mod:`streamrec.kernels.body_cdp`).

The same recurrences as :mod:`naive_cdp` (paper formulas 7-10, 1-based, ties (a), (b),
(c)), with the graded local distance between two body states written out directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

INF = math.inf

State = Sequence[int]


def local_distance(x: State, r: State, tables: Sequence, rest: Sequence[int]) -> float:
    """Sum of the parts' table distances over the parts not at rest in both states."""
    total = 0.0
    active = 0
    for p, (a, b) in enumerate(zip(x, r, strict=True)):
        total += float(tables[p][a][b])
        if not (a == rest[p] and b == rest[p]):
            active += 1
    return total / max(1, active)


def body_cdp_table(
    x: Sequence[State], r: Sequence[State], tables: Sequence, rest: Sequence[int]
) -> tuple[list[list[float]], list[list[int]], list[list[int]]]:
    """``S``, ``L`` and start of every cell ``(t, m)``, t = 0..T, m = 0..N."""
    return cdp_table(x, r, lambda a, b: local_distance(a, b, tables, rest))


def cdp_table(
    x: Sequence, r: Sequence, local: Callable[[object, object], float], free_start: bool = True
) -> tuple[list[list[float]], list[list[int]], list[list[int]]]:
    """The recurrences with any local distance ``local(x_t, r_m)``; without
    ``free_start``, every path starts at the origin (before step 1)."""
    T, N = len(x), len(r)

    def d(t: int, m: int) -> float:
        return local(x[t - 1], r[m - 1])

    S = [[INF] * (N + 1) for _ in range(T + 1)]
    L = [[0] * (N + 1) for _ in range(T + 1)]
    st = [[-1] * (N + 1) for _ in range(T + 1)]
    for t in range(T + 1 if free_start else 1):
        S[t][0], L[t][0], st[t][0] = 0.0, 0, t
    for t in range(1, T + 1):
        for m in range(1, N + 1):
            options = []
            if t >= 2:
                options.append((S[t - 2][m - 1] + 2 * d(t - 1, m) + d(t, m), t - 2, m - 1, 3))
            options.append((S[t - 1][m - 1] + 2 * d(t, m), t - 1, m - 1, 2))
            if m >= 2:
                options.append((S[t - 1][m - 2] + 2 * d(t, m - 1) + d(t, m), t - 1, m - 2, 3))
            best = None
            for opt in options:
                if opt[0] < INF and (best is None or opt[0] < best[0]):
                    best = opt
            if best is not None:
                s, pt, pm, w = best
                S[t][m], L[t][m], st[t][m] = s, L[pt][pm] + w, st[pt][pm]
    return S, L, st


def body_cdp_scores(
    x: Sequence[State], r: Sequence[State], tables: Sequence, rest: Sequence[int]
) -> list[tuple[float, int]]:
    """``(A(t), start)`` for t = 1..T; ``(inf, -1)`` where no path ends."""
    S, L, st = body_cdp_table(x, r, tables, rest)
    N = len(r)
    out = []
    for t in range(1, len(x) + 1):
        s = S[t][N]
        out.append((s / L[t][N], st[t][N]) if s < INF else (INF, -1))
    return out


def partial_starts(
    x: Sequence[State], r: Sequence[State], tables: Sequence, rest: Sequence[int], inv: float
) -> list[int]:
    """For t = 1..T: the earliest start of a cell ``m`` in ``1..N-1`` with
    ``S * inv < L`` (a partial match under the threshold ``1 / inv``), else -1."""
    S, L, st = body_cdp_table(x, r, tables, rest)
    out = []
    for t in range(1, len(x) + 1):
        starts = [st[t][m] for m in range(1, len(r)) if S[t][m] < INF and S[t][m] * inv < L[t][m]]
        out.append(min(starts) if starts else -1)
    return out


def as_stored(refs: list[np.ndarray]) -> list[np.ndarray]:
    """Reference states as the pose CDP stores them, float32 (the plain recurrences then
    see the same states; the CDP sums in float64 as they do)."""
    return [r.astype(np.float32).astype(np.float64) for r in refs]
