"""Frame-synchronous CDP of a stream of body states against many references at once:
:class:`BodyCdp` over symbol states (:mod:`streamrec.kernels.body_cdp`, the local
distance from the symbol tables), :class:`PoseCdp` over pose vectors
(:mod:`streamrec.kernels.pose_cdp`, RMS differences); both keep their step count and
partial matches in :class:`ColumnsCdp`."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels.body_cdp import LENGTH_SPAN, body_cdp_reset, body_cdp_step, partial_starts
from streamrec.kernels.pose_cdp import (
    anchored_dtw,
    any_match_under,
    pose_cdp_step,
    pose_distances_rows,
)

__all__ = ["BodyCdp", "PoseCdp", "pack_states"]


def pack_states(states: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct states ``(U, P)`` (sorted), cell index ``(R, Nmax)`` (-1 past the end) and
    lengths."""
    if not states:
        raise ConfigError("at least one body reference is needed, got none")
    lengths = np.array([len(s) for s in states], dtype=np.int64)
    if lengths.min() < 1:
        raise ConfigError("a body reference needs at least one state")
    rows = np.concatenate([np.asarray(s, dtype=np.int64) for s in states])
    # distinct rows by a lexicographic sort (np.unique(axis=0) is ~20x slower here)
    order = np.lexsort(rows.T[::-1])
    ranked = rows[order]
    new = np.ones(len(rows), dtype=bool)
    new[1:] = np.any(ranked[1:] != ranked[:-1], axis=1)
    inverse = np.empty(len(rows), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    cell = np.full((len(states), int(lengths.max())), -1, dtype=np.int64)
    ends = np.cumsum(lengths)
    for r, (end, n) in enumerate(zip(ends.tolist(), lengths.tolist(), strict=True)):
        cell[r, :n] = inverse[end - n : end]
    return np.ascontiguousarray(ranked[new]), cell, lengths


class ColumnsCdp:
    """Frame-synchronous CDP of a state stream against many references: the buffers,
    the step count and the partial matches, whatever the states are."""

    cell: np.ndarray
    lengths: np.ndarray
    n_states: int

    def _check_lengths(self) -> None:
        if 3 * int(self.lengths.max()) + 3 >= LENGTH_SPAN:
            raise ConfigError(
                f"a body reference of {int(self.lengths.max())} states is too long "
                f"(at most {(LENGTH_SPAN - 4) // 3})"
            )

    def reset(self) -> None:
        r, nmax = self.cell.shape
        self._S = np.empty((2, r, nmax + 1))
        self._path = np.empty((2, r, nmax + 1), dtype=np.int64)
        self._du = np.zeros(self.n_states)
        self._du_prev = np.zeros(self.n_states)
        self._meta = np.zeros(1, dtype=np.int64)
        self.scores = np.full(r, np.inf)
        self.starts = np.full(r, -1, dtype=np.int64)
        body_cdp_reset(self._S, self._path, self._meta)

    @property
    def t(self) -> int:
        """Index the next state will get."""
        return int(self._meta[0])

    def partial_starts(self, inv_threshold: np.ndarray, min_progress: float = 0.0) -> np.ndarray:
        """Per reference, the earliest start of a partial match below its threshold at the
        last step, at least ``min_progress`` through the reference (``-1``: none); see
        :func:`~streamrec.kernels.body_cdp.partial_starts`. :attr:`partial_scores` then
        holds their least ``S / L``."""
        out = np.full(self.cell.shape[0], -1, dtype=np.int64)
        self.partial_scores = np.full(self.cell.shape[0], np.inf)
        self.partial_progress = np.zeros(self.cell.shape[0])
        if self.t > 0:
            partial_starts(self._S, self._path, self._meta, self.lengths, inv_threshold, out,
                           min_progress, self.partial_scores, self.partial_progress)  # fmt: skip
        return out

    def step(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def step_trusted(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def run(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Consume ``(T, ...)`` states; new ``(T, R)`` arrays of scores and starts."""
        scores = np.empty((len(states), self.cell.shape[0]))
        starts = np.empty((len(states), self.cell.shape[0]), dtype=np.int64)
        for k in range(len(states)):
            s, b = self.step(states[k])
            scores[k] = s
            starts[k] = b
        return scores, starts


class BodyCdp(ColumnsCdp):
    """CDP over body states of symbols, local distance from the symbol tables."""

    def __init__(
        self, states: Sequence[np.ndarray], distances: np.ndarray, rest: np.ndarray
    ) -> None:
        self.ustates, self.cell, self.lengths = pack_states(states)
        self.n_states = self.ustates.shape[0]
        self.distances = np.ascontiguousarray(distances, dtype=np.float64)
        self.rest = np.ascontiguousarray(rest, dtype=np.int64)
        self._ustates_t = np.ascontiguousarray(self.ustates.T)
        self._check_lengths()
        n_parts = self.ustates.shape[1]
        if self.rest.shape != (n_parts,):
            raise ConfigError(
                f"rest must hold one rest symbol per part ({n_parts}), got shape {self.rest.shape}"
            )
        if self.distances.ndim != 3 or self.distances.shape[0] != n_parts:
            raise ConfigError(
                f"distance tables must be (parts, K, K) with {n_parts} parts, "
                f"got {self.distances.shape}"
            )
        if self.ustates.max() >= self.distances.shape[1] or self.ustates.min() < 0:
            raise ConfigError("a reference state holds a symbol outside the distance tables")
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._active = np.zeros(self.n_states, dtype=np.int64)
        self._x_prev = np.zeros(self.ustates.shape[1], dtype=np.int64)

    def step(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Consume one state ``(P,)``; returns ``(scores (R,), starts (R,))`` (reused buffers)."""
        state = np.ascontiguousarray(x, dtype=np.int64)
        if state.shape != (self.ustates.shape[1],):
            raise InputError(
                f"body state has shape {state.shape}, expected ({self.ustates.shape[1]},)"
            )
        if state.min() < 0 or state.max() >= self.distances.shape[1]:
            raise InputError(f"body state {state.tolist()} holds a symbol outside the tables")
        return self.step_trusted(state)

    def step_trusted(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` for a state known to be valid: a contiguous int64 ``(P,)`` array of
        symbols inside the tables (as :class:`~streamrec.stages.body_states.BodyStates` makes)."""
        body_cdp_step(
            self.cell, self.lengths, self._ustates_t, self.distances, self.rest,
            self._S, self._path, self._du, self._du_prev, self._active, self._meta,
            state, self._x_prev, self.t, self.scores, self.starts,
        )  # fmt: skip
        return self.scores, self.starts


class PoseCdp(ColumnsCdp):
    """CDP over pose vectors (:mod:`streamrec.stages.pose`): the local distance is the RMS
    difference of two vectors. Its state is stored by rows (:func:`~streamrec.kernels.
    pose_cdp.pose_cdp_step`: one row per reference state, the references longest first,
    so that a step runs across references in SIMD); what it returns is in the
    references' own order."""

    def __init__(self, sequences: Sequence[np.ndarray]) -> None:
        if not sequences:
            raise ConfigError("at least one pose reference is needed, got none")
        seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
        dims = {s.shape[1] if s.ndim == 2 else -1 for s in seqs}
        if len(dims) != 1 or -1 in dims:
            raise ConfigError(f"pose references must be (N, D) arrays of one D, got {dims}")
        self.lengths = np.array([len(s) for s in seqs], dtype=np.int64)
        if self.lengths.min() < 1:
            raise ConfigError("a pose reference needs at least one state")
        if not all(np.all(np.isfinite(s)) for s in seqs):
            raise ConfigError("pose references must be finite")
        self.n_states = int(self.lengths.sum())
        self.dims = int(dims.pop())
        nmax = int(self.lengths.max())
        self.cell = np.full((len(seqs), nmax), -1, dtype=np.int64)
        ends = np.cumsum(self.lengths)
        for r, (end, n) in enumerate(zip(ends.tolist(), self.lengths.tolist(), strict=True)):
            self.cell[r, :n] = np.arange(end - n, end)
        self._check_lengths()
        # the row layout: j-th longest reference in column j
        self.order = np.argsort(-self.lengths, kind="stable").astype(np.int64)
        self.rank = np.empty_like(self.order)
        self.rank[self.order] = np.arange(len(seqs))
        self.counts = np.array([np.count_nonzero(self.lengths > m) for m in range(nmax)],
                               dtype=np.int64)  # fmt: skip
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(np.int64)
        self._row_lengths = np.ascontiguousarray(self.lengths[self.order])
        # (float32: the largest array a step reads, and every session's recognizer reads
        # it; half the bytes make the distances a third faster, each within 1e-7 of the
        # float64 one, which the kernels still sum in)
        self._poses_m = np.zeros((self.dims, nmax, len(seqs)), dtype=np.float32)
        for j, r in enumerate(self.order.tolist()):
            self._poses_m[:, : self.lengths[r], j] = seqs[r].T
        #: a step's local distances for a decoder to write and read at once: one buffer
        #: that every copy made by :meth:`fresh` shares (never kept across steps)
        self.scratch = np.zeros(self.n_states)
        self.reset()

    def reset(self) -> None:
        r, nmax = self.cell.shape
        self._S = np.full((2, nmax + 1, r), np.inf)
        self._S[:, 0, :] = 0.0
        self._path = np.full((2, nmax + 1, r), -LENGTH_SPAN, dtype=np.int64)
        self._du = np.zeros(self.n_states)  # by rows, packed (pose_cdp_step)
        self._du_prev = np.full(self.n_states, np.inf)  # no x_{t-1}: branch (a) impossible
        self._meta = np.zeros(1, dtype=np.int64)
        self.scores = np.full(r, np.inf)
        self.starts = np.full(r, -1, dtype=np.int64)
        # anchored()'s scratch, made when first used: each copy (shared, follower) its own
        self._anchor_S: np.ndarray | None = None
        self._anchor_d = np.zeros(0)

    def fresh(self) -> PoseCdp:
        """A CDP over the same references in its start state, reading this one's reference
        arrays (read only): the recognizers of many sessions of one model read one copy of
        its poses (one copy in the CPU caches, not one per session), each with its own
        state. The model keeps the template (:func:`~streamrec.spotting.body.method.pose_cdp`)."""
        cdp = copy.copy(self)
        cdp.reset()
        return cdp

    @property
    def row_poses(self) -> np.ndarray:
        """The references' states in the row layout, ``(D, Nmax, R)`` (read only)."""
        return self._poses_m

    @property
    def row_lengths(self) -> np.ndarray:
        """The references' lengths in the row layout's column order (longest first)."""
        return self._row_lengths

    def distances(self, x: np.ndarray, out: np.ndarray) -> None:
        """The local distances of pose ``x`` ``(D,)`` (contiguous, finite) to every
        reference state, into ``out`` ``(n_states,)`` in the row layout
        (:func:`~streamrec.kernels.pose_cdp.pose_distances_rows`); no CDP state moves."""
        pose_distances_rows(self._poses_m, self.counts, self.offsets, x, out)

    def step(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Consume one pose vector ``(D,)``; ``(scores (R,), starts (R,))`` (reused buffers)."""
        pose = np.ascontiguousarray(x, dtype=np.float64)
        if pose.shape != (self.dims,):
            raise InputError(f"pose has shape {pose.shape}, expected ({self.dims},)")
        if not np.all(np.isfinite(pose)):
            raise InputError("pose holds NaN or infinite values")
        return self.step_trusted(pose)

    def step_trusted(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` for a contiguous finite float64 ``(D,)`` vector."""
        pose_distances_rows(self._poses_m, self.counts, self.offsets, pose, self._du)
        pose_cdp_step(
            self.counts, self.offsets, self.order, self._S, self._path, self._du, self._du_prev,
            self._meta, self.t, self.scores, self.starts,
        )  # fmt: skip
        return self.scores, self.starts

    def partial_starts(self, inv_threshold: np.ndarray, min_progress: float = 0.0) -> np.ndarray:
        """:meth:`ColumnsCdp.partial_starts` of the row layout: the same kernel over the
        rows seen as columns, the references in their row order."""
        o = self.order
        r = len(o)
        out = np.full(r, -1, dtype=np.int64)
        self.partial_scores = np.full(r, np.inf)
        self.partial_progress = np.zeros(r)
        if self.t > 0:
            got, score, progress = out.copy(), np.full(r, np.inf), np.zeros(r)
            partial_starts(self._S.transpose(0, 2, 1), self._path.transpose(0, 2, 1), self._meta,
                           self.lengths[o], np.ascontiguousarray(inv_threshold[o]), got,
                           min_progress, score, progress)  # fmt: skip
            out[o], self.partial_scores[o], self.partial_progress[o] = got, score, progress
        return out

    def any_under(self, inv_threshold: np.ndarray, among: np.ndarray) -> bool:
        """Whether a reference of ``among`` has a match, partial or full, at the last step
        under its threshold (:func:`~streamrec.kernels.pose_cdp.any_match_under`)."""
        return bool(self.t > 0 and any_match_under(self._S, self._path, self._meta, self.lengths,
                                                   self.rank, inv_threshold, among))  # fmt: skip

    def follower(self) -> PoseCdp:
        """A CDP over the same references whose matches all start at its first step after
        :meth:`reset`, fed with :meth:`follow` the local distances this one has just
        computed (no second distance computation)."""
        f = copy.copy(self)
        f.reset()
        return f

    def follow(self, leader: PoseCdp) -> tuple[np.ndarray, np.ndarray]:
        """One step on the distances of ``leader``'s last step; matches start only at this
        CDP's first step."""
        pose_cdp_step(
            self.counts, self.offsets, self.order, self._S, self._path, leader._du, self._du_prev,
            self._meta, self.t, self.scores, self.starts,
        )  # fmt: skip
        # no later start: row 0 of step 0 and then of step 1 unreachable (branch (a)
        # of step 1 still leaves from the origin)
        if self.t <= 2:
            self._S[self.t - 1, 0, :] = np.inf
        return self.scores, self.starts

    def anchored(self, window: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
        """Every reference's whole-span score on ``window`` ``(T, D)`` (both ends anchored;
        :func:`~streamrec.kernels.pose_cdp.anchored_dtw`); with ``among``, only those
        references' (the others ``inf``)."""
        w = np.ascontiguousarray(window, dtype=np.float64)
        r = self.cell.shape[0]
        use = np.ones(r, dtype=bool) if among is None else np.asarray(among, dtype=bool)
        out = np.full(r, np.inf)
        rows = np.flatnonzero(use[self.order])  # the span of rows to run: lengths in a range
        if rows.size == 0 or len(w) == 0:
            return out
        lo, hi = int(rows[0]), int(rows[-1]) + 1
        if self._anchor_S is None:
            self._anchor_S = np.empty((2, self.cell.shape[1] + 1, r))
            self._anchor_d = np.empty(r)
        got = np.empty(r)
        anchored_dtw(self._poses_m, self.counts, self._row_lengths, w, lo, hi,
                     self._anchor_S, self._anchor_d, got)  # fmt: skip
        out[self.order[lo:hi]] = got[lo:hi]
        out[~use] = np.inf
        return out
