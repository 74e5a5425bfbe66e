"""Stage: body states in, whole-body motion events out (CDP over every reference at once).

Each reference is one labelled training motion as a sequence of body states. Every step,
:mod:`streamrec.kernels.body_cdp` gives each reference ``r`` its best match ending here,
``A_r`` (0 = identical, 1 = every part wrong), and its start. The match is a *candidate*
when ``q_r = A_r / threshold_r < 1``; the step's candidate is the reference of least ``q``.

Decisions, frame-synchronous:

- a candidate that overlaps a pending one replaces it if its ``q`` is lower (or equal
  and the candidate longer), else is dropped: the better of two overlapping explanations
  wins. With ``cover``, two candidates of *different* labels are compared on the union
  of their spans instead: ``q`` per step covered plus 1 (a candidate's largest ``q``)
  per step left unexplained, the lower total wins; so a composite motion (a one-two
  punch) beats the shorter motion it starts with (a left punch) unless it matches much
  worse;
- a pending candidate is confirmed (emitted) once ``horizon`` steps have passed without a
  better overlapping candidate; with ``hold``, it waits longer (up to twice the longest
  reference) while a longer reference of another label has a *partial* match under its
  threshold that overlaps it: a composite motion (a one-two punch) may be under way, and
  emitting its first part (a left punch) would drop it;
- a candidate that overlaps an emitted event is dropped, so one motion fires once.

With ``anchor_gap`` (pose references only) and references whose examples were whole
activities (rest before and after), the body's activities are tracked
(:mod:`streamrec.spotting.body.activity`): matches that reach an open activity wait for it to close
(up to twice the longest such reference);
then the activity is matched whole against every reference, and the best, if its score
is at most ``anchor_factor`` times its reference's threshold, replaces the sub-span
matches it overlaps (none replaces it) where it explains the activity at less cost than
they do (as ``cover`` counts costs). Otherwise they go on as before.

Two spans *overlap* when their intersection exceeds ``overlap`` times the shorter one.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Cancel, Candidate, Detection
from streamrec.kernels.body_cdp import (
    LENGTH_SPAN,
    anchored_dtw,
    any_match_under,
    body_cdp_reset,
    body_cdp_step,
    cdp_columns_step,
    least_gated,
    least_moving,
    least_ratio,
    partial_starts,
    pose_local_distances,
)
from streamrec.kernels.body_cdp import excursion as _excursion
from streamrec.spotting.body.activity import Activity, ActivityTracker


@dataclass(frozen=True)
class BodyReference:
    """One labelled training motion as body states ``(N, P)``, with its threshold and the
    share of its steps in which the body moves."""

    label: str
    states: np.ndarray
    threshold: float
    source: str = ""
    moving: float = 1.0
    #: its example was a whole activity (rest before and after it): only such references
    #: make matches wait for the activity they reach (:mod:`streamrec.spotting.body.activity`)
    whole: bool = False


@dataclass
class _Open:
    """The open early candidate: its label, start step and the last step it was alive."""

    label: str
    start: int
    alive: int


@dataclass(frozen=True)
class _Candidate:
    q: float
    ref: int
    start: int
    end: int
    #: a whole-activity match (:mod:`streamrec.spotting.body.activity`): CDP's sub-span
    #: matches never replace it
    anchored: bool = False


def _better(c: _Candidate, p: _Candidate) -> bool:
    """Lower ``q`` wins; at equal ``q`` the longer match (it explains more)."""
    return c.q < p.q or (c.q == p.q and c.end - c.start > p.end - p.start)


def _covers_better(c: _Candidate, p: _Candidate, unexplained: float = 1.0) -> bool:
    """Whether ``c`` explains the union of the two spans at less cost than ``p``: a
    candidate costs its ``q`` per step it covers and ``unexplained`` (1, the most a
    candidate's ``q`` can be) per step of the union it leaves unexplained. Ties:
    :func:`_better`."""
    union = max(c.end, p.end) - min(c.start, p.start) + 1
    n_c = c.end - c.start + 1
    n_p = p.end - p.start + 1
    cost_c = c.q * n_c + unexplained * (union - n_c)
    cost_p = p.q * n_p + unexplained * (union - n_p)
    return cost_c < cost_p or (cost_c == cost_p and _better(c, p))


def excursion(states: np.ndarray) -> float:
    """How far a sequence of pose states ``(n, D)`` moves from rest: the mean over its
    states of the RMS distance to the nearer of its first and last state
    (:func:`~streamrec.kernels.body_cdp.excursion`)."""
    return float(_excursion(np.ascontiguousarray(states, dtype=np.float64)))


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


class _ColumnsCdp:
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


class BodyCdp(_ColumnsCdp):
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


#: :meth:`PoseCdp.shared`'s templates, by the ids of their reference arrays (oldest first)
_SHARED: dict[tuple[int, ...], tuple[PoseCdp, list[np.ndarray]]] = {}
_SHARED_MAX = 8


class PoseCdp(_ColumnsCdp):
    """CDP over pose vectors (:mod:`streamrec.stages.pose`): the local distance is the RMS
    difference of two vectors (:func:`~streamrec.kernels.body_cdp.pose_local_distances`)."""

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
        self.poses = np.ascontiguousarray(np.concatenate(seqs))
        if not np.all(np.isfinite(self.poses)):
            raise ConfigError("pose references must be finite")
        self.n_states = self.poses.shape[0]
        self._poses_t = np.ascontiguousarray(self.poses.T)  # (D, U) for the distances
        self.dims = self.poses.shape[1]
        self.cell = np.full((len(seqs), int(self.lengths.max())), -1, dtype=np.int64)
        ends = np.cumsum(self.lengths)
        for r, (end, n) in enumerate(zip(ends.tolist(), self.lengths.tolist(), strict=True)):
            self.cell[r, :n] = np.arange(end - n, end)
        self._check_lengths()
        self.reset()

    @classmethod
    def shared(cls, sequences: Sequence[np.ndarray]) -> PoseCdp:
        """A fresh CDP over ``sequences`` whose reference arrays (read only) are those of
        every other CDP made here over the same arrays: the recognizers of many sessions
        of one model read one copy of its poses (one copy in the CPU caches, not one per
        session), and each keeps only its own CDP state."""
        key = tuple(id(s) for s in sequences)
        hit = _SHARED.get(key)
        if hit is None:
            hit = (cls(sequences), list(sequences))  # the arrays kept: their ids stay theirs
            _SHARED[key] = hit
            while len(_SHARED) > _SHARED_MAX:
                _SHARED.pop(next(iter(_SHARED)))
        cdp = copy.copy(hit[0])
        cdp.reset()
        return cdp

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
        if self.t == 0:
            self._du_prev[:] = np.inf  # no x_{t-1}: branch (a) impossible
        pose_local_distances(self._poses_t, pose, self._du)
        cdp_columns_step(
            self.cell, self.lengths, self._S, self._path, self._du, self._du_prev,
            self._meta, self.t, self.scores, self.starts,
        )  # fmt: skip
        return self.scores, self.starts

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
        if self.t == 0:
            self._du_prev[:] = np.inf
        cdp_columns_step(
            self.cell, self.lengths, self._S, self._path, leader._du, self._du_prev,
            self._meta, self.t, self.scores, self.starts,
        )  # fmt: skip
        # no later start: column 0 of step 0 and then of step 1 unreachable (branch (a)
        # of step 1 still leaves from the origin)
        if self.t <= 2:
            self._S[self.t - 1, :, 0] = np.inf
        return self.scores, self.starts

    def anchored(self, window: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
        """Every reference's whole-span score on ``window`` ``(T, D)`` (both ends anchored;
        :func:`~streamrec.kernels.body_cdp.anchored_dtw`); with ``among``, only those
        references' (the others ``inf``)."""
        w = np.ascontiguousarray(window, dtype=np.float64)
        r = self.cell.shape[0]
        use = np.ones(r, dtype=bool) if among is None else np.asarray(among, dtype=bool)
        out = np.empty(r)
        du = np.full((max(len(w), 1), self.n_states), -1.0)
        row = np.empty((2, self.cell.shape[1] + 1))
        anchored_dtw(self.poses, self.cell, self.lengths, w, use, du, row, out)
        return out


class BodySpotter:
    """Spots the motions of ``references`` in a stream of body states (module docstring).

    ``step_s`` and the origin convert step indices to seconds; ``horizon`` is in steps;
    the offsets (learned in training) are added to each detected span's start and end.
    """

    def __init__(
        self,
        references: Sequence[BodyReference],
        distances: np.ndarray | None = None,
        rest: np.ndarray | None = None,
        *,
        cdp: _ColumnsCdp | None = None,
        step_s: float,
        horizon: int = 10,
        overlap: float = 0.3,
        start_offset_s: float = 0.0,
        end_offset_s: float = 0.0,
        hold: bool = False,
        cover: bool = False,
        rank: str = "ratio",
        unexplained: float = 1.0,
        min_moving: float = 0.0,
        hold_progress: float = 0.0,
        hold_margin: float = np.inf,
        candidates: bool = False,
        candidate_progress: float = 0.5,
        moving_share: float = 1.0,
        anchor_gap: int = 0,
        anchor_factor: float = 1.5,
        min_excursion: float = 0.0,
    ) -> None:
        if not references:
            raise ConfigError("body spotting needs at least one reference")
        if horizon < 0:
            raise ConfigError(f"body spotter horizon must be >= 0 steps, got {horizon}")
        if not 0.0 <= overlap < 1.0:
            raise ConfigError(f"body spotter overlap must be in [0, 1), got {overlap}")
        thresholds = np.array([r.threshold for r in references], dtype=np.float64)
        if not np.all(np.isfinite(thresholds) & (thresholds > 0)):
            raise ConfigError("every body reference needs a positive finite threshold")
        self.references = list(references)
        self.step_s = float(step_s)
        self.horizon = int(horizon)
        self.overlap = float(overlap)
        self.start_offset_s = float(start_offset_s)
        self.end_offset_s = float(end_offset_s)
        self.hold = bool(hold)
        self.cover = bool(cover)
        if rank not in ("ratio", "score"):
            raise ConfigError(f"body spotter rank must be 'ratio' or 'score', got {rank!r}")
        if not (np.isfinite(unexplained) and unexplained > 0):
            raise ConfigError(f"body spotter unexplained cost must be > 0, got {unexplained!r}")
        self.rank = rank
        self.unexplained = float(unexplained)
        if not 0.0 <= min_moving <= 1.0:
            raise ConfigError(f"body spotter min_moving must be in [0, 1], got {min_moving!r}")
        self.min_moving = float(min_moving)
        # a candidate needs min_moving times its reference's share of moving steps (with
        # moving_share < 1, a share pulled towards 1)
        if not 0.0 <= moving_share <= 1.0:
            raise ConfigError(f"body spotter moving_share must be in [0, 1], got {moving_share!r}")
        share = np.array([r.moving for r in self.references])
        self._need_moving = self.min_moving * (share + (1.0 - moving_share) * (1.0 - share))
        if not 0.0 <= hold_progress < 1.0:
            raise ConfigError(
                f"body spotter hold_progress must be in [0, 1), got {hold_progress!r}"
            )
        self.hold_progress = float(hold_progress)
        if not hold_margin > 0:
            raise ConfigError(f"body spotter hold_margin must be > 0, got {hold_margin!r}")
        self.hold_margin = float(hold_margin)
        if not 0.0 <= candidate_progress <= 1.0:
            raise ConfigError(
                f"body spotter candidate_progress must be in [0, 1], got {candidate_progress!r}"
            )
        self.candidates = bool(candidates)
        self.candidate_progress = float(candidate_progress)
        self._labels = [r.label for r in self.references]
        self._inv_thr = 1.0 / thresholds
        if cdp is None:
            if distances is None or rest is None:
                raise ConfigError("body spotting needs symbol distance tables or a cdp")
            cdp = BodyCdp([r.states for r in references], distances, rest)
        if cdp.cell.shape[0] != len(self.references):
            raise ConfigError(
                f"the cdp has {cdp.cell.shape[0]} references, the spotter {len(self.references)}"
            )
        self._cdp = cdp
        self._longest = int(self._cdp.lengths.max())
        if anchor_gap < 0:
            raise ConfigError(f"body spotter anchor_gap must be >= 0 steps, got {anchor_gap}")
        if not (np.isfinite(anchor_factor) and anchor_factor > 0):
            raise ConfigError(f"body spotter anchor_factor must be > 0, got {anchor_factor!r}")
        self.anchor_factor = float(anchor_factor)
        self._activity: ActivityTracker | None = None
        self._whole = np.array([r.whole for r in self.references], dtype=bool)
        self._inv_anchor = self._inv_thr / self.anchor_factor
        if anchor_gap > 0 and not isinstance(cdp, PoseCdp):
            raise ConfigError("whole-activity matching (anchor_gap) needs pose references")
        whole = [int(n) for n, r in zip(self._cdp.lengths, self.references, strict=True) if r.whole]
        if anchor_gap > 0 and whole:  # no whole reference: no motion is one activity
            self._activity = ActivityTracker(anchor_gap, 2 * max(whole))
        self._from_start: PoseCdp | None = None
        if self._activity is not None and isinstance(cdp, PoseCdp):
            self._from_start = cdp.follower()
        if not (np.isfinite(min_excursion) and min_excursion >= 0):
            raise ConfigError(f"body spotter min_excursion must be >= 0, got {min_excursion!r}")
        if min_excursion > 0 and not isinstance(cdp, PoseCdp):
            raise ConfigError("the excursion check (min_excursion) needs pose references")
        self.min_excursion = float(min_excursion)
        self._excursion = np.array([excursion(r.states) for r in self.references])
        # the last states, for whole-activity matches and the excursion check
        self._keep = 0
        if isinstance(cdp, PoseCdp) and (self._activity is not None or self.min_excursion > 0):
            self._keep = 2 * self._longest + 2
            if self._activity is not None:
                self._keep = max(self._keep, self._activity.max_steps + self._activity.gap + 2)

        self.origin = 0.0
        self.reset()

    def reset(self, origin: float = 0.0) -> None:
        self._cdp.reset()
        self.origin = float(origin)
        self._moving = np.zeros(1024, dtype=np.int64)  # moving steps before step k
        self._pending: list[_Candidate] = []
        self._emitted: list[tuple[int, int, str]] = []  # recent emitted spans (steps), label
        self._just: list[_Candidate] = []  # emitted at the last step
        self._open: _Open | None = None
        if self._activity is not None:
            self._activity.reset()
        if self._keep:
            assert isinstance(self._cdp, PoseCdp)
            self._recent = np.zeros((2 * self._keep, self._cdp.dims))  # the last states
            self._n_recent = 0

    def _overlaps(self, a0: int, a1: int, b0: int, b1: int) -> bool:
        inter = min(a1, b1) - max(a0, b0) + 1
        shorter = min(a1 - a0, b1 - b0) + 1
        return inter > self.overlap * shorter

    def _clashes(self, c: _Candidate) -> bool:
        """Whether ``c`` overlaps an emitted event: by more than ``overlap`` of the shorter
        span, or at all for an event of its own label (one motion fires once)."""
        label = self.references[c.ref].label
        for a, b, name in self._emitted:
            if name == label and min(c.end, b) >= max(c.start, a):
                return True
            if self._overlaps(c.start, c.end, a, b):
                return True
        return False

    def update(
        self, x: np.ndarray, decided_at: float, *, checked: bool = True, moving: bool = True
    ) -> list[Detection | Candidate | Cancel]:
        """Consume the next body state; the events confirmed at this step. ``checked=False``
        skips validating ``x`` (for states from :class:`~streamrec.stages.body_states.BodyStates`);
        ``moving`` says whether the body moves at this step: a candidate needs
        ``min_moving`` times its reference's share of moving steps (a match of rest is no
        motion)."""
        k = self._cdp.t
        if k + 1 >= self._moving.size:
            self._moving = np.concatenate([self._moving, np.zeros_like(self._moving)])
        self._moving[k + 1] = self._moving[k] + bool(moving)
        scores, starts = self._cdp.step(x) if checked else self._cdp.step_trusted(x)
        if self._keep:
            self._remember(x)
        gated = self.rank != "ratio"  # the best raw score among those under threshold
        if self.min_moving > 0:  # matches of mostly still steps are rest, not motion
            r, q = least_moving(
                scores, self._inv_thr, starts, self._moving, self._need_moving, k, gated
            )
        elif gated:
            r, q = least_gated(scores, self._inv_thr)
        else:
            r, q = least_ratio(scores, self._inv_thr)
        found = q < np.inf if gated else q < 1.0
        if found and self.min_excursion > 0:
            found = self._moves_enough(r, int(starts[r]), k, k)
        if found:
            self._offer(_Candidate(q, r, int(starts[r]), k))
        if self._activity is not None:
            done = self._track_activity(k, bool(moving))
            if done is not None:
                self._anchor(done, k)
        out: list[Detection | Candidate | Cancel] = list(self._confirm(k, decided_at))
        if self.candidates:
            out.extend(self._track(k, decided_at))
        return out

    def flush(self, decided_at: float) -> list[Detection | Candidate | Cancel]:
        """End of stream: every pending candidate is confirmed; an open early candidate
        that none of them ends is cancelled; an open activity is closed and matched."""
        if self._activity is not None:
            done = self._activity.close()
            if done is not None:
                self._anchor(done, self._cdp.t - 1)
        out: list[Detection | Candidate | Cancel] = list(self._confirm(None, decided_at))
        if self.candidates and self._open is not None:
            if not self._closes(self._open):
                out.append(Cancel(self._open.label, self._time(self._open.start), decided_at))
            self._open = None
        return out

    def _moving_enough(self, starts: np.ndarray, k: int) -> np.ndarray:
        """Per reference, whether its match from ``starts`` (``-1``: none) to step ``k`` has
        at least ``min_moving`` times the reference's share of moving steps."""
        moved = self._moving[k + 1] - self._moving[np.maximum(starts, 0)]
        return (starts >= 0) & (moved >= self._need_moving * (k - starts + 1))

    # --- early candidates: possible / began -> ended (a Detection) | cancelled --------
    def _time(self, step: int) -> float:
        return self.origin + step * self.step_s + self.start_offset_s

    def _closes(self, o: _Open) -> bool:
        """Whether a detection emitted at this step ends the open candidate ``o``: one of
        its label overlapping it. (One of another label over it cancels it.)"""
        return any(self._labels[p.ref] == o.label and p.end >= o.start for p in self._just)

    def _track(self, k: int, decided_at: float) -> list[Candidate | Cancel]:
        """The candidate state machine after step ``k`` (docs/RECOGNITION.md)."""
        out: list[Candidate | Cancel] = []
        o = self._open
        if o is not None:
            if self._closes(o):
                o = None
            elif any(p.end >= o.start for p in self._just):
                out.append(Cancel(o.label, self._time(o.start), decided_at))
                o = None
        partial = self._cdp.partial_starts(self._inv_thr, self.candidate_progress)
        scores = self._cdp.partial_scores
        ok = partial >= 0
        if self.min_moving > 0 and ok.any():
            ok &= self._moving_enough(partial, k)
        if o is not None:
            alive = any(self._labels[p.ref] == o.label for p in self._pending) or any(
                self._labels[r] == o.label for r in np.flatnonzero(ok).tolist()
            )
            if alive:
                o.alive = k
            elif k - o.alive > self.horizon:
                out.append(Cancel(o.label, self._time(o.start), decided_at))
                o = None
        if o is None:
            best: tuple[float, str, int, float] | None = None
            for p in self._pending:  # full matches waiting for confirmation
                score = p.q if self.rank == "score" else p.q * self.references[p.ref].threshold
                if best is None or score < best[0]:
                    best = (score, self._labels[p.ref], p.start, 1.0)
            for r in np.flatnonzero(ok).tolist():
                c = _Candidate(float(scores[r]), r, int(partial[r]), k)
                if self._clashes(c):
                    continue  # the rest of a motion already emitted
                if best is None or scores[r] < best[0]:
                    best = (float(scores[r]), self._labels[r], int(partial[r]),
                            float(self._cdp.partial_progress[r]))  # fmt: skip
            if best is not None:
                o = _Open(best[1], best[2], k)
                out.append(Candidate(best[1], self._time(best[2]), best[0], best[3], decided_at))
        self._open = o
        return out

    def _states(self, start: int, end: int, k: int) -> np.ndarray:
        """The kept states of steps ``start..end`` (``k``: the last step)."""
        first = self._n_recent - 1 - (k - start)
        return self._recent[first : first + end - start + 1]

    def _moves_enough(self, r: int, start: int, end: int, k: int) -> bool:
        """Whether steps ``start..end`` move about as much as reference ``r`` does: their
        excursion from their own end poses (:func:`excursion`) is at least
        ``min_excursion`` times the reference's. A shift of weight or a posture change
        between two motions lies as close to some reference as people lie to each other,
        but moves far less."""
        return excursion(self._states(start, end, k)) >= self.min_excursion * self._excursion[r]

    def _remember(self, x: np.ndarray) -> None:
        """Keep state ``x`` among the last ones (enough for the longest activity)."""
        buf = self._recent
        if self._n_recent == len(buf):  # full: keep the newer half
            half = len(buf) // 2
            buf[:half] = buf[half:]
            self._n_recent = half
        buf[self._n_recent] = x
        self._n_recent += 1

    def _awaits_activity(self, p: _Candidate) -> bool:
        """Whether the sub-span match ``p`` waits for the open activity it reaches."""
        return not p.anchored and self._activity is not None and self._activity.waits_for(p.end)

    def _track_activity(self, k: int, moving: bool) -> Activity | None:
        """Step ``k`` of the activity tracker and of the CDP anchored at the open
        activity's start; an activity no whole-activity reference can still explain
        (none has a match from its start, partial or full, under ``anchor_factor`` times
        its threshold) is given up: what waits for it goes on at once."""
        act = self._activity
        assert act is not None and self._from_start is not None
        opened = act.start is None and moving
        done = act.step(k, moving)
        if opened:
            self._from_start.reset()
        if act.start is not None and not act.long:
            assert isinstance(self._cdp, PoseCdp)
            f = self._from_start
            f.follow(self._cdp)
            inv = self._inv_anchor
            if not any_match_under(f._S, f._path, f._meta, f.lengths, inv, self._whole):
                act.long = True
        return done

    def _anchor(self, a: Activity, k: int) -> None:
        """Match the closed activity ``a`` whole (references of half to twice its length:
        the tempo range of CDP's slopes). The best, if close enough and a cheaper
        explanation of the activity than the sub-span matches pending over it (their
        ``q`` per step they cover, ``unexplained`` per step they leave), replaces them."""
        assert isinstance(self._cdp, PoseCdp)
        n = a.end - a.start + 1
        lengths = self._cdp.lengths
        fits = (2 * lengths >= n) & (lengths <= 2 * n)
        scores = self._cdp.anchored(self._states(a.start, a.end, k), fits)
        r = int(np.argmin(scores))
        threshold = self.references[r].threshold
        if not scores[r] <= self.anchor_factor * threshold:
            return
        if self.min_excursion > 0 and not self._moves_enough(r, a.start, a.end, k):
            return
        q = float(scores[r]) if self.rank == "score" else float(scores[r]) / threshold
        c = _Candidate(q, r, a.start, a.end, anchored=True)
        if self._clashes(c):
            return
        # every pending match it touches: one left pending would make it clash later
        rivals = [p for p in self._pending if min(c.end, p.end) >= max(c.start, p.start)]
        if rivals and self._moving_cost(rivals, c) <= self._moving_cost([c], *rivals):
            return
        self._pending = [p for p in self._pending if p not in rivals]
        self._pending.append(c)

    def _moving_cost(self, mine: Sequence[_Candidate], *others: _Candidate) -> float:
        """What the matches ``mine`` cost as the explanation of the union of their spans
        and ``others``': ``q`` per step they cover, ``unexplained`` per *moving* step of the
        union they leave (cover's count, where still steps need no explaining)."""
        lo = min(p.start for p in (*mine, *others))
        hi = max(p.end for p in (*mine, *others))
        moving = np.diff(self._moving[lo : hi + 2]).astype(bool)
        covered = np.zeros(hi - lo + 1, dtype=bool)
        for p in mine:
            covered[p.start - lo : p.end - lo + 1] = True
        cost = sum(p.q * (p.end - p.start + 1) for p in mine)
        return cost + self.unexplained * int(np.count_nonzero(moving & ~covered))

    def _offer(self, c: _Candidate) -> None:
        if self._clashes(c):
            return
        rivals = [p for p in self._pending if self._overlaps(c.start, c.end, p.start, p.end)]
        if all(self._wins(c, p) for p in rivals):
            self._pending = [p for p in self._pending if p not in rivals]
            self._pending.append(c)

    def _confirm(self, k: int | None, decided_at: float) -> list[Detection]:
        out: list[Detection] = []
        self._just = []
        keep: list[_Candidate] = []
        partial: np.ndarray | None = None
        for p in sorted(self._pending, key=lambda p: p.end):
            if k is not None and k - p.end < self.horizon:
                keep.append(p)
                continue
            if k is not None and self._awaits_activity(p):
                keep.append(p)
                continue
            if k is not None and self.hold and k - p.end < self.horizon + 2 * self._longest:
                if partial is None:
                    partial = self._cdp.partial_starts(self._inv_thr, self.hold_progress)
                if self._held_anchored(p, partial) if p.anchored else self._held(p, k, partial):
                    keep.append(p)
                    continue
            if self._clashes(p):
                trimmed = self._after_own(p)
                if trimmed is None:
                    continue
                p = trimmed
            self._emitted.append((p.start, p.end, self.references[p.ref].label))
            self._just.append(p)
            out.append(self._detection(p, decided_at))
        self._pending = keep
        if k is not None:  # a new candidate starts at most 2 * longest steps back
            self._emitted = [e for e in self._emitted if e[1] >= k - 2 * self._longest]
        return out

    def _after_own(self, p: _Candidate) -> _Candidate | None:
        """``p`` started after the emitted events of its label it touches, where it only
        touches them (by less than ``overlap`` of the shorter span: two repetitions that
        waited together share a boundary) and keeps at least half its steps; else None."""
        label = self.references[p.ref].label
        start = p.start
        for a, b, name in self._emitted:
            if self._overlaps(p.start, p.end, a, b):
                return None
            if name == label and min(p.end, b) >= max(p.start, a):
                start = max(start, b + 1)
        if 2 * (p.end - start + 1) < p.end - p.start + 1:
            return None
        return _Candidate(p.q, p.ref, start, p.end, p.anchored)

    def _wins(self, c: _Candidate, p: _Candidate) -> bool:
        """Whether candidate ``c`` replaces the overlapping pending ``p``."""
        if c.anchored:  # it won against what was pending when its activity closed
            return True
        if p.anchored:  # a sub-span match replaces a whole-activity match only where it
            # explains more of the movement around it at less cost
            return self._moving_cost([c], p) < self._moving_cost([p], c)
        if self.cover and self.references[c.ref].label != self.references[p.ref].label:
            return _covers_better(c, p, self.unexplained)
        return _better(c, p)

    def _held(self, p: _Candidate, k: int, partial: np.ndarray) -> bool:
        """Whether a longer motion of another label is under way over ``p``'s span (a
        partial match overlapping it), so that ``p`` may be the first part of it."""
        label = self.references[p.ref].label
        n = self._cdp.lengths[p.ref]
        # with raw scores, only a partial match about as good per step as p can replace it
        limit = self.hold_margin * p.q if self.rank == "score" else np.inf
        scores = self._cdp.partial_scores
        for r in np.flatnonzero(partial >= 0).tolist():
            if (
                scores[r] < limit
                and self._cdp.lengths[r] > n
                and self.references[r].label != label
                and self._overlaps(p.start, p.end, int(partial[r]), k)
            ):
                return True
        return False

    def _held_anchored(self, p: _Candidate, partial: np.ndarray) -> bool:
        """Whether a whole-activity match ``p`` may be the first part of a longer motion
        (one with a pause in it): a partial match under its threshold, of a reference
        longer than ``p``'s span, began with it, at most ``hold_margin`` times ``p``'s
        score per step (with raw scores)."""
        longer = self._cdp.lengths > p.end - p.start + 1
        began = longer & (partial >= 0) & (partial <= p.start + 2)
        if self.rank == "score":
            began &= self._cdp.partial_scores <= self.hold_margin * p.q
        return bool(np.any(began))

    def _detection(self, c: _Candidate, decided_at: float) -> Detection:
        ref = self.references[c.ref]
        return Detection(
            ref.label,
            "body",
            self.origin + c.start * self.step_s + self.start_offset_s,
            self.origin + c.end * self.step_s + self.end_offset_s,
            float(c.q * ref.threshold) if self.rank == "ratio" else float(c.q),
            decided_at,
        )
