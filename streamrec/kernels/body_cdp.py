"""Continuous DP over *body states*: the paper's formulas 7-10 with a graded local distance.

The input is a sequence of body states ``x_t``: one symbol per body part, sampled on a
fixed time grid (:mod:`streamrec.stages.body_states`). A reference is a sequence of such states.
The recurrences, the start bookkeeping and the tie rule are those of
:mod:`streamrec.kernels.cdp` (branches (a), (b), (c), formula 8 for ``A``); only formula 11
changes. For input state ``x`` and reference state ``r`` over parts ``p = 1..P``::

    d(x, r) = sum_p D_p[x_p, r_p] / max(1, #{p : not (x_p == rest_p and r_p == rest_p)})

``D_p`` is part ``p``'s symbol distance table (0 on the diagonal, at most 1) and ``rest_p``
its rest symbol. A part at rest in both states neither costs nor counts, so a motion of one
arm is judged on that arm (plus any part that moves where it should not), not diluted by
seven resting parts.

Distinct reference states are stored once, transposed: ``ustates_t (P, U)`` and
``cell (R, Nmax)`` (index into the states, ``-1`` past a reference's end). Each step
computes ``d`` for the ``U`` distinct states (part by part, so each part reads one row of
its table), then runs CDP reading ``du[cell[r, m]]``; ``du_prev`` keeps the previous
step's distances for branch (a) (``+inf`` before the first step, which disables (a) there
without a test per cell). State: ``S`` float64 and ``path`` int64 (``(2, R, Nmax + 1)``),
and ``meta`` (steps done), as in :mod:`streamrec.kernels.cdp` but with each cell's ``L``
and start packed in one integer, ``path = start * LENGTH_SPAN + L`` (one load and store
per branch instead of two; :func:`path_length`, :func:`path_start` unpack it).
``path[., r, 0]`` holds the start a path leaving column 0 gets (one past the step that
wrote the slot).
"""

from __future__ import annotations

import numpy as np

from streamrec.kernels.config import jit_noalloc

#: ``L`` stays below this (3 per matched state); starts take the bits above it.
LENGTH_BITS = 20
LENGTH_SPAN = 1 << LENGTH_BITS


@jit_noalloc
def path_length(path: int) -> int:
    """``L`` of a packed cell."""
    return path & (LENGTH_SPAN - 1)


@jit_noalloc
def path_start(path: int) -> int:
    """Start of a packed cell (``-1``: none)."""
    return path >> LENGTH_BITS


@jit_noalloc
def body_local_distances(
    ustates_t: np.ndarray,
    dist: np.ndarray,
    rest: np.ndarray,
    x: np.ndarray,
    du: np.ndarray,
    active: np.ndarray,
) -> None:
    """``du[u] = d(x, state u)`` for every distinct reference state (``active``: scratch
    int64 of length U, the parts that count)."""
    n_parts, n_states = ustates_t.shape
    moving = 0
    for p in range(n_parts):
        if x[p] != rest[p]:
            moving += 1
    for u in range(n_states):
        du[u] = 0.0
        active[u] = moving
    for p in range(n_parts):
        row = dist[p, x[p]]
        ref = ustates_t[p]
        if x[p] == rest[p]:  # a part resting in x counts where the reference moves it
            rest_p = rest[p]
            for u in range(n_states):
                b = ref[u]
                du[u] += row[b]
                if b != rest_p:
                    active[u] += 1
        else:
            for u in range(n_states):
                du[u] += row[ref[u]]
    for u in range(n_states):
        du[u] = du[u] / max(active[u], 1)


@jit_noalloc
def body_cdp_reset(S: np.ndarray, path: np.ndarray, meta: np.ndarray) -> None:
    """Column 0 is ``S = 0, L = 0``; every other cell ``S = +inf`` (no start)."""
    for k in range(S.shape[0]):
        for r in range(S.shape[1]):
            for m in range(S.shape[2]):
                S[k, r, m] = np.inf
                path[k, r, m] = -LENGTH_SPAN
            S[k, r, 0] = 0.0
    meta[0] = 0


@jit_noalloc
def body_cdp_step(
    cell: np.ndarray,
    lengths: np.ndarray,
    ustates_t: np.ndarray,
    dist: np.ndarray,
    rest: np.ndarray,
    S: np.ndarray,
    path: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    active: np.ndarray,
    meta: np.ndarray,
    x: np.ndarray,
    x_prev: np.ndarray,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """Consume body state ``x`` (``(P,)`` symbols) at 0-based step ``t``.

    Writes ``scores[r] = A_r(t)`` (``+inf`` if no path) and ``starts[r]`` (first matched
    step, ``-1`` if no path); keeps the local distances in ``du_prev`` and ``x`` in
    ``x_prev`` for the next step (a state repeated from the previous step, as most are
    at 0.1 s steps, reuses its distances).
    Ties go to (a), then (b), then (c), as in :mod:`streamrec.kernels.cdp`.
    """
    steps = meta[0]
    if steps == 0:  # no x_{t-1}: branch (a) impossible
        for u in range(du_prev.shape[0]):
            du_prev[u] = np.inf
    same = steps > 0
    for p in range(x.shape[0]):
        if x[p] != x_prev[p]:
            same = False
        x_prev[p] = x[p]
    if not same:  # else du still holds d(x, .): du_prev was set equal to it last step
        body_local_distances(ustates_t, dist, rest, x, du, active)
    cdp_columns_step(cell, lengths, S, path, du, du_prev, meta, t, scores, starts)


@jit_noalloc
def cdp_columns_step(
    cell: np.ndarray,
    lengths: np.ndarray,
    S: np.ndarray,
    path: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    meta: np.ndarray,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """The recurrences (a), (b), (c) of one step, given the local distances ``du`` of
    this step to every distinct reference state and ``du_prev`` of the last step (both
    ``(U,)``; ``du_prev`` is ``+inf`` before the first step). Whatever the states are
    (symbols, pose features), formulas 7-10 are the same; ``du`` is copied into
    ``du_prev`` and the step count in ``meta`` advances."""
    steps = meta[0]
    cur = steps & 1
    oth = 1 - cur
    inf = np.inf
    if steps == 0:  # paths from column 0 start at t
        for r in range(cell.shape[0]):
            path[oth, r, 0] = t * LENGTH_SPAN
    for r in range(cell.shape[0]):
        n = lengths[r]
        s_cur = S[cur, r]
        s_oth = S[oth, r]
        p_cur = path[cur, r]
        p_oth = path[oth, r]
        ref = cell[r]
        for m in range(n, 0, -1):  # downwards: (a) reads column m-1 of step t-2 in place
            u = ref[m - 1]
            d_t = du[u]
            best = s_cur[m - 1] + 2.0 * du_prev[u] + d_t  # (a) from (t-2, m-1)
            best_p = p_cur[m - 1] + 3
            s_b = s_oth[m - 1] + 2.0 * d_t  # (b) from (t-1, m-1)
            if s_b < best:
                best = s_b
                best_p = p_oth[m - 1] + 2
            if m >= 2:  # (c) from (t-1, m-2)
                s_c = s_oth[m - 2] + 2.0 * du[ref[m - 2]] + d_t
                if s_c < best:
                    best = s_c
                    best_p = p_oth[m - 2] + 3
            s_cur[m] = best
            p_cur[m] = best_p
        p_cur[0] = (t + 1) * LENGTH_SPAN
        end_s = s_cur[n]
        if end_s < inf:
            scores[r] = end_s / path_length(p_cur[n])
            starts[r] = path_start(p_cur[n])
        else:
            scores[r] = inf
            starts[r] = -1
    for u in range(du.shape[0]):
        du_prev[u] = du[u]
    meta[0] = steps + 1


@jit_noalloc
def least_ratio(scores: np.ndarray, inv_threshold: np.ndarray) -> tuple[int, float]:
    """``(r, q)`` with ``q = scores[r] * inv_threshold[r]`` least (ties: lowest ``r``)."""
    best = np.inf
    best_r = 0
    for r in range(scores.shape[0]):
        q = scores[r] * inv_threshold[r]
        if q < best:
            best = q
            best_r = r
    return best_r, best


@jit_noalloc
def least_gated(scores: np.ndarray, inv_threshold: np.ndarray) -> tuple[int, float]:
    """``(r, scores[r])`` with ``scores[r]`` least among the references below their
    threshold (``scores[r] * inv_threshold[r] < 1``; ties: lowest ``r``); ``(0, inf)`` if
    none is."""
    best = np.inf
    best_r = 0
    for r in range(scores.shape[0]):
        a = scores[r]
        if a < best and a * inv_threshold[r] < 1.0:
            best = a
            best_r = r
    return best_r, best


@jit_noalloc
def least_moving(
    scores: np.ndarray,
    inv_threshold: np.ndarray,
    starts: np.ndarray,
    moving: np.ndarray,
    need: np.ndarray,
    k: int,
    gated: bool,
) -> tuple[int, float]:
    """:func:`least_gated` (``gated``) or :func:`least_ratio` over the references whose
    match from ``starts[r]`` (``-1``: none) to step ``k`` moves enough: ``moving[k + 1] -
    moving[starts[r]] >= need[r] * (k - starts[r] + 1)`` (``moving``: moving steps before
    each step). The others count as ``inf``; ``(0, inf)`` if none is left."""
    best = np.inf
    best_r = 0
    total = moving[k + 1]
    for r in range(scores.shape[0]):
        b = starts[r]
        if b < 0 or not (total - moving[b] >= need[r] * (k - b + 1)):
            continue
        a = scores[r]
        if gated:
            if a < best and a * inv_threshold[r] < 1.0:
                best = a
                best_r = r
        else:
            q = a * inv_threshold[r]
            if q < best:
                best = q
                best_r = r
    return best_r, best


@jit_noalloc
def partial_starts(
    S: np.ndarray,
    path: np.ndarray,
    meta: np.ndarray,
    lengths: np.ndarray,
    inv_threshold: np.ndarray,
    out: np.ndarray,
    min_progress: float,
    out_score: np.ndarray,
    out_progress: np.ndarray,
) -> None:
    """``out[r]``: the earliest start of a *partial* match of reference ``r`` ending at the
    last step (a cell ``m`` with ``max(1, min_progress * N_r) <= m < N_r`` and ``S / L``
    below the reference's threshold), ``-1`` if none: a motion that may still be under
    way, at least ``min_progress`` of the way through. ``out_score[r]``: the least ``S / L``
    of those cells (``inf`` if none) and ``out_progress[r]`` that cell's ``m / N_r``."""
    cur = (meta[0] - 1) & 1
    for r in range(S.shape[1]):
        first = -1
        best = np.inf
        at = 0
        lo = max(1, int(np.ceil(min_progress * lengths[r])))
        for m in range(lo, lengths[r]):
            s = S[cur, r, m]
            n = path_length(path[cur, r, m])
            if s < np.inf and s * inv_threshold[r] < n:
                b = path_start(path[cur, r, m])
                if first < 0 or b < first:
                    first = b
                if s / n < best:
                    best = s / n
                    at = m
        out[r] = first
        out_score[r] = best
        out_progress[r] = at / lengths[r]


@jit_noalloc
def excursion(x: np.ndarray) -> float:
    """How far states ``x`` ``(n, D)`` move from rest: the mean over them of the RMS
    distance to the nearer of the first and the last state (0 for no state)."""
    n, n_dims = x.shape
    if n == 0:
        return 0.0
    inv = 1.0 / max(n_dims, 1)
    total = 0.0
    for t in range(n):
        a = 0.0
        b = 0.0
        for k in range(n_dims):
            u = x[t, k] - x[0, k]
            v = x[t, k] - x[n - 1, k]
            a += u * u
            b += v * v
        total += np.sqrt(min(a, b) * inv)
    return total / n
