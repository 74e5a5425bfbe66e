"""Plain, slow references for continuous DP (paper formulas 7-11, ALGORITHM.md §4).

Paper indexing: input x_1..x_T (``x[t-1]`` in Python), reference r_1..r_N. Starts are
reported as 0-based input indices of the first matched symbol: a path leaving column 0 at
cell (t0, 0) first reads x_{t0+1}, whose 0-based index is ``t0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

INF = math.inf


def _d(x: Sequence[int], r: Sequence[int], t: int, m: int) -> int:
    """Formula 11, 1-based: 0 if x_t == r_m else 1."""
    return 0 if x[t - 1] == r[m - 1] else 1


def cdp_table(x: Sequence[int], r: Sequence[int]) -> list[tuple[float, int, int]]:
    """Full-table CDP; returns ``(S(t, N), L(t, N), start)`` for t = 1..T.

    Unreachable cells have ``S = inf, L = 0, start = -1``. Ties: (a), then (b), then (c).
    """
    T, N = len(x), len(r)
    S = [[INF] * (N + 1) for _ in range(T + 1)]
    L = [[0] * (N + 1) for _ in range(T + 1)]
    st = [[-1] * (N + 1) for _ in range(T + 1)]
    for t in range(T + 1):  # virtual column, t >= 0
        S[t][0] = 0
        L[t][0] = 0
        st[t][0] = t
    for t in range(1, T + 1):
        for m in range(1, N + 1):
            options = []  # in tie-break order
            if t >= 2:
                options.append(
                    (S[t - 2][m - 1] + 2 * _d(x, r, t - 1, m) + _d(x, r, t, m), t - 2, m - 1, 3)
                )
            options.append((S[t - 1][m - 1] + 2 * _d(x, r, t, m), t - 1, m - 1, 2))
            if m >= 2:
                options.append(
                    (S[t - 1][m - 2] + 2 * _d(x, r, t, m - 1) + _d(x, r, t, m), t - 1, m - 2, 3)
                )
            best = None
            for opt in options:
                if opt[0] == INF:
                    continue
                if best is None or opt[0] < best[0]:
                    best = opt
            if best is not None:
                s, pt, pm, w = best
                S[t][m] = s
                L[t][m] = L[pt][pm] + w
                st[t][m] = st[pt][pm]
    return [(S[t][N], L[t][N], st[t][N]) for t in range(1, T + 1)]


def cdp_scores(x: Sequence[int], r: Sequence[int]) -> list[tuple[float, int]]:
    """``(A(t), start)`` for t = 1..T, A = S / L (formula 8), ``(inf, -1)`` if unreachable."""
    return [(s / w if s < INF else INF, st if s < INF else -1) for s, w, st in cdp_table(x, r)]


def all_paths(x: Sequence[int], r: Sequence[int], t: int, m: int) -> Iterator[tuple[int, int, int]]:
    """Every admissible CDP path ending in cell (t, m), as ``(S, L, start)``.

    A path starts in a virtual cell (t0, 0) with t0 >= 0 and takes steps (a), (b), (c) of
    formula 7; each step adds its local cost and weight. Exhaustive (exponential).
    """
    if m == 0:
        if t >= 0:
            yield 0, 0, t
        return
    if t <= 0:
        return
    if t >= 2:
        cost = 2 * _d(x, r, t - 1, m) + _d(x, r, t, m)
        for s, w, st in all_paths(x, r, t - 2, m - 1):
            yield s + cost, w + 3, st
    cost = 2 * _d(x, r, t, m)
    for s, w, st in all_paths(x, r, t - 1, m - 1):
        yield s + cost, w + 2, st
    if m >= 2:
        cost = 2 * _d(x, r, t, m - 1) + _d(x, r, t, m)
        for s, w, st in all_paths(x, r, t - 1, m - 2):
            yield s + cost, w + 3, st
