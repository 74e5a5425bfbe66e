"""Numba kernel: the warping path of plain DTW between two sequences of vectors.

Local cost is the Euclidean distance; steps are diagonal, down and right (formula 2 of
the paper's DTW, no band). Ties go to the diagonal, then down (``i - 1``), then right.
Checked against ``tests/naive_dtw.py``'s ``warping_path``.
"""

from __future__ import annotations

import numpy as np

from streamrec.kernels.config import jit


@jit
def warping_path(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(L, 2)`` int64 index pairs ``(i, j)`` of the optimal path from ``(0, 0)`` to
    ``(len(a) - 1, len(b) - 1)`` for ``(m, D)`` and ``(n, D)`` float arrays (both
    non-empty), in order."""
    m, n = a.shape[0], b.shape[0]
    acc = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            s = 0.0
            for k in range(a.shape[1]):
                d = a[i, k] - b[j, k]
                s += d * d
            c = np.sqrt(s)
            if i == 0 and j == 0:
                acc[i, j] = c
            elif i == 0:
                acc[i, j] = c + acc[i, j - 1]
            elif j == 0:
                acc[i, j] = c + acc[i - 1, j]
            else:
                best = acc[i - 1, j - 1]
                if acc[i - 1, j] < best:
                    best = acc[i - 1, j]
                if acc[i, j - 1] < best:
                    best = acc[i, j - 1]
                acc[i, j] = c + best
    path = np.empty((m + n - 1, 2), np.int64)
    i, j, k = m - 1, n - 1, 0
    while True:
        path[k, 0] = i
        path[k, 1] = j
        k += 1
        if i == 0 and j == 0:
            break
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            diag, up, left = acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
            if diag <= up and diag <= left:
                i -= 1
                j -= 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
    return path[:k][::-1].copy()
