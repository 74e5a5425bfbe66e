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

The recurrence itself is :func:`~streamrec.kernels.body_cdp.cdp_columns_step`, the one
every CDP here runs: this module gives it formula 11's 0/1 distances. The distinct symbols
of the references are stored once (``vocab``, sorted) and each reference cell holds its
symbol's index there; a step sets ``du[u] = 0`` for the input symbol's index (if any
reference holds it) and ``1`` for every other. State: ``S`` float64 and the packed
``path`` int64 (``(2, R, Nmax + 1)``, start and ``L`` in one integer:
:mod:`streamrec.kernels.body_cdp`), ``du``, ``du_prev`` and ``meta`` (steps done).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels.body_cdp import (
    body_cdp_reset,
    cdp_columns_step,
    path_length,
    path_start,
)
from streamrec.kernels.config import jit_noalloc


@jit_noalloc
def symbol_distances(vocab: np.ndarray, symbol: int, du: np.ndarray) -> None:
    """Formula 11 against every distinct reference symbol: ``du[u] = 0`` where
    ``vocab[u] == symbol``, else ``1`` (``vocab`` sorted, distinct)."""
    for u in range(du.shape[0]):
        du[u] = 1.0
    at = np.searchsorted(vocab, symbol)
    if at < vocab.shape[0] and vocab[at] == symbol:
        du[at] = 0.0


@jit_noalloc
def symbol_cdp_step(
    vocab: np.ndarray,
    cell: np.ndarray,
    lengths: np.ndarray,
    S: np.ndarray,
    path: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    meta: np.ndarray,
    symbol: int,
    t: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """Consume input symbol ``x_t`` (0-based stream index ``t``): one column of formulas
    7-11. Writes ``scores[r] = A_r(t)`` (``+inf`` if no path) and ``starts[r]`` (the first
    matched symbol's index; ``-1`` if no path)."""
    if meta[0] == 0:  # no x_{t-1}: branch (a) impossible
        for u in range(du_prev.shape[0]):
            du_prev[u] = np.inf
    symbol_distances(vocab, symbol, du)
    cdp_columns_step(cell, lengths, S, path, du, du_prev, meta, t, scores, starts)


@jit_noalloc
def symbol_cdp_block(
    vocab: np.ndarray,
    cell: np.ndarray,
    lengths: np.ndarray,
    S: np.ndarray,
    path: np.ndarray,
    du: np.ndarray,
    du_prev: np.ndarray,
    meta: np.ndarray,
    symbols: np.ndarray,
    t0: int,
    scores: np.ndarray,
    starts: np.ndarray,
) -> None:
    """:func:`symbol_cdp_step` on ``symbols[k]`` at stream index ``t0 + k`` for every
    ``k``; row ``k`` of ``scores`` / ``starts`` (``(T, R)``) gets step ``k``'s output."""
    for k in range(symbols.shape[0]):
        symbol_cdp_step(vocab, cell, lengths, S, path, du, du_prev, meta, symbols[k], t0 + k,
                        scores[k], starts[k])  # fmt: skip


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
        valid = self._refs >= 0
        self._vocab = np.unique(self._refs[valid])
        self._cell = np.full(self._refs.shape, -1, dtype=np.int64)
        self._cell[valid] = np.searchsorted(self._vocab, self._refs[valid])
        self.reset()

    def reset(self, t0: int = 0) -> None:
        """Forget the input: the next symbol gets stream index ``t0`` and may start a match."""
        self._t0 = int(t0)
        r, nmax = self._refs.shape
        self._S = np.empty((2, r, nmax + 1), dtype=np.float64)
        self._path = np.empty((2, r, nmax + 1), dtype=np.int64)
        self._du = np.ones(self._vocab.size)
        self._du_prev = np.full(self._vocab.size, np.inf)
        self._meta = np.zeros(1, dtype=np.int64)
        self._scores = np.full(r, np.inf)
        self._starts = np.full(r, -1, dtype=np.int64)
        body_cdp_reset(self._S, self._path, self._meta)

    @property
    def t(self) -> int:
        """Stream index the next symbol will get (``t0`` + symbols since the last reset)."""
        return self._t0 + int(self._meta[0])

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
        symbol_cdp_step(
            self._vocab, self._cell, self._lengths, self._S, self._path, self._du,
            self._du_prev, self._meta, sym, self.t, self._scores, self._starts,
        )  # fmt: skip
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
        symbol_cdp_block(
            self._vocab, self._cell, self._lengths, self._S, self._path, self._du,
            self._du_prev, self._meta, arr, self.t, scores, starts,
        )  # fmt: skip
        if arr.shape[0]:
            self._scores[:] = scores[-1]
            self._starts[:] = starts[-1]
        return scores, starts

    def end_cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``S(t, N_r)``, ``L(t, N_r)`` and start of every reference after the last symbol
        (``inf``, 0 and -1 where no path reaches the end)."""
        cur = (int(self._meta[0]) - 1) & 1
        rows = np.arange(self._refs.shape[0])
        s = self._S[cur, rows, self._lengths].copy()
        packed = self._path[cur, rows, self._lengths]
        reached = np.isfinite(s)
        length = np.where(reached, [path_length(int(p)) for p in packed], 0)
        start = np.where(reached, [path_start(int(p)) for p in packed], -1)
        return s, length.astype(np.int64), start.astype(np.int64)


def _check_symbol(symbol: object) -> int:
    if isinstance(symbol, bool | np.bool_) or not isinstance(symbol, int | np.integer):
        raise InputError(f"symbol must be an int, got {symbol!r} ({type(symbol).__name__})")
    return int(symbol)
