"""Continuous DP over symbol strings (paper formulas 7-11, ALGORITHM.md §4), many references.

Input symbols ``x_1, x_2, ...`` (integers); reference ``r_1..r_N``. In the paper's 1-based
indexing::

    d(t, m) = 0 if x_t == r_m else 1                                    (formula 11)
    S(t, 0) = 0, L(t, 0) = 0                    for every t >= 0 (virtual column)
    S(t, m) = +inf                              for t <= 0, m >= 1
    S(t, m) = min of                                                    (formulas 7, 9)
      (a) S(t-2, m-1) + 2·d(t-1, m) + d(t, m)     L(t-2, m-1) + 3      (needs t >= 2)
      (b) S(t-1, m-1) + 2·d(t, m)                 L(t-1, m-1) + 2
      (c) S(t-1, m-2) + 2·d(t, m-1) + d(t, m)     L(t-1, m-2) + 3      (needs m >= 2)
    A(t) = S(t, N) / L(t, N)                                            (formula 8)

The branch of least ``S`` wins, ties go to (a), then (b), then (c); ``L`` and the start
follow the chosen branch.

**t <= 0.** Branch (a) reads the input symbol ``x_{t-1}``, which does not exist at
``t = 1``; so the virtual column exists for ``t >= 0`` only (``S(-1, 0)`` is not a cell),
i.e. (a) is only taken from ``t >= 2``. Every path then starts in a cell ``(t0, 0)`` with
``t0 >= 0`` and all later cells have ``t >= 1``, consistent with ``S = +inf`` for ``t <= 0``.

**Start.** The start of a match is the index of the first input symbol the path matches:
if the path leaves column 0 from cell ``(t0, 0)``, the first symbol it reads is
``x_{t0+1}`` (branch (a) from ``(t-2, 0)`` reads ``x_{t-1}`` and ``x_t``; (b) and (c) from
``(t-1, 0)`` read ``x_t``), so in 1-based terms the start is ``t0 + 1`` and in the
**0-based stream indices used by the kernels it is ``t0``**. It is carried along the
chosen branches, one value per cell. A reference ending at input index ``t`` with start
``s`` spans input symbols ``s..t`` inclusive.

State (preallocated, updated in place, nothing allocated per step): for ``R`` references
of length up to ``Nmax``, ``S`` float64, ``L`` int64 and ``start`` int64 arrays of shape
``(2, R, Nmax + 1)`` hold the last two input columns (cells ``m = 0..N_r``; the parity of
the step count says which slot is which), and ``meta`` int64 ``(2,)`` holds the previous
input symbol and the number of steps since reset. References are packed into an
``(R, Nmax)`` int64 array with their lengths.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels.config import jit


@jit
def cdp_reset(S: np.ndarray, L: np.ndarray, start: np.ndarray, meta: np.ndarray) -> None:
    """Initial conditions: column 0 is ``S = 0, L = 0``; every other cell ``S = +inf``."""
    S[:, :, :] = np.inf
    S[:, :, 0] = 0.0
    L[:, :, :] = 0
    start[:, :, :] = -1
    meta[0] = 0
    meta[1] = 0


@jit
def cdp_step(
    refs: np.ndarray,
    lengths: np.ndarray,
    S: np.ndarray,
    L: np.ndarray,
    start: np.ndarray,
    meta: np.ndarray,
    symbol: int,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """Consume input symbol ``x_t`` (0-based stream index ``t``): one column of formulas 7-11.

    Writes ``scores[r] = A_r(t) = S(t, N_r) / L(t, N_r)`` (formula 8; ``+inf`` if no path)
    and ``starts[r]`` (0-based index of the first matched symbol; ``-1`` if no path).
    """
    steps = meta[1]
    has_prev = steps > 0
    prev = meta[0]
    cur = steps & 1  # holds column t-2, overwritten with column t
    oth = 1 - cur  # holds column t-1
    inf = np.inf
    for r in range(refs.shape[0]):
        n = lengths[r]
        for m in range(n, 0, -1):
            rm = refs[r, m - 1]
            d_t = 0.0 if symbol == rm else 1.0
            best = inf
            best_l = 0
            best_s = -1
            # (a) from (t-2, m-1): reads x_{t-1} and x_t against r_m.
            if has_prev:
                s_a = S[cur, r, m - 1]
                if s_a < inf:
                    d_prev = 0.0 if prev == rm else 1.0
                    best = s_a + 2.0 * d_prev + d_t
                    best_l = L[cur, r, m - 1] + 3
                    best_s = t - 1 if m == 1 else start[cur, r, m - 1]
            # (b) from (t-1, m-1): reads x_t against r_m, weight 2.
            s_b = S[oth, r, m - 1] + 2.0 * d_t
            if s_b < best:
                best = s_b
                best_l = L[oth, r, m - 1] + 2
                best_s = t if m == 1 else start[oth, r, m - 1]
            # (c) from (t-1, m-2): reads x_t against r_{m-1} and r_m.
            if m >= 2:
                d_skip = 0.0 if symbol == refs[r, m - 2] else 1.0
                s_c = S[oth, r, m - 2] + 2.0 * d_skip + d_t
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
    meta[0] = symbol
    meta[1] = steps + 1


@jit
def cdp_block(
    refs: np.ndarray,
    lengths: np.ndarray,
    S: np.ndarray,
    L: np.ndarray,
    start: np.ndarray,
    meta: np.ndarray,
    symbols: np.ndarray,
    t0: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """:func:`cdp_step` on ``symbols[k]`` at stream index ``t0 + k`` for every ``k``, continuing
    from the given state; row ``k`` of ``scores`` / ``starts`` (``(T, R)``) gets step ``k``'s
    output. Identical to calling the step repeatedly (it does exactly that)."""
    for k in range(symbols.shape[0]):
        cdp_step(refs, lengths, S, L, start, meta, symbols[k], t0 + k, scores[k], starts[k])


def pack_references(
    references: Iterable[Sequence[int] | np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Pack symbol strings into ``(R, Nmax)`` int64 (padded with -1) plus lengths ``(R,)``."""
    rows = []
    for k, ref in enumerate(references):
        arr = np.asarray(ref)
        if arr.ndim != 1:
            raise ConfigError(f"reference {k} must be a 1-D symbol string, got shape {arr.shape}")
        if arr.size == 0:
            raise ConfigError(f"reference {k} is empty: a reference needs at least 1 symbol")
        if not np.issubdtype(arr.dtype, np.integer):
            raise ConfigError(f"reference {k} must hold integer symbols, got dtype {arr.dtype}")
        rows.append(arr.astype(np.int64))
    if not rows:
        raise ConfigError("at least one reference is needed, got none")
    lengths = np.array([len(r) for r in rows], dtype=np.int64)
    packed = np.full((len(rows), int(lengths.max())), -1, dtype=np.int64)
    for k, row in enumerate(rows):
        packed[k, : len(row)] = row
    return packed, lengths


class CdpState:
    """Frame-synchronous CDP of one input symbol stream against ``R`` references.

    ``step(symbol)`` consumes the next symbol and returns ``(scores, starts)``, each ``(R,)``:
    ``A_r(t)`` (formula 8) and the 0-based stream index where that match starts, for the
    match of every reference ending at this symbol. The returned arrays are the state's own
    output buffers, overwritten by the next step (copy them to keep them). ``run(symbols)``
    is the block version, continuing from the current state. Stream indices count from
    the ``t0`` given to :meth:`reset` (0 by default).
    """

    def __init__(self, references: Iterable[Sequence[int] | np.ndarray]) -> None:
        self._refs, self._lengths = pack_references(references)
        self.reset()

    def reset(self, t0: int = 0) -> None:
        """Forget the input: the next symbol gets stream index ``t0`` and may start a match."""
        self._t0 = int(t0)
        r, nmax = self._refs.shape
        self._S = np.empty((2, r, nmax + 1), dtype=np.float64)
        self._L = np.empty((2, r, nmax + 1), dtype=np.int64)
        self._start = np.empty((2, r, nmax + 1), dtype=np.int64)
        self._meta = np.zeros(2, dtype=np.int64)
        self._scores = np.full(r, np.inf)
        self._starts = np.full(r, -1, dtype=np.int64)
        cdp_reset(self._S, self._L, self._start, self._meta)

    @property
    def t(self) -> int:
        """Stream index the next symbol will get (``t0`` + symbols since the last reset)."""
        return self._t0 + int(self._meta[1])

    @property
    def references(self) -> np.ndarray:
        """The packed references ``(R, Nmax)``, padded with -1 (read-only copy)."""
        return self._refs.copy()

    @property
    def lengths(self) -> np.ndarray:
        return self._lengths.copy()

    def step(self, symbol: int) -> tuple[np.ndarray, np.ndarray]:
        """Consume one symbol; returns ``(scores (R,), starts (R,))`` (reused buffers)."""
        sym = _check_symbol(symbol)
        cdp_step(
            self._refs,
            self._lengths,
            self._S,
            self._L,
            self._start,
            self._meta,
            sym,
            self.t,
            self._scores,
            self._starts,
        )
        return self._scores, self._starts

    def run(self, symbols: Sequence[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Consume a whole string; returns new ``(T, R)`` arrays of scores and starts."""
        arr = np.asarray(symbols)
        if arr.ndim != 1:
            raise InputError(f"symbols must be a 1-D string, got shape {arr.shape}")
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise InputError(f"symbols must be integers, got dtype {arr.dtype}")
        arr = np.ascontiguousarray(arr, dtype=np.int64)
        r = self._refs.shape[0]
        scores = np.empty((arr.shape[0], r), dtype=np.float64)
        starts = np.empty((arr.shape[0], r), dtype=np.int64)
        cdp_block(
            self._refs,
            self._lengths,
            self._S,
            self._L,
            self._start,
            self._meta,
            arr,
            self.t,
            scores,
            starts,
        )
        if arr.shape[0]:
            self._scores[:] = scores[-1]
            self._starts[:] = starts[-1]
        return scores, starts

    def end_cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``S(t, N_r)``, ``L(t, N_r)`` and start of every reference after the last symbol."""
        cur = (int(self._meta[1]) - 1) & 1
        rows = np.arange(self._refs.shape[0])
        return (
            self._S[cur, rows, self._lengths].copy(),
            self._L[cur, rows, self._lengths].copy(),
            self._start[cur, rows, self._lengths].copy(),
        )


def _check_symbol(symbol: object) -> int:
    if isinstance(symbol, bool | np.bool_) or not isinstance(symbol, int | np.integer):
        raise InputError(f"symbol must be an int, got {symbol!r} ({type(symbol).__name__})")
    return int(symbol)
