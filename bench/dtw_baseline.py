"""The plain DTW template spotter a user would try first (GRT-style), as a baseline.

Features: every marker's position relative to the root marker (``BodyFrameOptions.root``
of the detected skeleton; world coordinates if there is none), all frames, no scaling.
Training: per motion, the *template* is the training example with the least sum of DTW
distances to the other examples of its motion (GRT's template selection); its rejection
threshold is ``mean + k * std`` of those distances (``k = 2``; one example: no rejection
beyond the largest distance between templates). DTW is the textbook one (steps (1,0),
(0,1), (1,1), Euclidean local cost), normalised by the path length.

- :meth:`DtwBaseline.classify`: the clip's label is its nearest template (whole clip
  against whole template).
- :meth:`DtwBaseline.spot`: subsequence DTW frame by frame (a match may start at any
  frame); the frame's candidate is the template of least normalised cost below its
  threshold; a candidate is emitted ``horizon_s`` after its end unless a better one
  overlaps it, and never overlaps an emitted event of its label.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from streamrec.events import Detection
from streamrec.recording import Label, Recording
from streamrec.stages.body_frame import BodyFrameOptions


@numba.njit(cache=True)
def dtw_norm(a: np.ndarray, b: np.ndarray) -> float:
    """DTW of ``(M, D)`` and ``(N, D)`` divided by the path length."""
    m, n = a.shape[0], b.shape[0]
    cost = np.full((m + 1, n + 1), np.inf)
    steps = np.zeros((m + 1, n + 1))
    cost[0, 0] = 0.0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            d = 0.0
            for k in range(a.shape[1]):
                e = a[i - 1, k] - b[j - 1, k]
                d += e * e
            d = np.sqrt(d)
            best, ln = cost[i - 1, j - 1], steps[i - 1, j - 1]
            if cost[i - 1, j] < best:
                best, ln = cost[i - 1, j], steps[i - 1, j]
            if cost[i, j - 1] < best:
                best, ln = cost[i, j - 1], steps[i, j - 1]
            cost[i, j] = best + d
            steps[i, j] = ln + 1
    return cost[m, n] / steps[m, n]


@numba.njit(cache=True)
def subsequence_step(
    x: np.ndarray,
    tmpl: np.ndarray,
    cost: np.ndarray,
    steps: np.ndarray,
    start: np.ndarray,
    t: int,
) -> tuple[float, int]:
    """One input frame ``x`` of subsequence DTW against ``tmpl`` ``(N, D)``; ``cost``,
    ``steps``, ``start`` are the previous column, updated in place. Returns the
    normalised cost of the best match ending here and its start frame."""
    n = tmpl.shape[0]
    prev_c = np.inf  # cost[j-1] of the new column
    prev_s = 0.0
    prev_b = t
    diag_c = 0.0  # the virtual row above: a match may start at this frame
    diag_s = 0.0
    diag_b = t
    for j in range(n):
        d = 0.0
        for k in range(x.shape[0]):
            e = x[k] - tmpl[j, k]
            d += e * e
        d = np.sqrt(d)
        best, ln, b = diag_c, diag_s, diag_b
        if cost[j] < best:  # (t-1, j): the template waits
            best, ln, b = cost[j], steps[j], start[j]
        if prev_c < best:  # (t, j-1): the input waits
            best, ln, b = prev_c, prev_s, prev_b
        diag_c, diag_s, diag_b = cost[j], steps[j], start[j]
        cost[j] = best + d
        steps[j] = ln + 1
        start[j] = b
        prev_c, prev_s, prev_b = cost[j], steps[j], start[j]
    return cost[n - 1] / steps[n - 1], start[n - 1]


def features(rec: Recording) -> np.ndarray:
    """Root-relative positions ``(T, 3 * markers)``; gaps hold the last valid value."""
    pos = rec.positions.copy()
    for p in range(pos.shape[1]):
        ok = ~np.isnan(pos[:, p, 0])
        if not ok.any():
            pos[:, p] = 0.0
            continue
        idx = np.where(ok, np.arange(len(ok)), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(ok))
        idx[:first] = first
        pos[:, p] = pos[idx, p]
    root = BodyFrameOptions.detect(rec.markers).root
    if root is not None:
        pos = pos - pos[:, [rec.marker_index(root)]]
    return np.ascontiguousarray(pos.reshape(len(pos), -1))


class DtwBaseline:
    """One template per motion and a rejection threshold (module docstring); with
    ``every_example``, every training example is a template (with its motion's threshold),
    as many references as the pose method has: for comparing costs, not accuracy."""

    def __init__(self, k: float = 2.0, horizon_s: float = 0.3, every_example: bool = False) -> None:
        self.k = k
        self.horizon_s = horizon_s
        self.every_example = every_example
        self.templates: dict[str, np.ndarray] = {}
        self.thresholds: dict[str, float] = {}
        #: each template's motion
        self.label_of: dict[str, str] = {}

    def fit(self, takes: Sequence[tuple[Recording, Sequence[Label]]]) -> DtwBaseline:
        examples: dict[str, list[np.ndarray]] = {}
        for rec, labels in takes:
            f = features(rec)
            for lab in labels:
                a = int(np.searchsorted(rec.times, lab.start))
                b = int(np.searchsorted(rec.times, lab.end, side="right"))
                if b - a >= 2:
                    examples.setdefault(lab.label, []).append(f[a:b])
        for label, ex in examples.items():
            d = np.array([[dtw_norm(x, y) if i != j else 0.0 for j, y in enumerate(ex)]
                          for i, x in enumerate(ex)])  # fmt: skip
            best = int(np.argmin(d.sum(axis=1)))
            self.templates[label] = ex[best]
            others = np.delete(d[best], best)
            self.thresholds[label] = (
                float(others.mean() + self.k * others.std()) if others.size else np.inf
            )
        if any(np.isinf(v) for v in self.thresholds.values()):  # single examples
            cross = [dtw_norm(a, b) for a in self.templates.values() for b in
                     self.templates.values() if a is not b]  # fmt: skip
            fallback = float(np.median(cross)) if cross else 1.0
            self.thresholds = {k: (fallback if np.isinf(v) else v)
                               for k, v in self.thresholds.items()}  # fmt: skip
        self.label_of = {k: k for k in self.templates}
        if self.every_example:
            names = {f"{label}#{i}": (label, x) for label, ex in examples.items()
                     for i, x in enumerate(ex)}  # fmt: skip
            self.templates = {n: x for n, (_, x) in names.items()}
            self.thresholds = {n: self.thresholds[label] for n, (label, _) in names.items()}
            self.label_of = {n: label for n, (label, _) in names.items()}
        return self

    def classify(self, rec: Recording) -> str:
        f = features(rec)
        return self.label_of[min(self.templates, key=lambda k: dtw_norm(f, self.templates[k]))]

    def spot(self, rec: Recording) -> list[Detection]:
        f = features(rec)
        names = list(self.templates)
        state = [
            (np.full(len(self.templates[k]), np.inf), np.zeros(len(self.templates[k])),
             np.zeros(len(self.templates[k]), np.int64))
            for k in names
        ]  # fmt: skip
        pending: list[tuple[float, int, int, int]] = []  # cost, label index, start, end
        emitted: list[tuple[int, int, str]] = []
        out: list[Detection] = []
        horizon = max(1, round(self.horizon_s * rec.fps))
        times = rec.times

        def overlaps(a0: int, a1: int, b0: int, b1: int) -> bool:
            return min(a1, b1) - max(a0, b0) > 0.3 * (min(a1 - a0, b1 - b0) + 1)

        def confirm(t: int | None) -> None:
            nonlocal pending
            keep = []
            for c in pending:
                if t is not None and t - c[3] < horizon:
                    keep.append(c)
                    continue
                label = self.label_of[names[c[1]]]
                if any(lab == label and min(c[3], e) >= max(c[2], s) for s, e, lab in emitted):
                    continue
                emitted.append((c[2], c[3], label))
                decided = times[t] if t is not None else times[-1]
                out.append(Detection(label, "body", float(times[c[2]]),
                                     float(times[c[3]]), c[0], float(decided)))  # fmt: skip
            pending = keep

        for t in range(len(f)):
            best = (np.inf, -1, -1)
            for i, k in enumerate(names):
                c, s = subsequence_step(f[t], self.templates[k], *state[i], t)
                if c < self.thresholds[k] and c < best[0]:
                    best = (c, i, int(s))
            if best[1] >= 0:
                cand = (best[0], best[1], best[2], t)
                rivals = [p for p in pending if overlaps(cand[2], t, p[2], p[3])]
                if all(cand[0] < p[0] for p in rivals):
                    pending = [p for p in pending if p not in rivals] + [cand]
            confirm(t)
        confirm(None)
        return out
