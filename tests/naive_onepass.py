"""A plain, slow reference for the segment decoder's one-pass DP
(:mod:`streamrec.kernels.onepass`): the whole table, one reference at a time, then the
best segmentation traced back.

Costs: a step in a segment costs the RMS difference between the input pose and the
reference state it is matched to; holding a state (not the last) one more step costs ``hold`` more,
skipping one ``skip``; a segment costs ``segment`` more, and lasts ``n / stretch`` to
``stretch * n`` steps for a reference of ``n`` states; a filler step costs ``fill[t]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

INF = math.inf


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def onepass_table(
    x: np.ndarray,
    refs: Sequence[np.ndarray],
    fill: Sequence[float],
    segment: float,
    hold: float,
    skip: float,
    stretch: float,
) -> tuple[list[float], list[list[tuple[float, int]]], list[tuple[int, int]]]:
    """``B[0..T]``, per step ``t`` and reference ``r`` the cost and start of a segment of
    ``r`` ending at ``t`` (``inf``, start: none), and per ``t`` the choice of ``B[t+1]``:
    ``(reference or -1 for the filler, start)``. Ties go to the filler, then the first
    reference; within a cell to holding, then one state on, then a skip."""
    T = len(x)
    B = [0.0] + [INF] * T
    G = [[INF] * len(r) for r in refs]  # G[r][m] after the last step
    S = [[0] * len(r) for r in refs]
    exits: list[list[tuple[float, int]]] = []
    choice: list[tuple[int, int]] = []
    for t in range(T):
        new_g, new_s = [], []
        for r, ref in enumerate(refs):
            n = len(ref)
            g, s = [INF] * n, [0] * n
            for m in range(n):
                options = [(G[r][m] + hold if m < n - 1 else INF, S[r][m])]
                options.append((G[r][m - 1], S[r][m - 1]) if m >= 1 else (B[t], t))
                if m >= 2:
                    options.append((G[r][m - 2] + skip, S[r][m - 2]))
                elif m == 1:
                    options.append((B[t] + skip, t))
                best, start = options[0]
                for v, st in options[1:]:
                    if v < best:
                        best, start = v, st
                if best < INF and t - start + 1 > stretch * n:
                    best = INF
                g[m] = best + rms(x[t], ref[m])
                s[m] = start
            new_g.append(g)
            new_s.append(s)
        G, S = new_g, new_s
        row = []
        b, pick = B[t] + fill[t], (-1, t)
        for r, ref in enumerate(refs):
            n = len(ref)
            cost, start = G[r][n - 1], S[r][n - 1]
            if cost < INF and t - start + 1 >= n / stretch:
                cost += segment
            else:
                cost = INF
            row.append((cost, start))
            if cost < b:
                b, pick = cost, (r, start)
        exits.append(row)
        B[t + 1] = b
        choice.append(pick)
    return B, exits, choice


def best_segments(choice: Sequence[tuple[int, int]]) -> list[tuple[int, int, int]]:
    """The best path's segments ``(reference, first step, last step)``, in order."""
    out = []
    t = len(choice)
    while t > 0:
        r, start = choice[t - 1]
        if r >= 0:
            out.append((r, start, t - 1))
            t = start
        else:
            t -= 1
    return out[::-1]
