"""Plain, slow, obviously-correct DTW references (full matrix, pure Python, exact band)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

INF = math.inf


def euclid(p: np.ndarray, q: np.ndarray) -> float:
    return math.sqrt(sum((float(x) - float(y)) ** 2 for x, y in zip(p, q, strict=True)))


def in_band(i: int, j: int, m: int, n: int, band: int | None) -> bool:
    """Cell (i, j) of an m x n matrix (0-based) lies in the slanted Sakoe-Chiba band.

    Stated geometrically, with exact fractions: the band is centred on the line from
    (0, 0) to (m-1, n-1); its half-width, measured along the longer series, is
    ``max(band, slope / 2)`` where ``slope`` (>= 1) is that line's slope in the same units.
    """
    if band is None or m == 1 or n == 1:
        return True
    if n >= m:  # measure along j
        slope = Fraction(n - 1, m - 1)
        return abs(j - i * slope) <= max(Fraction(band), slope / 2)
    slope = Fraction(m - 1, n - 1)
    return abs(i - j * slope) <= max(Fraction(band), slope / 2)


def cost_matrix(
    a: np.ndarray, b: np.ndarray, band: int | None = None, dist=euclid
) -> list[list[float]]:
    """Full accumulated-cost matrix δ of formulas 2-3 (INF outside the band)."""
    m, n = len(a), len(b)
    delta = [[INF] * n for _ in range(m)]
    for i in range(m):
        for j in range(n):
            if not in_band(i, j, m, n, band):
                continue
            c = dist(a[i], b[j])
            if i == 0 and j == 0:
                delta[i][j] = c
                continue
            prev = []
            if i > 0:
                prev.append(delta[i - 1][j])
            if j > 0:
                prev.append(delta[i][j - 1])
            if i > 0 and j > 0:
                prev.append(delta[i - 1][j - 1])
            delta[i][j] = c + min(prev)
    return delta


def dtw(
    a: np.ndarray,
    b: np.ndarray,
    band: int | None = None,
    normalize: bool = False,
    translate: bool = False,
) -> float:
    """The paper's DTW δ(M, N) (formulas 1-4) with the optional extensions."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if translate:
        a = a - a[0]
        b = b - b[0]
    d = cost_matrix(a, b, band)[-1][-1]
    if normalize:
        d /= len(a) + len(b)
    return d


def sqeuclid(p: np.ndarray, q: np.ndarray) -> float:
    return sum((float(x) - float(y)) ** 2 for x, y in zip(p, q, strict=True))


def dtw_sqrt_of_squares(a: np.ndarray, b: np.ndarray) -> float:
    """dtaidistance's default definition (not the paper's): sqrt of the least *sum of squared*
    point distances over warping paths."""
    return math.sqrt(cost_matrix(a, b, None, sqeuclid)[-1][-1])


def all_paths(m: int, n: int, band: int | None = None):
    """Every warping path from (0, 0) to (m-1, n-1) inside the band (tiny sizes only)."""

    def extend(path):
        i, j = path[-1]
        if (i, j) == (m - 1, n - 1):
            yield list(path)
            return
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            ni, nj = i + di, j + dj
            if ni < m and nj < n and in_band(ni, nj, m, n, band):
                path.append((ni, nj))
                yield from extend(path)
                path.pop()

    if in_band(0, 0, m, n, band):
        yield from extend([(0, 0)])


def dtw_by_enumeration(a: np.ndarray, b: np.ndarray, band: int | None = None) -> float:
    """min over all warping paths of the summed point distances (the definition itself)."""
    return min(
        (sum(euclid(a[i], b[j]) for i, j in p) for p in all_paths(len(a), len(b), band)),
        default=INF,
    )


def warping_path(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int]]:
    """The optimal unbanded path by the full matrix (Euclidean cost; ties: diagonal, then
    ``i - 1``, then ``j - 1``), from ``(0, 0)`` to the last cell."""
    m, n = len(a), len(b)
    acc = [[INF] * (n + 1) for _ in range(m + 1)]
    acc[0][0] = 0.0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            c = euclid(a[i - 1], b[j - 1])
            acc[i][j] = c + min(acc[i - 1][j - 1], acc[i - 1][j], acc[i][j - 1])
    i, j, path = m, n, [(m - 1, n - 1)]
    while (i, j) != (1, 1):
        moves = [(acc[i - 1][j - 1], (i - 1, j - 1)), (acc[i - 1][j], (i - 1, j)),
                 (acc[i][j - 1], (i, j - 1))]  # fmt: skip
        best = min(v for v, _ in moves)
        i, j = next(cell for v, cell in moves if v == best)
        path.append((i - 1, j - 1))
    return path[::-1]
