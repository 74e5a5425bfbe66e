"""Training of the paper's per-part method: per-part references and their thresholds.

ALGORITHM.md sections 3-5, the part of :func:`streamrec.training.trainer.train` that is
specific to the per-part spotters (:mod:`streamrec.spotting.parts`). A reference is, per
body part, the symbols of the segments whose midpoint lies in a labelled span
(:func:`symbols_inside`); its threshold is calibrated between the scores it gets on the other
performances of its own motion and on everything else (:func:`calibration_scores`,
:func:`calibrated_patterns`); references are then kept only for the parts that take part in the
motion (:func:`parts_in_use`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from streamrec.events import Symbol
from streamrec.kernels.cdp import CdpState
from streamrec.model import ReferencePattern
from streamrec.model_options import FusionOptions, ThresholdOptions
from streamrec.recording import Label, Recording
from streamrec.spotting.parts.reference import calibrate_threshold


def symbols_inside(symbols: Sequence[Symbol], label: Label) -> list[int]:
    """Indices of the symbols whose segment midpoint lies in the label's span."""
    return [i for i, s in enumerate(symbols) if label.start <= 0.5 * (s.start + s.end) <= label.end]


def calibrated_patterns(
    scored: Sequence[
        tuple[tuple[str, str, tuple[int, ...], int, Label], list[float], list[float], list[float]]
    ],
    opts: ThresholdOptions,
    names: Sequence[str],
) -> tuple[list[ReferencePattern], int]:
    """Thresholds for the references, and how many were left out.

    A reference that matches other motions or idle time about as well as its own motion
    (the ``other_quantile`` of those scores is below ``min_other`` or not above the
    ``own_quantile`` of its own) cannot reject anything and is left out. Where that would
    leave a motion with no reference at all (its strokes are all shared with other
    motions), its references are judged against idle time only, and the fusion tells the
    motions apart by the other parts.
    """

    def separable(own: list[float], other: list[float]) -> bool:
        hi = float(np.quantile(other, opts.other_quantile)) if other else 1.0
        lo = float(np.quantile(own, opts.own_quantile)) if own else 0.0
        return hi >= opts.min_other and hi > lo

    keep = [separable(own, idle + others) for _, own, idle, others in scored]
    kept_labels = {ref[0] for (ref, *_), k in zip(scored, keep, strict=True) if k}
    for i, (ref, own, idle, _) in enumerate(scored):
        if ref[0] not in kept_labels:
            keep[i] = separable(own, idle)
    references = []
    for (ref, own, idle, others), k in zip(scored, keep, strict=True):
        if not k:
            continue
        label, part, symbols, n, lab = ref
        threshold = calibrate_threshold(
            own or [0.0],
            idle + others,
            own_quantile=opts.own_quantile,
            other_quantile=opts.other_quantile,
            position=opts.position,
        )
        source = f"{names[n]}@{lab.start:.3f}-{lab.end:.3f}"
        references.append(ReferencePattern(label, part, symbols, threshold, source))
    return references, len(scored) - len(references)


def calibration_scores(
    refs: Sequence[tuple[str, str, tuple[int, ...], int, Label]],
    streams: Sequence[Sequence[Symbol]],
    labels: Sequence[Sequence[Label]],
) -> tuple[list[list[float]], list[list[float]], list[list[float]]]:
    """Per reference: its best score on each *other* span of its own label, on each
    unlabelled stretch between spans (matches that start inside it), and on each span of
    another label."""
    cdp = CdpState([r[2] for r in refs])
    own: list[list[float]] = [[] for _ in refs]
    idle_scores: list[list[float]] = [[] for _ in refs]
    other: list[list[float]] = [[] for _ in refs]
    for n, stream in enumerate(streams):
        if not stream:
            continue
        cdp.reset()
        scores, starts = cdp.run(np.array([s.symbol for s in stream], np.int64))
        mids = np.array([0.5 * (s.start + s.end) for s in stream])
        region = np.full(len(stream), -1, np.int64)  # which label span each symbol is in
        for j, lab in enumerate(labels[n]):
            region[(mids >= lab.start) & (mids <= lab.end)] = j
        # unlabelled stretches: runs of symbols outside every span, each a region of its own
        idle = np.flatnonzero(region < 0)
        gap_ids = np.cumsum(np.diff(idle, prepend=-2) != 1) - 1
        regions: list[tuple[str | None, Label | None, np.ndarray]] = [
            (lab.label, lab, np.flatnonzero(region == j)) for j, lab in enumerate(labels[n])
        ]
        regions += [(None, None, idle[gap_ids == g]) for g in np.unique(gap_ids)]
        for name, span, where in regions:
            if where.size == 0:
                continue
            sc = scores[where]
            if name is None:
                # only matches lying inside the stretch: one that starts in the labelled
                # span before it and ends just after it is that span's motion
                sc = np.where(starts[where] >= where[0], sc, np.inf)
            best = sc.min(axis=0)
            best = np.where(np.isfinite(best), best, 1.0)
            for k, (label, _, _, src, src_lab) in enumerate(refs):
                if name == label:
                    if not (src == n and span == src_lab):
                        own[k].append(float(best[k]))
                elif name is None:
                    idle_scores[k].append(float(best[k]))
                else:
                    other[k].append(float(best[k]))
    return own, idle_scores, other


def parts_in_use(
    references: list[ReferencePattern],
    recs: Sequence[tuple[Recording, Sequence[Label]]],
    parts: Sequence[str],
    fusion: FusionOptions,
) -> tuple[list[ReferencePattern], dict[str, int], dict[str, list[str]]]:
    """Keep references only where the part takes part in the motion: it has references
    for at least ``active_share`` of the motion's training spans. A body event then needs
    the votes of ``part_fraction`` of those parts (at least one)."""
    spans: dict[str, int] = {}
    for _, labels in recs:
        for lab in labels:
            spans[lab.label] = spans.get(lab.label, 0) + 1
    count: dict[tuple[str, str], int] = {}
    for r in references:
        count[(r.label, r.part)] = count.get((r.label, r.part), 0) + 1
    share = float(fusion.active_share)
    active = {key for key, n in count.items() if n >= share * spans[key[0]]}
    kept = [r for r in references if (r.label, r.part) in active]
    need: dict[str, int] = {}
    moving: dict[str, list[str]] = {}
    for label in sorted(spans):
        moving[label] = [p for p in parts if (label, p) in active]
        if moving[label]:
            n = len(moving[label])
            need[label] = max(1, math.ceil(float(fusion.part_fraction) * n - 1e-9))
        else:
            del moving[label]
    return kept, need, moving
