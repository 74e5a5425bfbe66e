"""Training of the whole-body spotter: symbol distances, body references, thresholds.

- **Symbol distances.** Part ``p``'s table ``D_p[a, b]`` is the DTW distance between the
  first segments of clusters ``a`` and ``b`` (the cluster's founding member), divided by
  ``scale`` and capped at 1. Index ``rest`` (one past the largest cluster count) is the
  rest symbol: 0 against itself, 1 against every cluster.
- **References.** Every labelled span of every training recording: the body states of
  the steps inside it (:mod:`streamrec.stages.body_states`).
- **Thresholds.** Each reference gets the scores of its best match ending near the end
  of every training span (within ``window`` steps): its *own* scores on the other spans of
  its label (from other recordings when there are any, so that thresholds reflect
  unseen performers), and *other* scores on spans of other labels and on unlabelled
  stretches (chunks of ``idle_chunk`` steps, matches starting inside them). The threshold
  is :func:`~streamrec.spotting.parts.spotter.calibrate_threshold` of the two (by default
  half way from the median own score to the 5 % quantile of the others).
- **Span offsets.** A match covers the steps inside a motion, so it starts a little after
  the labelled start and ends a little before the labelled end; the median offsets over
  the own matches are stored (``start_offset_s``, ``end_offset_s``) and added to every
  detected span.
- **Snapping** (at recognition, :mod:`streamrec.stages.snapping`): each detected boundary then
  moves to the nearest breakpoint of a moving part within ``snap_s`` (0 disables).
- **Hold** (at recognition, :class:`~streamrec.spotting.body.spotter.BodySpotter`): with ``hold``,
  a detection waits past its horizon while a longer motion of another label is under way
  over it, so that a composite motion is not cut into the motions it starts with; with
  ``cover``, overlapping detections of different labels compete on how well each explains
  the union of their spans (:mod:`streamrec.spotting.body.spotter`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from streamrec.events import Symbol
from streamrec.recording import Label
from streamrec.spotting.body.activity import Activity, ActivityTracker
from streamrec.spotting.body.spotter import BodyReference
from streamrec.spotting.parts.spotter import calibrate_threshold
from streamrec.stages.body_states import body_states
from streamrec.stages.distance import DtwOptions, dtw
from streamrec.stages.symbolizer import Codebook


def symbol_distances(
    books: Mapping[str, Codebook], parts: Sequence[str], dtw_options: DtwOptions, scale: float
) -> tuple[np.ndarray, int]:
    """Distance tables ``(P, K + 1, K + 1)`` and the rest symbol ``K`` (module docstring)."""
    k_max = max(books[p].n_clusters for p in parts)
    rest = k_max
    tables = np.ones((len(parts), k_max + 1, k_max + 1))
    for i, p in enumerate(parts):
        founders = _founders(books[p])
        for a, seg_a in enumerate(founders):
            tables[i, a, a] = 0.0
            for b in range(a + 1, len(founders)):
                d = min(1.0, dtw(seg_a, founders[b], dtw_options) / scale)
                tables[i, a, b] = tables[i, b, a] = d
        tables[i, rest, rest] = 0.0
    return tables, rest


def _founders(book: Codebook) -> list[np.ndarray]:
    arrays = book.to_arrays()
    first: dict[int, np.ndarray] = {}
    for i, c in enumerate(arrays["cluster"].tolist()):
        if c not in first:
            first[c] = arrays["data"][arrays["offsets"][i] : arrays["offsets"][i + 1]]
    return [first[c] for c in range(book.n_clusters)]


def recording_states(
    symbols: Sequence[Symbol],
    parts: Sequence[str],
    rest: int,
    step_s: float,
    times: np.ndarray,
) -> np.ndarray:
    """Body states of one training recording (steps from its first to its last frame)."""
    return body_states(
        symbols, parts, {p: rest for p in parts}, step_s, float(times[0]), float(times[-1])
    )


def label_steps(lab: Label, origin: float, step_s: float, n: int) -> tuple[int, int]:
    """The first and last of ``n`` steps (from ``origin``, ``step_s`` apart) inside the
    labelled span (``last < first`` where none is)."""
    a = int(np.ceil((lab.start - origin) / step_s - 1e-9))
    b = int(np.floor((lab.end - origin) / step_s + 1e-9))
    return max(0, a), min(n - 1, b)


def body_references(
    states: Sequence[np.ndarray],
    origins: Sequence[float],
    labels: Sequence[Sequence[Label]],
    names: Sequence[str],
    make_cdp: Callable[[list[np.ndarray]], Any],
    options: Mapping[str, Any],
    progress: Callable[[str, int, int], None] | None = None,
    stage: str = "calibrate body",
    offset_labels: Sequence[Sequence[Label]] | None = None,
    moving: Sequence[np.ndarray] | None = None,
) -> tuple[list[BodyReference], int, tuple[float, float], list[int]]:
    """Calibrated references of every labelled span, how many spans were left out (no
    step inside, or the motion is indistinguishable from the others), the median
    offsets ``(start, end)`` from the matched spans to the labelled ones in seconds, and
    the recording each reference comes from (its index).

    ``states`` are per recording the steps (symbol states or pose vectors) and
    ``make_cdp`` builds the CDP over the references' steps
    (:class:`~streamrec.spotting.body.spotter.BodyCdp` or
    :class:`~streamrec.spotting.body.spotter.PoseCdp`).
    ``offset_labels`` (default ``labels``), one per label, are the spans the offsets
    lead to: the labelled spans as given, where ``labels`` were trimmed. ``moving`` (per
    recording, per step: whether the body moves) gives each reference its share of
    moving steps (default 1) and, with ``options["anchor_gap"]`` (steps), says whether
    its span is a whole activity (:func:`_is_whole`).
    """
    step_s = float(options["step_s"])
    gap = int(options.get("anchor_gap", 0))
    activities = [_activities(m, gap) for m in moving] if moving is not None and gap > 0 else []
    raw: list[tuple[str, int, int, int]] = []  # label, recording, first step, last step
    for n, labs in enumerate(labels):
        for lab in labs:
            a, b = label_steps(lab, origins[n], step_s, len(states[n]))
            if b >= a:
                raw.append((lab.label, n, a, b))
    if not raw:
        return [], 0, (0.0, 0.0), []
    seqs = [states[n][a : b + 1] for _, n, a, b in raw]
    cdp = make_cdp(seqs)
    own: list[list[float]] = [[] for _ in raw]
    own_same: list[list[float]] = [[] for _ in raw]
    other: list[list[float]] = [[] for _ in raw]
    offsets: list[tuple[float, float]] = []  # label start / end minus the match's
    win = int(options["window"])
    chunk = int(options["idle_chunk"])
    other_inside = bool(options.get("other_inside", False))
    for n, x in enumerate(states):
        if progress:
            progress(stage, n, len(states))
        if len(x) == 0:
            continue
        cdp.reset()
        scores, starts = cdp.run(x)
        scores = np.where(np.isfinite(scores), scores, 1.0)
        inside = np.zeros(len(x), dtype=bool)
        spans = [(lab.label, *label_steps(lab, origins[n], step_s, len(x))) for lab in labels[n]]
        for _, a, b in spans:
            inside[a : b + 1] = True
        given = labels[n] if offset_labels is None else offset_labels[n]
        for (name, a, b), lab in zip(spans, given, strict=True):
            if b < a:
                continue
            w0 = max(a, b - win)
            window = scores[w0 : b + win + 1]
            best = window.min(axis=0)
            at = w0 + window.argmin(axis=0)
            if other_inside:  # a match anywhere inside another motion is one to reject
                first = max(0, a - win)
                inner = scores[a : b + win + 1]
                inner = np.where(starts[a : b + win + 1] >= first, inner, 1.0)
                best_other = np.minimum(best, inner.min(axis=0))
            else:
                best_other = best
            for k, (label, src, ra, rb) in enumerate(raw):
                if src == n and ra == a and rb == b:
                    continue  # the reference itself
                if name != label:
                    other[k].append(float(best_other[k]))
                    continue
                (own_same if src == n else own)[k].append(float(best[k]))
                if starts[at[k], k] >= 0:
                    s0 = origins[n] + starts[at[k], k] * step_s
                    offsets.append((lab.start - s0, lab.end - (origins[n] + at[k] * step_s)))
        idle = np.flatnonzero(~inside) if options.get("idle", True) else np.zeros(0, np.int64)
        for c in range(0, idle.size, chunk):
            where = idle[c : c + chunk]
            sc = np.where(starts[where] >= where[0], scores[where], 1.0)
            best = sc.min(axis=0)
            for k in range(len(raw)):
                other[k].append(float(best[k]))
    if progress:
        progress(stage, len(states), len(states))
    refs: list[BodyReference] = []
    take_of: list[int] = []
    for k, (label, n, a, b) in enumerate(raw):
        mine = own[k] or own_same[k]
        hi = float(np.quantile(other[k], options["other_quantile"])) if other[k] else 1.0
        lo = float(np.quantile(mine, options["own_quantile"])) if mine else 0.0
        if hi <= lo and options.get("drop", True):
            continue  # matches other motions or idle time as well as its own
        # no other performance of the motion to learn from: nothing says how far another
        # one may lie, so the threshold goes as far as the other motions allow
        alone = not mine and "alone_position" in options
        threshold = calibrate_threshold(
            mine or [0.0],
            other[k],
            own_quantile=options["own_quantile"],
            other_quantile=options["other_quantile"],
            position=options["alone_position"] if alone else options["position"],
            floor=0.01,
            ceiling=1.0,
        )
        t0 = origins[n] + a * step_s
        t1 = origins[n] + b * step_s
        share = float(np.mean(moving[n][a : b + 1])) if moving is not None else 1.0
        whole = bool(activities and _is_whole(a, b, activities[n]))
        refs.append(
            BodyReference(
                label,
                seqs[k],
                threshold,
                f"{names[n]}@{t0:.3f}-{t1:.3f}",
                share,
                whole,
                _longest_pause(moving[n][a : b + 1]) if moving is not None else -1,
            )
        )
        take_of.append(n)
    pads = (0.0, 0.0)
    if offsets:
        med = np.median(np.array(offsets), axis=0)
        pads = (float(med[0]), float(med[1]))
    return refs, len(raw) - len(refs), pads, take_of


def _activities(moving: np.ndarray, gap: int) -> list[Activity]:
    """Every activity of one recording's moving flags (any length)."""
    tracker = ActivityTracker(gap, max(1, len(moving)), min_steps=1)
    found = [tracker.step(k, bool(f)) for k, f in enumerate(moving.tolist())]
    return [a for a in [*found, tracker.close()] if a is not None]


def _longest_pause(moving: np.ndarray) -> int:
    """The longest run of still steps between the first and the last moving one."""
    idx = np.flatnonzero(moving)
    if idx.size < 2:
        return 0
    return int(np.max(np.diff(idx)) - 1)


def _is_whole(a: int, b: int, activities: Sequence[Activity]) -> bool:
    """Whether steps ``a..b`` are one activity: IoU >= 0.5 with one (as events match)."""
    for act in activities:
        inter = min(b, act.end) - max(a, act.start) + 1
        if inter > 0 and inter >= 0.5 * (max(b, act.end) - min(a, act.start) + 1):
            return True
    return False
