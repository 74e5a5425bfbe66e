"""The segment decoder's kernel: one step of a one-pass dynamic programme over every
reference at once, with a filler (connected-word recognition, as speech recognizers
spot keywords among other speech; :class:`~streamrec.spotting.body.decoder.SegmentDecoder`).

The stream is explained as a sequence of *segments* (a reference matched whole, both
ends fixed) and *filler* steps (movement no reference explains, and rest). ``B[t]`` is
the least cost of explaining steps ``0..t-1``. Cell ``(m, r)`` holds the least cost of
explaining the steps so far with a path that ends inside reference ``r`` at its state
``m``: a best path to some ``B[s]``, then states ``0..m`` of ``r`` over steps
``s..t`` (``start = s``). With ``d(t, m)`` the local distance (the RMS pose difference,
:func:`~streamrec.kernels.pose_cdp.pose_distances_rows`, times the reference's weight) the
recurrence of one input
step is, per reference (input-synchronous: every step costs its distance once)::

    G_t(m) = d(t, m) + min( G_{t-1}(m) + hold,         the state held one more step
                                                       (not the last: a segment ends there)
                            G_{t-1}(m-1),              one state on
                            G_{t-1}(m-2) + skip )      a state skipped
    G_{t-1}(-1) = B[t],  G_{t-1}(-2) = inf            (a segment starts at t: from B)

a path longer than ``stretch`` times the reference is dropped, and the reference's last
state exits to ``B`` if the path is at least ``1 / stretch`` times its length::

    B[t+1] = min( B[t] + fill_t,  min_r G_t(N_r - 1) + segment )

The state is stored by rows, as the pose CDP's (:mod:`streamrec.kernels.pose_cdp`): ``G``
and ``S`` ``(Nmax, R)``, row ``m`` holding state ``m`` of the ``j``-th longest reference
in column ``j`` (``counts[m]`` of them), so a row runs across references in SIMD.
Checked against the plain recurrence of ``tests/naive_onepass``.
"""

from __future__ import annotations

import numpy as np

from streamrec.kernels.config import jit_noalloc, jit_noalloc_inline
from streamrec.kernels.pose_cdp import pose_distances_rows


@jit_noalloc_inline
def _cells(lo: int, hi: int, can_hold: bool, gm: np.ndarray, sm: np.ndarray, g1: np.ndarray,
           s1: np.ndarray, g2: np.ndarray, s2: np.ndarray, dm: np.ndarray,
           weights: np.ndarray, lengths: np.ndarray, t: int, hold: float, skip: float,
           stretch: float) -> None:  # fmt: skip
    """Cells ``lo..hi`` of a row ``m >= 2`` (``g1`` / ``s1`` row ``m - 1``, ``g2`` / ``s2``
    row ``m - 2``, still of step t-1), ``can_hold``: their state is not the last. No
    branch but the selects (a decoder step 10-15 % faster than with the row's tests
    inside the loop)."""
    inf = np.inf
    for j in range(lo, hi):
        best = gm[j] + hold if can_hold else inf
        start = sm[j]
        v = g1[j]
        if v < best:
            best = v
            start = s1[j]
        v = g2[j] + skip
        if v < best:
            best = v
            start = s2[j]
        if t - start + 1 > stretch * lengths[j]:  # (an infinite cell stays so)
            best = inf
        gm[j] = best + dm[j] * weights[j]
        sm[j] = start


@jit_noalloc_inline
def _rows(du: np.ndarray, counts: np.ndarray, offsets: np.ndarray, lengths: np.ndarray,
          weights: np.ndarray, G: np.ndarray, S: np.ndarray, b_prev: float, t: int,
          hold: float, skip: float, stretch: float, below: int = 0,
          above: int = -1) -> None:  # fmt: skip
    """The cells' recurrence of step ``t``, in place (row by row, downwards: rows m-1,
    m-2 still hold step t-1), for rows ``below <= m < above`` (``above`` -1: every row
    from ``below``; rows above ``above`` done first, rows below after). In row ``m`` the
    columns ``j < counts[m + 1]`` are of references longer than ``m + 1`` (their state
    ``m`` may be held); the rest end there (the last state is never held: a segment ends
    when its path reaches it)."""
    inf = np.inf
    nmax = counts.shape[0]
    top = nmax if above < 0 else min(above, nmax)
    for m in range(top - 1, max(below, 2) - 1, -1):
        c = counts[m]
        longer = counts[m + 1] if m + 1 < nmax else 0
        dm = du[offsets[m] : offsets[m] + c]
        gm, sm, g1, s1, g2, s2 = G[m], S[m], G[m - 1], S[m - 1], G[m - 2], S[m - 2]
        _cells(0, longer, True, gm, sm, g1, s1, g2, s2, dm, weights, lengths, t, hold, skip,
               stretch)  # fmt: skip
        _cells(longer, c, False, gm, sm, g1, s1, g2, s2, dm, weights, lengths, t, hold, skip,
               stretch)  # fmt: skip
    for m in range(min(1, top - 1), below - 1, -1):  # rows 1 and 0: a segment starts from B
        c = counts[m]
        o = offsets[m]
        g = G[m]
        s = S[m]
        for j in range(c):
            best = g[j] + hold if m < lengths[j] - 1 else inf
            start = s[j]
            if m == 1:
                v = G[0, j]
                if v < best:
                    best = v
                    start = S[0, j]
                v = b_prev + skip
            else:
                v = b_prev
            if v < best:
                best = v
                start = t
            if t - start + 1 > stretch * lengths[j]:
                best = inf
            g[j] = best + du[o + j] * weights[j]
            s[j] = start


@jit_noalloc_inline
def _exit(G: np.ndarray, S: np.ndarray, lengths: np.ndarray, j: int, t: int, segment: float,
          stretch: float) -> float:  # fmt: skip
    """The cost of a segment of the ``j``-th longest reference ending at ``t`` (``inf``:
    none: not at its last state, or shorter than ``1 / stretch`` of it)."""
    n = lengths[j]
    cost = G[n - 1, j]
    if cost < np.inf and t - S[n - 1, j] + 1 >= n / stretch:
        return cost + segment
    return np.inf


@jit_noalloc_inline
def _least(G: np.ndarray, S: np.ndarray, counts: np.ndarray, t: int, out: np.ndarray) -> None:
    """``out[3:7]``: the least cell's cost, start, column and row (``inf``, ``t + 1``, -1,
    -1 where no cell is finite)."""
    least = np.inf
    least_start = t + 1
    least_col = -1
    least_row = -1
    for m in range(counts.shape[0]):
        for j in range(counts[m]):
            if G[m, j] < least:
                least = G[m, j]
                least_start = S[m, j]
                least_col = j
                least_row = m
    out[3] = least
    out[4] = least_start
    out[5] = least_col
    out[6] = least_row


@jit_noalloc
def decode_rows(
    du: np.ndarray,
    counts: np.ndarray,
    offsets: np.ndarray,
    rank: np.ndarray,
    lengths: np.ndarray,
    weights: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    b_prev: float,
    t: int,
    fill: float,
    segment: float,
    hold: float,
    skip: float,
    stretch: float,
    out: np.ndarray,
    split: int = 0,
    upper: bool = False,
) -> None:
    """Step ``t`` of the local distances ``du`` (:func:`onepass_step`, without its
    per-reference exits; the same ``out``): the decoder's step once the distances of its
    pose are known. In two calls where ``split`` > 0: ``upper`` the rows from ``split``
    up, then the rest and the step's ends (``out``)."""
    if split > 0 and upper:
        _rows(du, counts, offsets, lengths, weights, G, S, b_prev, t, hold, skip, stretch,
              split)  # fmt: skip
        return
    _rows(du, counts, offsets, lengths, weights, G, S, b_prev, t, hold, skip, stretch, 0,
          split if split > 0 else -1)  # fmt: skip
    b_new = b_prev + fill
    best_ref = -1
    best_start = t
    for r in range(rank.shape[0]):
        j = rank[r]
        cost = _exit(G, S, lengths, j, t, segment, stretch)
        if cost < b_new:
            b_new = cost
            best_ref = r
            best_start = S[lengths[j] - 1, j]
    _least(G, S, counts, t, out)
    out[0] = b_new
    out[1] = best_ref
    out[2] = best_start


@jit_noalloc
def onepass_step(
    du: np.ndarray,
    counts: np.ndarray,
    offsets: np.ndarray,
    rank: np.ndarray,
    lengths: np.ndarray,
    weights: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    b_prev: float,
    t: int,
    fill: float,
    segment: float,
    hold: float,
    skip: float,
    stretch: float,
    exits: np.ndarray,
    exit_starts: np.ndarray,
    out: np.ndarray,
) -> None:  # (out[5] is the least cell's column: order[out[5]] its reference)
    """Step ``t`` (module docstring). ``du`` holds the local distances of row ``m`` at
    ``offsets[m]`` (as :func:`~streamrec.kernels.pose_cdp.pose_distances_rows` writes
    them); ``lengths[j]`` is the ``j``-th longest reference's length and ``weights[j]``
    what its local distances are multiplied by, ``rank[r]`` the column of reference
    ``r``. Writes, per reference in its own order (ties go to the filler, then to the
    first reference), the cost of a segment of it ending here (``exits``, ``inf``: none)
    and its start (``exit_starts``), and ``out`` = ``(B[t+1], reference of the best exit
    (-1: the filler), its start, the least cell cost, that cell's start, its column, its
    row)`` (no finite cell: ``inf``, ``t + 1``, -1, -1)."""
    decode_rows(du, counts, offsets, rank, lengths, weights, G, S, b_prev, t, fill, segment,
                hold, skip, stretch, out)  # fmt: skip
    for r in range(rank.shape[0]):
        j = rank[r]
        exits[r] = _exit(G, S, lengths, j, t, segment, stretch)
        exit_starts[r] = S[lengths[j] - 1, j]


@jit_noalloc
def decode_step(
    poses_m: np.ndarray,
    counts: np.ndarray,
    offsets: np.ndarray,
    rank: np.ndarray,
    lengths: np.ndarray,
    weights: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    x: np.ndarray,
    du: np.ndarray,
    b_prev: float,
    t: int,
    fill: float,
    segment: float,
    hold: float,
    skip: float,
    stretch: float,
    out: np.ndarray,
) -> None:
    """:func:`decode_rows` of pose ``x`` in one call, as the decoder runs it: the local
    distances to the references' states (``poses_m``, the pose CDP's row layout) into
    ``du``, then the step."""
    pose_distances_rows(poses_m, counts, offsets, x, du)
    decode_rows(du, counts, offsets, rank, lengths, weights, G, S, b_prev, t, fill, segment,
                hold, skip, stretch, out)  # fmt: skip
