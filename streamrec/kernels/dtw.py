"""Dynamic time warping of 3-D trajectories (paper formulas 1-4), lower bounds and 1-NN search.

All kernels take ``(n, 3)`` float64 C-contiguous arrays (checked by
:mod:`streamrec.stages.distance`, not here) and work with 0-based indices ``i = 0..M-1``
over ``a`` and ``j = 0..N-1`` over ``b``. The paper's DTW (formulas 1-4; the paper is 1-based) is::

    d(i, j)   = || a_i - b_j ||_2                                   (formula 4)
    δ(0, 0)   = d(0, 0)
    δ(i, j)   = d(i, j) + min(δ(i-1, j), δ(i-1, j-1), δ(i, j-1))    (formula 3)
    DTW(a, b) = δ(M-1, N-1)                                         (formula 3)

**Band.** ``band = w >= 0`` restricts the path to a Sakoe-Chiba band around the straight line
joining the corners ``(0, 0)`` and ``(M-1, N-1)`` (the "slanted" band, slope ``(N-1)/(M-1)``).
Cell ``(i, j)`` is inside when::

    2·|j·(M-1) - i·(N-1)|  <=  R,   R = max(2·w·min(M-1, N-1), max(M-1, N-1))

i.e. within ``w`` cells of the line measured along the *longer* series (for ``M == N`` this
is the usual ``|i - j| <= w``), widened where needed to half a slope step (``R >= max(...)``)
so that every row is non-empty and consecutive rows overlap or touch diagonally: the
corner ``(M-1, N-1)`` stays reachable for every ``w >= 0`` and every pair of lengths. The
condition is symmetric under swapping ``a`` and ``b``. ``band < 0`` means no band. Integer
arithmetic only, so the band is exact.

**Early abandoning.** With ``cutoff`` finite, the kernel returns ``+inf`` as soon as the
minimum of a row of ``δ`` exceeds ``cutoff`` (and if the final distance does). Exact: every
path crosses every row and ``δ`` only grows along a path (floating-point addition of a
non-negative number never decreases a value), so the final ``δ`` is at least that row
minimum. The contract is therefore crisp: the result is the distance, bit for bit, if it is
``<= cutoff``, and ``+inf`` otherwise.

**Lower bounds** (valid with and without band, any lengths) are in :func:`lb_kim` and
:func:`lb_keogh`; :func:`lb_dtw` is the one to use.
"""

from __future__ import annotations

import numpy as np

from streamrec.errors import ConfigError
from streamrec.kernels.config import jit, jit_noalloc

#: Lower bounds are multiplied by this before pruning, so that a bound summed in a
#: different order than the DTW recursion can never prune an exact tie by rounding.
LB_SAFETY = 1.0 - 1e-9

#: Relative slack added to a cutoff derived from a length-normalised distance.
_NORM_SLACK = 1.0 + 1e-12

#: Relative slack on the cutoff when abandoning by ``row minimum + tail bound``, per cell
#: of a path (``M + N`` at most), plus a constant: the final distance is summed in another
#: order than that sum, so a tie could differ by one rounding per addition
#: (``LB_SAFETY`` on the tail covers the tail's own rounding).
_TAIL_SLACK_PER_CELL = 4e-16
_TAIL_SLACK = 1e-12


@jit
def band_radius(m: int, n: int, band: int) -> int:
    """``R`` of the band condition ``2·|j·(M-1) - i·(N-1)| <= R`` (``-1`` for no band)."""
    if band < 0:
        return -1
    short = min(m - 1, n - 1)
    long = max(m - 1, n - 1)
    return max(2 * band * short, long)


@jit
def band_row(i: int, m: int, n: int, radius: int) -> tuple[int, int]:
    """First and last column ``(lo, hi)`` of row ``i`` inside the band of radius ``radius``."""
    if radius < 0 or m == 1:
        return 0, n - 1
    num = 2 * i * (n - 1)
    den = 2 * (m - 1)
    lo = -((radius - num) // den)  # ceil((num - radius) / den)
    hi = (num + radius) // den
    if lo < 0:
        lo = 0
    if hi > n - 1:
        hi = n - 1
    return lo, hi


@jit
def dtw_kernel(
    a: np.ndarray,
    b: np.ndarray,
    band: int,
    cutoff: float,
    row: np.ndarray,
    tail: np.ndarray | None = None,
) -> float:
    """The paper's DTW ``δ(M-1, N-1)`` (formulas 1-4) in one rolling row.

    ``row`` is a scratch buffer of at least ``N`` float64 (overwritten). ``band < 0``: no
    band; ``cutoff``: the distance if it is ``<= cutoff``, else ``+inf``, abandoning as soon
    as a row minimum exceeds it (``np.inf`` disables). ``tail`` (optional, length >= M):
    ``tail[i]`` a lower bound of what rows ``i+1..M-1`` add to any path (see
    :func:`tail_bounds`); it abandons once ``row minimum + tail[i]`` exceeds the cutoff
    (with a slack that grows with ``M + N``, so rounding never abandons an exact tie).
    Recurrence ``δ(i, j) = ||a_i - b_j|| + min(δ(i-1, j), δ(i-1, j-1), δ(i, j-1))``, with
    ``δ(-1, -1) = 0`` and every other out-of-matrix or out-of-band cell ``+inf``.
    """
    m = a.shape[0]
    n = b.shape[0]
    inf = np.inf
    radius = band_radius(m, n, band)
    tail_cutoff = cutoff * (1.0 + _TAIL_SLACK + _TAIL_SLACK_PER_CELL * (m + n))
    for j in range(n):
        row[j] = inf
    prev_lo = 0
    for i in range(m):
        lo, hi = band_row(i, m, n, radius)
        a0 = a[i, 0]
        a1 = a[i, 1]
        a2 = a[i, 2]
        # ``diag`` is δ(i-1, lo-1): the virtual δ(-1, -1) = 0 on the first row; on later
        # rows row[lo-1] still holds δ(i-1, lo-1) only if lo-1 was inside row i-1's band.
        if i == 0:
            diag = 0.0
        elif lo > prev_lo:
            diag = row[lo - 1]
        else:
            diag = inf
        left = inf
        row_min = inf
        for j in range(lo, hi + 1):
            up = row[j]
            d0 = a0 - b[j, 0]
            d1 = a1 - b[j, 1]
            d2 = a2 - b[j, 2]
            best = diag if diag < up else up
            if left < best:
                best = left
            value = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + best
            row[j] = value
            diag = up
            left = value
            if value < row_min:
                row_min = value
        if row_min > cutoff:
            return inf
        if tail is not None and row_min + tail[i] > tail_cutoff:
            return inf
        prev_lo = lo
    if row[n - 1] > cutoff:
        return inf
    return row[n - 1]


def dtw_distance(a: np.ndarray, b: np.ndarray, band: int = -1, cutoff: float = np.inf) -> float:
    """:func:`dtw_kernel` with a fresh row buffer: the paper's ``DTW(a, b)`` (formula 3).

    Plain Python (the kernels themselves never allocate)."""
    return float(dtw_kernel(a, b, band, cutoff, np.empty(b.shape[0])))


@jit
def point_distance(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """``d(i, j) = ||a_i - b_j||_2`` (formula 4)."""
    d0 = a[i, 0] - b[j, 0]
    d1 = a[i, 1] - b[j, 1]
    d2 = a[i, 2] - b[j, 2]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@jit
def box_distance(
    x0: float,
    x1: float,
    x2: float,
    lo0: float,
    lo1: float,
    lo2: float,
    hi0: float,
    hi1: float,
    hi2: float,
) -> float:
    """Euclidean distance from point ``x`` to the axis-aligned box ``[lo, hi]`` (0 inside)."""
    # Branch-free: at most one of the two terms of each axis is non-zero since lo <= hi.
    e0 = max(lo0 - x0, 0.0) + max(x0 - hi0, 0.0)
    e1 = max(lo1 - x1, 0.0) + max(x1 - hi1, 0.0)
    e2 = max(lo2 - x2, 0.0) + max(x2 - hi2, 0.0)
    return np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@jit
def bounding_box(b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Write the per-axis minimum and maximum of the points of ``b`` into ``lo`` and ``hi``."""
    for k in range(3):
        lo[k] = b[0, k]
        hi[k] = b[0, k]
    for j in range(1, b.shape[0]):
        for k in range(3):
            v = b[j, k]
            if v < lo[k]:
                lo[k] = v
            if v > hi[k]:
                hi[k] = v


@jit
def box_of(b: np.ndarray, j0: int, j1: int) -> tuple[float, float, float, float, float, float]:
    """Bounding box ``(lo0, lo1, lo2, hi0, hi1, hi2)`` of the points ``b[j0..j1]`` (inclusive)."""
    lo0 = hi0 = b[j0, 0]
    lo1 = hi1 = b[j0, 1]
    lo2 = hi2 = b[j0, 2]
    for j in range(j0 + 1, j1 + 1):
        v0 = b[j, 0]
        v1 = b[j, 1]
        v2 = b[j, 2]
        lo0 = min(lo0, v0)
        hi0 = max(hi0, v0)
        lo1 = min(lo1, v1)
        hi1 = max(hi1, v1)
        lo2 = min(lo2, v2)
        hi2 = max(hi2, v2)
    return lo0, lo1, lo2, hi0, hi1, hi2


@jit
def lb_kim(a: np.ndarray, b: np.ndarray) -> float:
    """LB_Kim endpoints bound: ``d(0, 0) + d(M-1, N-1)`` (just ``d(0, 0)`` when M = N = 1).

    Valid because every warping path starts in cell ``(0, 0)`` and ends in ``(M-1, N-1)``
    (formula 3), these are two distinct cells of the path unless M = N = 1, and every cell
    adds a non-negative ``d``. O(1).
    """
    m = a.shape[0]
    n = b.shape[0]
    lb = point_distance(a, 0, b, 0)
    if m > 1 or n > 1:
        lb += point_distance(a, m - 1, b, n - 1)
    return lb


@jit
def _lb_rows_box(
    a: np.ndarray,
    b: np.ndarray,
    lo0: float,
    lo1: float,
    lo2: float,
    hi0: float,
    hi1: float,
    hi2: float,
    limit: float = np.inf,
) -> float:
    """:func:`lb_keogh` without band, given the bounding box ``[lo, hi]`` of ``b``. O(M).

    LB_Kim's corner cells plus each middle row's distance to the box. With ``limit`` it
    is abandoned as soon as the sum exceeds it, returning the partial sum (already
    ``> limit``): a partial sum is a lower bound too."""
    lb = lb_kim(a, b)
    for i in range(1, a.shape[0] - 1):
        if lb > limit:
            return lb
        lb += box_distance(a[i, 0], a[i, 1], a[i, 2], lo0, lo1, lo2, hi0, hi1, hi2)
    return lb


@jit
def lb_keogh(a: np.ndarray, b: np.ndarray, band: int = -1) -> float:
    """LB_Keogh-style bound over the rows of ``a``, tightened with LB_Kim's endpoints.

    ``LB = d(0, 0) + Σ_{0<i<M-1} dist(a_i, E_i) + d(M-1, N-1)`` where ``E_i`` is the bounding
    box of ``b[lo_i..hi_i]``, the columns of row ``i`` inside the band (all of ``b`` without
    band). For M = 1 it is ``d(0, 0) + d(0, N-1)`` (``d(0, 0)`` if N = 1).

    Validity: a warping path visits at least one cell in every row (steps move ``i`` by at
    most one), the rows are disjoint sets of cells and every ``d >= 0``. Row 0 contains the
    path's first cell ``(0, 0)`` and row ``M-1`` its last ``(M-1, N-1)``; for any other row
    the path's cell ``(i, j)`` has ``j`` in ``[lo_i, hi_i]`` and ``d(i, j) >= dist(a_i, E_i)``
    because ``b_j`` lies in the box. Summing over rows gives ``LB <= DTW`` (formula 3). It
    dominates :func:`lb_kim` (which it contains). Cost O(M) without band, O(cells in band)
    with it.
    """
    m = a.shape[0]
    n = b.shape[0]
    radius = band_radius(m, n, band)
    if radius < 0 or m <= 2:
        lo0, lo1, lo2, hi0, hi1, hi2 = box_of(b, 0, n - 1)
        return _lb_rows_box(a, b, lo0, lo1, lo2, hi0, hi1, hi2)
    lb = point_distance(a, 0, b, 0) + point_distance(a, m - 1, b, n - 1)
    for i in range(1, m - 1):
        j0, j1 = band_row(i, m, n, radius)
        lo0, lo1, lo2, hi0, hi1, hi2 = box_of(b, j0, j1)
        lb += box_distance(a[i, 0], a[i, 1], a[i, 2], lo0, lo1, lo2, hi0, hi1, hi2)
    return lb


@jit
def lb_dtw(a: np.ndarray, b: np.ndarray, band: int = -1) -> float:
    """``max(lb_keogh(a, b), lb_keogh(b, a))``: rows of ``a`` against ``b``'s envelope and
    columns of ``b`` against ``a``'s (the band condition is symmetric, so the same band)."""
    return max(lb_keogh(a, b, band), lb_keogh(b, a, band))


#: Runs of the query's middle rows in the row-group bound of :func:`nn_pruned` (O(runs)
#: per candidate, against O(M) for the rows bound).
QUERY_GROUPS = 4


@jit
def query_groups(a: np.ndarray, groups: np.ndarray) -> int:
    """Split the middle rows ``1..M-2`` of ``a`` into up to ``len(groups)`` runs of
    consecutive rows; ``groups[g] = (lo0, lo1, lo2, hi0, hi1, hi2, rows)`` is run ``g``'s
    bounding box and row count. Returns the number of runs."""
    middle = a.shape[0] - 2
    count = min(groups.shape[0], max(middle, 0))
    for g in range(count):
        i0 = 1 + (g * middle) // count
        i1 = (g + 1) * middle // count  # inclusive: rows i0..i1
        lo0, lo1, lo2, hi0, hi1, hi2 = box_of(a, i0, i1)
        groups[g, 0] = lo0
        groups[g, 1] = lo1
        groups[g, 2] = lo2
        groups[g, 3] = hi0
        groups[g, 4] = hi1
        groups[g, 5] = hi2
        groups[g, 6] = i1 - i0 + 1
    return count


@jit
def _lb_groups_box(
    groups: np.ndarray,
    count: int,
    lo0: float,
    lo1: float,
    lo2: float,
    hi0: float,
    hi1: float,
    hi2: float,
) -> float:
    """``Σ_g rows_g · dist(box_g, [lo, hi])``: each middle row of the query lies in its
    run's box, so its distance to the candidate's box is at least the boxes' distance (a
    weaker, O(groups) form of the rows bound of :func:`_lb_rows_box`)."""
    lb = 0.0
    for g in range(count):
        e0 = max(groups[g, 0] - hi0, 0.0) + max(lo0 - groups[g, 3], 0.0)
        e1 = max(groups[g, 1] - hi1, 0.0) + max(lo1 - groups[g, 4], 0.0)
        e2 = max(groups[g, 2] - hi2, 0.0) + max(lo2 - groups[g, 5], 0.0)
        lb += groups[g, 6] * np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    return lb


@jit
def tail_bounds(
    a: np.ndarray,
    b: np.ndarray,
    lo0: float,
    lo1: float,
    lo2: float,
    hi0: float,
    hi1: float,
    hi2: float,
    tail: np.ndarray,
) -> None:
    """``tail[i]``: a lower bound of the cost rows ``i+1..M-1`` of ``a`` add to any warping
    path against ``b`` (bounding box ``[lo, hi]``), times :data:`LB_SAFETY`.

    Every path visits every row; a middle row costs at least its point's distance to the
    box, the last row at least ``d(M-1, N-1)`` (the path's last cell). ``tail[M-1] = 0``.
    """
    m = a.shape[0]
    n = b.shape[0]
    tail[m - 1] = 0.0
    if m == 1:
        return
    acc = point_distance(a, m - 1, b, n - 1)
    for i in range(m - 2, -1, -1):
        tail[i] = acc * LB_SAFETY
        if i > 0:
            acc += box_distance(a[i, 0], a[i, 1], a[i, 2], lo0, lo1, lo2, hi0, hi1, hi2)


def nn_workspace(
    offsets: np.ndarray, query_length: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch buffers ``(keys, order, row, tail, groups)`` for :func:`nn_brute` /
    :func:`nn_pruned` over the candidates described by ``offsets``, for queries of up to
    ``query_length`` points (plain Python; reuse them across queries)."""
    k = max(int(offsets.shape[0]) - 1, 0)
    longest = int(np.max(np.diff(offsets))) if k else 1
    return (
        np.empty(k),
        np.empty(k, dtype=np.int64),
        np.empty(max(longest, 1)),
        np.empty(max(query_length, 1)),
        np.empty((QUERY_GROUPS, 7)),
    )


@jit
def nn_brute(
    query: np.ndarray,
    data: np.ndarray,
    offsets: np.ndarray,
    band: int,
    normalize: bool,
    row: np.ndarray,
) -> tuple[int, float]:
    """Nearest candidate by full DTW against every one. Ties: lowest index.

    Candidate ``c`` is ``data[offsets[c]:offsets[c+1]]``; ``row`` holds at least the longest
    candidate's length. With ``normalize`` the distance is ``δ(M-1, N-1) / (M + N)``.
    Returns ``(index, distance)``.
    """
    k = offsets.shape[0] - 1
    m = query.shape[0]
    best = np.inf
    best_idx = -1
    for c in range(k):
        b = data[offsets[c] : offsets[c + 1]]
        d = dtw_kernel(query, b, band, np.inf, row)
        if normalize:
            d = d / (m + b.shape[0])
        if d < best or best_idx < 0:
            best = d
            best_idx = c
    return best_idx, best


@jit
def _before(keys: np.ndarray, x: int, y: int) -> bool:
    """Sort order of candidates: by key, then by index."""
    return keys[x] < keys[y] or (keys[x] == keys[y] and x < y)


@jit
def argsort_into(keys: np.ndarray, order: np.ndarray) -> None:
    """Write into ``order`` the indices ``0..K-1`` sorted by ``(keys[c], c)``: heapsort, in
    place, O(K log K), no allocation."""
    k = keys.shape[0]
    for c in range(k):
        order[c] = c
    _sort_given(keys, order, k)


@jit
def _sort_given(keys: np.ndarray, order: np.ndarray, size: int) -> None:
    """Heapsort the candidate indices already in ``order[:size]`` by ``(keys[c], c)``."""
    for root in range(size // 2 - 1, -1, -1):
        _sift_down(keys, order, root, size)
    for end in range(size - 1, 0, -1):
        top = order[0]
        order[0] = order[end]
        order[end] = top
        _sift_down(keys, order, 0, end)


@jit
def _sift_down(keys: np.ndarray, order: np.ndarray, root: int, size: int) -> None:
    while True:
        child = 2 * root + 1
        if child >= size:
            return
        if child + 1 < size and _before(keys, order[child], order[child + 1]):
            child += 1
        if not _before(keys, order[root], order[child]):
            return
        tmp = order[root]
        order[root] = order[child]
        order[child] = tmp
        root = child


@jit_noalloc
def nn_pruned(
    query: np.ndarray,
    data: np.ndarray,
    offsets: np.ndarray,
    box_lo: np.ndarray,
    box_hi: np.ndarray,
    band: int,
    normalize: bool,
    keys: np.ndarray,
    order: np.ndarray,
    row: np.ndarray,
    tail: np.ndarray,
    groups: np.ndarray,
    stats: np.ndarray,
) -> tuple[int, float]:
    """Same answer as :func:`nn_brute`, with lower bounds and early abandoning.

    ``box_lo[c]`` / ``box_hi[c]`` are the bounding boxes of the candidates; ``keys``,
    ``order`` (length K), ``row``, ``tail`` and ``groups`` are scratch (see
    :func:`nn_workspace`). Bounds use global boxes (valid with a band too, since a band
    only removes paths). A cascade, cheapest first:

    1. every candidate gets LB_Kim (its two corner cells, O(1)); the candidate of least
       LB_Kim is compared in full first, giving a tight cutoff at once;
    2. a candidate whose LB_Kim does not exceed it gets LB_Kim plus the query's
       :data:`QUERY_GROUPS` runs of middle rows against its box (O(runs)), then, if still
       within, the rows bound ``lb_keogh(query, c)`` (each middle row against its box,
       O(M)), abandoned once above the cutoff; the candidates still within are sorted
       and visited in increasing bound, stopping at the first bound above the best
       distance so far;
    3. before its DTW, a visited candidate is skipped if the reverse bound
       ``lb_keogh(c, query)`` (its rows against the query's box, O(N)) exceeds the best;
    4. the DTW runs with ``cutoff`` = best so far and :func:`tail_bounds` (it abandons
       once the row minimum plus what the remaining rows must add is above the cutoff);
       it abandons only if strictly worse, so ties still reach the lowest-index rule.

    Bounds are scaled by :data:`LB_SAFETY` so rounding never prunes an exact tie. ``stats``
    (int64, length 3) receives: DTWs started, DTWs abandoned, candidates never started.
    """
    k = offsets.shape[0] - 1
    m = query.shape[0]
    if tail.shape[0] < m or groups.shape[1] != 7 or keys.shape[0] < k or order.shape[0] < k:
        raise ConfigError("nn_pruned: scratch buffers too small (see nn_workspace)")
    if k == 0:
        stats[0] = 0
        stats[1] = 0
        stats[2] = 0
        return -1, np.inf
    qlo0, qlo1, qlo2, qhi0, qhi1, qhi2 = box_of(query, 0, m - 1)
    # 1. LB_Kim (the two corner cells) of every candidate, O(1); the candidate of least
    #    bound is compared in full first, so its distance is a cutoff at once
    c0 = 0
    least = np.inf
    last_n = -1
    scale = 1.0  # a raw bound times ``scale`` compares with distances
    for c in range(k):
        start = offsets[c]
        n = offsets[c + 1] - start
        if n != last_n:  # lengths repeat: one division per new length
            last_n = n
            scale = LB_SAFETY / (m + n) if normalize else LB_SAFETY
        lb = point_distance(query, 0, data, start)
        if m > 1 or n > 1:
            lb += point_distance(query, m - 1, data, start + n - 1)
        keys[c] = lb  # raw, unscaled
        if lb * scale < least:
            least = lb * scale
            c0 = c
    b0 = data[offsets[c0] : offsets[c0 + 1]]
    best = dtw_kernel(query, b0, band, np.inf, row)
    if normalize:
        best = best / (m + b0.shape[0])
    best_idx = c0
    started = 1
    abandoned = 0
    # 2. a candidate whose corner bound does not exceed it gets, cheapest first: the
    #    query's row runs against its box (O(groups)), then each middle row against its
    #    box (O(M), abandoned once above the cutoff); those still within are kept
    n_groups = query_groups(query, groups)
    n_sel = 0
    last_n = -1
    for c in range(k):
        start = offsets[c]
        n = offsets[c + 1] - start
        if n != last_n:
            last_n = n
            scale = LB_SAFETY / (m + n) if normalize else LB_SAFETY
        if c == c0 or keys[c] * scale > best:
            continue
        lo0 = box_lo[c, 0]
        lo1 = box_lo[c, 1]
        lo2 = box_lo[c, 2]
        hi0 = box_hi[c, 0]
        hi1 = box_hi[c, 1]
        hi2 = box_hi[c, 2]
        lb = keys[c] + _lb_groups_box(groups, n_groups, lo0, lo1, lo2, hi0, hi1, hi2)
        if lb * scale > best:
            continue
        b = data[start : start + n]
        limit = best * _NORM_SLACK / scale
        lb = _lb_rows_box(query, b, lo0, lo1, lo2, hi0, hi1, hi2, limit) * scale
        if lb <= best:
            keys[c] = lb
            order[n_sel] = c
            n_sel += 1
    _sort_given(keys, order, n_sel)
    for pos in range(n_sel):
        c = order[pos]
        if keys[c] > best:
            break
        b = data[offsets[c] : offsets[c + 1]]
        n = b.shape[0]
        if best < np.inf:
            lb = _lb_rows_box(b, query, qlo0, qlo1, qlo2, qhi0, qhi1, qhi2) * LB_SAFETY
            if normalize:
                lb = lb / (m + n)
            if lb > best:
                continue
        cutoff = best * (m + n) * _NORM_SLACK if normalize else best
        tail_bounds(
            query,
            b,
            box_lo[c, 0],
            box_lo[c, 1],
            box_lo[c, 2],
            box_hi[c, 0],
            box_hi[c, 1],
            box_hi[c, 2],
            tail,
        )
        d = dtw_kernel(query, b, band, cutoff, row, tail)
        started += 1
        if d == np.inf:
            abandoned += 1
            continue
        if normalize:
            d = d / (m + n)
        if d < best or (d == best and c < best_idx) or best_idx < 0:
            best = d
            best_idx = c
    stats[0] = started
    stats[1] = abandoned
    stats[2] = k - started
    return best_idx, best
