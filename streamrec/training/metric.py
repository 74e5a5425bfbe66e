"""A distance for pose references learned from the training examples: what tells motions
apart counts, what differs between performances of one motion counts less.

The pose method compares poses on the training poses' principal axes, where every axis
counts by how much the body moves along it. But much of that movement is how one person
does a motion differently from another (arm height, reach, a lean), and a small
difference can be what tells two motions apart. From the training spans:

- *within*: the differences between the steps of two performances of one motion, aligned
  by DTW (:func:`~streamrec.kernels.alignment.warping_path`), the two from different
  recordings (what differs between takes and performers; two performances in one take
  are what the thresholds are calibrated on, and a distance that shrank their
  differences would make those thresholds too tight for anybody else);
- *between*: the same for pairs of performances of different motions.

With ``W`` and ``B`` their second moments, ``W`` shrunk towards a multiple of the
identity (``shrink``: 1 trusts none of its shape, which few examples cannot estimate),
the transform is ``T = W^-1/2 U L^1/2`` with ``U L U^T`` the eigen-decomposition of
``W^-1/2 B W^-1/2``: Fisher's discriminant on aligned differences. It is scaled so the
training poses keep their total variance (the thresholds are calibrated after it, on the
transformed poses). With fewer pairs of either kind than the poses have dimensions (one
take, or one example a motion) the estimate would fit the examples, not the motions,
and there is no transform.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from streamrec.errors import ConfigError
from streamrec.kernels.alignment import warping_path
from streamrec.recording import Label
from streamrec.training.body import label_steps

#: At most this many pairs of performances per motion for ``W``, and in all for ``B``.
MAX_PAIRS_PER_MOTION = 200
MAX_PAIRS_BETWEEN = 3000


@dataclass(frozen=True)
class MotionMetric:
    """The learned transform ``(d, d)`` (``None``: not learned) and what it came from."""

    transform: np.ndarray | None
    within_pairs: int
    between_pairs: int
    #: the motions with a second performance from another recording
    across_recordings: int
    #: why there is no transform (``""`` where there is one)
    why_not: str = ""

    def summary(self) -> str:
        if self.transform is None:
            return f"pose metric: not learned ({self.why_not}): plain pose distances"
        return (
            f"pose metric: learned from {self.within_pairs} pairs of one motion "
            f"({self.across_recordings} motions with examples in several recordings) and "
            f"{self.between_pairs} pairs of different motions"
        )


def _spans(
    poses: Sequence[np.ndarray],
    origins: Sequence[float],
    labels: Sequence[Sequence[Label]],
    step_s: float,
) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Per motion, ``(recording, steps)`` of each labelled span of 3 steps or more."""
    out: dict[str, list[tuple[int, np.ndarray]]] = {}
    for n, labs in enumerate(labels):
        for lab in labs:
            a, b = label_steps(lab, origins[n], step_s, len(poses[n]))
            if b - a >= 2:
                out.setdefault(lab.label, []).append((n, poses[n][a : b + 1]))
    return out


def _aligned(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    path = warping_path(x, y)
    return x[path[:, 0]] - y[path[:, 1]]


def _pairs(
    n: int, k: int, rng: np.random.Generator, keep: Callable[[int, int], bool]
) -> list[tuple[int, int]]:
    """Up to ``k`` distinct pairs ``i < j < n`` with ``keep(i, j)``: all of them where
    there are few, else drawn at random (never listing the ``n^2 / 2``)."""
    if n * (n - 1) // 2 <= 4 * k:
        every = [(i, j) for i in range(n) for j in range(i + 1, n) if keep(i, j)]
        if len(every) <= k:
            return every
        return [every[i] for i in sorted(rng.choice(len(every), k, replace=False).tolist())]
    chosen: set[tuple[int, int]] = set()
    for _ in range(20 * k):
        i, j = sorted(rng.choice(n, 2, replace=False).tolist())
        if keep(i, j):
            chosen.add((i, j))
            if len(chosen) == k:
                break
    return sorted(chosen)


def _differ(keys: Sequence[object]) -> Callable[[int, int], bool]:
    """The rule "items ``i`` and ``j`` have different keys"."""
    return lambda i, j: keys[i] != keys[j]


def _inverse_sqrt(m: np.ndarray) -> np.ndarray:
    vals, vecs = np.linalg.eigh(m)
    return np.asarray(vecs @ np.diag(np.maximum(vals, 1e-12) ** -0.5) @ vecs.T)


def motion_metric(
    poses: Sequence[np.ndarray],
    origins: Sequence[float],
    labels: Sequence[Sequence[Label]],
    step_s: float,
    shrink: float,
    progress: Callable[[str, int, int], None] | None = None,
) -> MotionMetric:
    """The transform of the projected training ``poses`` (per recording, steps from
    ``origins``) under their ``labels`` (module docstring); seeded, so training twice
    gives the same model."""
    if not 0.0 <= shrink <= 1.0:
        raise ConfigError(f"pose metric_shrink must be a number in [0, 1], got {shrink!r}")
    spans = _spans(poses, origins, labels, step_s)
    rng = np.random.default_rng(0)
    within: list[tuple[np.ndarray, np.ndarray]] = []
    across = 0
    for seqs in spans.values():
        recordings = [n for n, _ in seqs]
        apart = _pairs(len(seqs), MAX_PAIRS_PER_MOTION, rng, _differ(recordings))
        across += bool(apart)
        within += [(seqs[i][1], seqs[j][1]) for i, j in apart]
    flat = [(label, x) for label, seqs in spans.items() for _, x in seqs]
    others = _pairs(len(flat), MAX_PAIRS_BETWEEN, rng, _differ([label for label, _ in flat]))
    between = [(flat[i][1], flat[j][1]) for i, j in others]
    dims = poses[0].shape[1] if poses else 0
    counts = (len(within), len(between), across)
    if len(within) < max(dims, 1) or len(between) < max(dims, 1):
        why = (f"{len(within)} pairs of one motion in different recordings, {len(between)} "
               f"of different motions: too few for {dims} axes")  # fmt: skip
        return MotionMetric(None, *counts, why_not=why)
    moments = []
    for name, pairs_ in (("within", within), ("between", between)):
        total, count = 0.0, 0
        for k, (x, y) in enumerate(pairs_):
            if progress and k % 100 == 0:
                progress(f"pose metric ({name})", k, len(pairs_))
            d = _aligned(x, y)
            total = total + d.T @ d
            count += len(d)
        moments.append(np.asarray(total) / count)
    w, b = moments
    w = (1.0 - shrink) * w + shrink * (np.trace(w) / dims) * np.eye(dims)
    wi = _inverse_sqrt(w)
    lam, u = np.linalg.eigh(wi @ b @ wi)
    t = wi @ u @ np.diag(np.sqrt(np.maximum(lam, 0.0)))
    x = np.concatenate([p for p in poses if len(p)])
    before = float(((x - x.mean(axis=0)) ** 2).sum(axis=1).mean())
    y = x @ t
    after = float(((y - y.mean(axis=0)) ** 2).sum(axis=1).mean())
    if not (after > 0 and before > 0):
        return MotionMetric(None, *counts, why_not="the training poses do not move")
    return MotionMetric(np.ascontiguousarray(t * np.sqrt(before / after)), *counts)
