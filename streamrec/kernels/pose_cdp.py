"""The pose method's CDP kernels (:class:`~streamrec.spotting.body.cdp.PoseCdp`): the
recurrences of :mod:`streamrec.kernels.body_cdp` (formulas 7-10, the packed ``path``
cells, the tie rule) over pose vectors, with the RMS difference as local distance
(formula 11).

The state is stored *by rows*: ``S`` and ``path`` ``(2, Nmax + 1, R)``, row ``m`` holding
column ``m`` of every reference, the references longest first (``order[j]`` is the
``j``-th longest's index, ``counts[m]`` how many are longer than ``m``). A row's cells
are contiguous and independent of each other, so a step runs across references in SIMD
instead of along one reference's few dozen cells; what the kernels return is in the
references' own order. Checked against the plain recurrence of ``tests/naive_body_cdp``.
"""

from __future__ import annotations

import numpy as np

from streamrec.kernels.body_cdp import LENGTH_SPAN, path_length, path_start
from streamrec.kernels.config import jit_noalloc, jit_noalloc_fast, jit_noalloc_inline


@jit_noalloc_inline
def _squares_row(poses_m: np.ndarray, m: int, lo: int, c: int, x: np.ndarray,
                 out: np.ndarray) -> None:  # fmt: skip
    """``out[j] = sum_k (x_k - poses_m[k, m, lo + j])^2`` for ``j < c - lo``: pose ``x``
    against state ``m`` of the ``lo``-th to ``c - 1``-th longest references. The loops run
    over views from 0, which numba turns into SIMD across references."""
    n = c - lo
    for j in range(n):
        out[j] = 0.0
    for k in range(poses_m.shape[0]):
        xk = x[k]
        ref = poses_m[k, m, lo:c]
        for j in range(n):
            e = xk - ref[j]
            out[j] += e * e


@jit_noalloc_fast
def pose_distances_rows(poses_m: np.ndarray, counts: np.ndarray, offsets: np.ndarray,
                        x: np.ndarray, du: np.ndarray) -> None:  # fmt: skip
    """The pose method's formula 11, ``sqrt(mean_k (x_k - poses_m[k, m, j])^2)``: the
    root-mean-square difference between pose ``x`` ``(D,)`` and state ``m`` of the
    ``j``-th longest reference, for ``j < counts[m]`` (the references at least ``m + 1``
    long), into ``du[offsets[m] + j]`` (row ``m`` of the pose CDP's row layout, packed:
    :func:`pose_cdp_step`). The inner loop runs across references (SIMD)."""
    inv = 1.0 / max(poses_m.shape[0], 1)
    for m in range(counts.shape[0]):
        c = counts[m]
        row = du[offsets[m] : offsets[m] + c]
        _squares_row(poses_m, m, 0, c, x, row)
        for j in range(c):
            row[j] = np.sqrt(row[j] * inv)


@jit_noalloc
def _pose_row(c: int, s_new: np.ndarray, p_new: np.ndarray, s_a: np.ndarray, p_a: np.ndarray,
              s_b: np.ndarray, p_b: np.ndarray, s_c: np.ndarray, p_c: np.ndarray,
              d_t: np.ndarray, d_p: np.ndarray, d_c: np.ndarray, has_c: bool) -> None:  # fmt: skip
    """Column ``m`` of one step for the ``c`` references that long: (a) from ``s_a``
    (step t-2, column m-1), (b) from ``s_b`` (t-1, m-1), (c) from ``s_c`` (t-1, m-2);
    ``d_t`` / ``d_p`` the local distances of column m this step and the last, ``d_c`` of
    column m-1. Ties go to (a), then (b), then (c)."""
    for j in range(c):
        dt = d_t[j]
        best = s_a[j] + 2.0 * d_p[j] + dt
        bp = p_a[j] + 3
        sb = s_b[j] + 2.0 * dt
        if sb < best:
            best = sb
            bp = p_b[j] + 2
        if has_c:
            sc = s_c[j] + 2.0 * d_c[j] + dt
            if sc < best:
                best = sc
                bp = p_c[j] + 3
        s_new[j] = best
        p_new[j] = bp


@jit_noalloc
def pose_cdp_step(
    counts: np.ndarray,
    offsets: np.ndarray,
    order: np.ndarray,
    S: np.ndarray,
    path: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    meta: np.ndarray,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """:func:`~streamrec.kernels.body_cdp.cdp_columns_step` for pose references stored
    by rows: ``S`` and ``path`` ``(2, Nmax + 1, R)``, column ``m`` of every reference in
    one row, the references longest first (``order[j]``: the ``j``-th longest's index), so
    that each row's cells are contiguous and independent (SIMD across references). ``du``
    / ``du_prev`` hold row ``m``'s local distances at ``offsets[m]`` (``counts[m]`` of them,
    as :func:`pose_distances_rows` writes them); ``scores`` / ``starts`` in the
    references' own order. The same floating-point operations per cell."""
    steps = meta[0]
    cur = steps & 1
    oth = 1 - cur
    inf = np.inf
    n_refs = S.shape[2]
    nmax = counts.shape[0]
    if steps == 0:  # paths from column 0 start at t
        for j in range(n_refs):
            path[oth, 0, j] = t * LENGTH_SPAN
    for m in range(nmax, 0, -1):  # downwards: (a) reads row m-1 of step t-2 in place
        mc = m - 2 if m >= 2 else 0
        c = counts[m - 1]
        o = offsets[m - 1]
        oc = offsets[mc]
        _pose_row(c, S[cur, m], path[cur, m], S[cur, m - 1], path[cur, m - 1],
                  S[oth, m - 1], path[oth, m - 1], S[oth, mc], path[oth, mc],
                  du[o : o + c], du_prev[o : o + c], du[oc : oc + c], m >= 2)  # fmt: skip
    p0 = path[cur, 0]  # (row 0's S stays as reset, or a follower, left it)
    nxt = (t + 1) * LENGTH_SPAN
    for j in range(n_refs):
        p0[j] = nxt
    # the references end on row n (they are longest first: counts fall with m)
    j = 0
    for m in range(nmax, 0, -1):
        while j < counts[m - 1]:
            r = order[j]
            end_s = S[cur, m, j]
            if end_s < inf:
                pk = path[cur, m, j]
                scores[r] = end_s / path_length(pk)
                starts[r] = path_start(pk)
            else:
                scores[r] = inf
                starts[r] = -1
            j += 1
    for u in range(du.shape[0]):
        du_prev[u] = du[u]
    meta[0] = steps + 1


@jit_noalloc
def anchored_dtw(
    poses_m: np.ndarray,
    counts: np.ndarray,
    lengths: np.ndarray,
    window: np.ndarray,
    lo: int,
    hi: int,
    S: np.ndarray,
    d: np.ndarray,
    out: np.ndarray,
) -> None:
    """Whole-span match of pose ``window`` ``(T, D)`` against the ``j``-th longest
    references for ``lo <= j < hi`` (the row layout of :func:`pose_distances_rows`;
    ``lengths[j]`` theirs): symmetric DTW (steps (1, 1) weight 2, (1, 0) and (0, 1)
    weight 1, no slope limit) with both ends anchored, normalised by ``T + N``, so
    ``out[j]`` is the mean RMS distance along the best path, on the scale of the CDP's
    scores. Row by row across references (SIMD), the local distances computed as
    needed. Scratch: ``S (2, Nmax + 1, R)``, ``d (R,)``."""
    n_t = window.shape[0]
    n_dims = poses_m.shape[0]
    inv = 1.0 / max(n_dims, 1)
    inf = np.inf
    nmax = counts.shape[0]
    for j in range(lo, hi):
        S[0, 0, j] = 0.0
        S[1, 0, j] = inf
    for m in range(1, nmax + 1):
        for j in range(lo, min(hi, counts[m - 1])):
            S[0, m, j] = inf
    prev = 0
    for t in range(n_t):
        cur = 1 - prev
        if t == 1:
            for j in range(lo, hi):
                S[cur, 0, j] = inf
        for m in range(1, nmax + 1):
            c = min(hi, counts[m - 1])  # the references at least m long
            if c <= lo:
                break
            n = c - lo  # (views from 0 below: numba then runs the loops in SIMD)
            dm = d[lo:c]
            _squares_row(poses_m, m - 1, lo, c, window[t], dm)
            s_p = S[prev, m, lo:c]
            s_d = S[prev, m - 1, lo:c]
            s_h = S[cur, m - 1, lo:c]
            s_new = S[cur, m, lo:c]
            for j in range(n):
                dd = np.sqrt(dm[j] * inv)
                best = s_d[j] + 2.0 * dd
                v = s_p[j] + dd
                if v < best:
                    best = v
                v = s_h[j] + dd
                if v < best:
                    best = v
                s_new[j] = best
        prev = cur
    for j in range(lo, hi):
        n = lengths[j]
        out[j] = S[prev, n, j] / (n_t + n) if n_t > 0 else inf


@jit_noalloc
def any_match_under(
    S: np.ndarray,
    path: np.ndarray,
    meta: np.ndarray,
    lengths: np.ndarray,
    rank: np.ndarray,
    inv_threshold: np.ndarray,
    among: np.ndarray,
) -> bool:
    """Whether a reference ``r`` with ``among[r]`` has a match at the last step of a pose
    CDP (:func:`pose_cdp_step`'s rows; ``rank[r]`` its column), partial (any cell
    ``1 <= m <= N_r``) or full, with ``S / L`` under its threshold (``S * inv_threshold
    < L``): :func:`~streamrec.kernels.body_cdp.partial_starts`' test, stopping at the first."""
    cur = (meta[0] - 1) & 1
    for r in range(lengths.shape[0]):
        if not among[r]:
            continue
        j = rank[r]
        for m in range(1, lengths[r] + 1):
            s = S[cur, m, j]
            if s < np.inf and s * inv_threshold[r] < path_length(path[cur, m, j]):
                return True
    return False
