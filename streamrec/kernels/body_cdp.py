"""Continuous DP over *body states*: the paper's formulas 7-10 with a graded local distance.

The input is a sequence of body states ``x_t``: one symbol per body part, sampled on a
fixed time grid (:mod:`streamrec.body_states`). A reference is a sequence of such states.
The recurrences, the start bookkeeping and the tie rule are those of
:mod:`streamrec.kernels.cdp` (branches (a), (b), (c), formula 8 for ``A``); only formula 11
changes. For input state ``x`` and reference state ``r`` over parts ``p = 1..P``::

    d(x, r) = sum_p D_p[x_p, r_p] / max(1, #{p : not (x_p == rest_p and r_p == rest_p)})

``D_p`` is part ``p``'s symbol distance table (0 on the diagonal, at most 1) and ``rest_p``
its rest symbol. A part at rest in both states neither costs nor counts, so a motion of one
arm is judged on that arm (plus any part that moves where it should not), not diluted by
seven resting parts.

Distinct reference states are stored once: ``ustates (U, P)`` and ``cell (R, Nmax)``
(index into ``ustates``, ``-1`` past a reference's end). Each step computes ``d`` for the
``U`` distinct states, then runs CDP reading ``du[cell[r, m]]``; ``du_prev`` keeps the
previous step's distances for branch (a). State arrays ``S``, ``L``, ``start``
(``(2, R, Nmax + 1)``) and ``meta`` (steps done) are those of :mod:`streamrec.kernels.cdp`.
"""

from __future__ import annotations

import numpy as np

from .config import jit_noalloc


@jit_noalloc
def body_local_distances(
    ustates: np.ndarray, dist: np.ndarray, rest: np.ndarray, x: np.ndarray, du: np.ndarray
) -> None:
    """``du[u] = d(x, ustates[u])`` for every distinct reference state ``u``."""
    n_parts = ustates.shape[1]
    for u in range(ustates.shape[0]):
        total = 0.0
        active = 0
        for p in range(n_parts):
            a = x[p]
            b = ustates[u, p]
            total += dist[p, a, b]
            if a != rest[p] or b != rest[p]:
                active += 1
        du[u] = total / (active if active > 0 else 1)


@jit_noalloc
def body_cdp_reset(S: np.ndarray, L: np.ndarray, start: np.ndarray, meta: np.ndarray) -> None:
    """Column 0 is ``S = 0, L = 0``; every other cell ``S = +inf``."""
    for k in range(S.shape[0]):
        for r in range(S.shape[1]):
            for m in range(S.shape[2]):
                S[k, r, m] = np.inf
                L[k, r, m] = 0
                start[k, r, m] = -1
            S[k, r, 0] = 0.0
    meta[0] = 0


@jit_noalloc
def body_cdp_step(
    cell: np.ndarray,
    lengths: np.ndarray,
    ustates: np.ndarray,
    dist: np.ndarray,
    rest: np.ndarray,
    S: np.ndarray,
    L: np.ndarray,
    start: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    meta: np.ndarray,
    x: np.ndarray,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """Consume body state ``x`` (``(P,)`` symbols) at 0-based step ``t``.

    Writes ``scores[r] = A_r(t)`` (``+inf`` if no path) and ``starts[r]`` (first matched
    step, ``-1`` if no path); swaps the local distances into ``du_prev`` for the next step.
    """
    steps = meta[0]
    has_prev = steps > 0
    cur = steps & 1
    oth = 1 - cur
    inf = np.inf
    body_local_distances(ustates, dist, rest, x, du)
    for r in range(cell.shape[0]):
        n = lengths[r]
        for m in range(n, 0, -1):
            d_t = du[cell[r, m - 1]]
            best = inf
            best_l = 0
            best_s = -1
            if has_prev:  # (a) from (t-2, m-1), reads x_{t-1} and x_t against r_m
                s_a = S[cur, r, m - 1]
                if s_a < inf:
                    best = s_a + 2.0 * du_prev[cell[r, m - 1]] + d_t
                    best_l = L[cur, r, m - 1] + 3
                    best_s = t - 1 if m == 1 else start[cur, r, m - 1]
            s_b = S[oth, r, m - 1] + 2.0 * d_t  # (b) from (t-1, m-1)
            if s_b < best:
                best = s_b
                best_l = L[oth, r, m - 1] + 2
                best_s = t if m == 1 else start[oth, r, m - 1]
            if m >= 2:  # (c) from (t-1, m-2), reads x_t against r_{m-1} and r_m
                s_c = S[oth, r, m - 2] + 2.0 * du[cell[r, m - 2]] + d_t
                if s_c < best:
                    best = s_c
                    best_l = L[oth, r, m - 2] + 3
                    best_s = t if m == 2 else start[oth, r, m - 2]
            S[cur, r, m] = best
            L[cur, r, m] = best_l
            start[cur, r, m] = best_s
        end_s = S[cur, r, n]
        if end_s < inf:
            scores[r] = end_s / L[cur, r, n]
            starts[r] = start[cur, r, n]
        else:
            scores[r] = inf
            starts[r] = -1
    for u in range(du.shape[0]):
        du_prev[u] = du[u]
    meta[0] = steps + 1
