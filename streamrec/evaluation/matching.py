"""Detections against the truth: event matching and event scores, and action points.

:func:`match_events` pairs detections with labelled motions one-to-one (:class:`Match`);
:func:`event_scores` gives event precision / recall / F1, boundary error, latency and the
confusion table; :func:`action_point_scores` scores detections against MSRC-12 style action
points. The shared conventions are those of :mod:`streamrec.evaluation.metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from streamrec.errors import ConfigError, InputError
from streamrec.evaluation.conventions import (
    IOU_SLACK,
    NONE,
    check_iou,
    detection_iou,
    is_number,
    mean_or_none,
    prf,
    select,
)
from streamrec.events import Detection
from streamrec.recording import Label


@dataclass(frozen=True)
class Match:
    """A detection paired with the labelled motion it found, and their IoU."""

    detection: Detection
    label: Label
    iou: float


# -- events -------------------------------------------------------------------------------


def match_events(
    detections: Iterable[Detection],
    labels: Iterable[Label],
    iou: float = 0.5,
    *,
    part: str | None = None,
) -> list[Match]:
    """One-to-one greedy matching of detections to labelled motions of the same name.

    Candidate pairs are every (detection, label) with equal ``label`` and
    ``IoU >= iou`` (:func:`iou`, with :data:`IOU_SLACK`). They are taken best first, by
    IoU descending, then by the mean absolute boundary error ascending, then by label
    order (start, end, position given), then detection order (position given); a pair is
    kept when neither side is matched yet. ``part`` keeps only detections of that part
    (e.g. ``"body"``); ``None`` takes them all. Returns the matches in label order.
    """
    thr = check_iou(iou)
    dets = select(detections, part)
    truths = sorted(enumerate(labels), key=lambda il: (il[1].start, il[1].end, il[0]))
    ordered = [lab for _, lab in truths]
    return [
        Match(dets[i], ordered[j], v) for j, i, v in _greedy(dets, ordered, thr, same_label=True)
    ]


def _greedy(
    dets: Sequence[Detection], truths: Sequence[Label], thr: float, *, same_label: bool
) -> list[tuple[int, int, float]]:
    """``(label index, detection index, IoU)`` of the greedy matching, in label order."""
    pairs: list[tuple[float, float, int, int]] = []
    for j, lab in enumerate(truths):
        for i, d in enumerate(dets):
            if same_label and d.label != lab.label:
                continue
            v = detection_iou(d, lab)
            if v >= thr - IOU_SLACK:
                err = (abs(d.start - lab.start) + abs(d.end - lab.end)) / 2.0
                pairs.append((-v, err, j, i))
    pairs.sort()
    used_d: set[int] = set()
    used_l: set[int] = set()
    out: list[tuple[int, int, float]] = []
    for neg, _, j, i in pairs:
        if i in used_d or j in used_l:
            continue
        used_d.add(i)
        used_l.add(j)
        out.append((j, i, -neg))
    out.sort()
    return out


def event_scores(
    detections: Iterable[Detection],
    labels: Iterable[Label],
    iou: float = 0.5,
    *,
    part: str | None = None,
) -> dict[str, Any]:
    """Event precision / recall / F1, boundary error and latency of ``detections``.

    Matches are those of :func:`match_events` (same label, IoU >= ``iou``, one-to-one).

    - ``event_precision`` = matched / detections, ``event_recall`` = matched / labels,
      ``event_f1`` their harmonic mean (vacuous convention of
      :mod:`streamrec.evaluation.metrics`);
    - ``boundary_error_s``: mean over matches of ``(|d.start - l.start| + |d.end -
      l.end|) / 2`` seconds (``None`` with no match);
    - ``latency_s``: mean over matches of ``d.decided_at - l.end`` seconds, the time from
      the true end of the motion to the emission of its event (negative if it came
      before the end; ``None`` with no match);
    - ``per_label``: per motion name (in either input) ``precision``, ``recall``, ``f1``,
      ``n_detections``, ``n_labels``, ``n_matched``;
    - ``confusion``: ``{true: {detected: count}}`` (non-zero counts only). Matches are on
      the diagonal; the unmatched detections and labels are then paired one-to-one
      regardless of name by the same greedy rule (IoU >= ``iou``): these are
      substitutions ``true -> detected``; labels still unmatched count as ``true ->``
      :data:`NONE` (missed), detections still unmatched as :data:`NONE` ``-> detected``
      (false alarms).

    Also returns ``n_detections``, ``n_labels``, ``n_matched``, ``iou`` and ``part``.
    """
    thr = check_iou(iou)
    dets = select(detections, part)
    truths = sorted(labels, key=lambda lab: (lab.start, lab.end))
    pairs = _greedy(dets, truths, thr, same_label=True)
    matches = [Match(dets[i], truths[j], v) for j, i, v in pairs]
    done_d = {i for _, i, _ in pairs}
    done_l = {j for j, _, _ in pairs}
    rest_d = [d for i, d in enumerate(dets) if i not in done_d]
    rest_l = [lab for j, lab in enumerate(truths) if j not in done_l]
    swap_pairs = _greedy(rest_d, rest_l, thr, same_label=False)
    swaps = [Match(rest_d[i], rest_l[j], v) for j, i, v in swap_pairs]
    confusion: dict[str, dict[str, int]] = {}

    def count(true: str, got: str) -> None:
        row = confusion.setdefault(true, {})
        row[got] = row.get(got, 0) + 1

    for m in (*matches, *swaps):
        count(m.label.label, m.detection.label)
    swapped_d = {i for _, i, _ in swap_pairs}
    swapped_l = {j for j, _, _ in swap_pairs}
    for j, lab in enumerate(rest_l):
        if j not in swapped_l:
            count(lab.label, NONE)
    for i, d in enumerate(rest_d):
        if i not in swapped_d:
            count(NONE, d.label)

    names = sorted({d.label for d in dets} | {lab.label for lab in truths})
    per_label: dict[str, dict[str, Any]] = {}
    for name in names:
        nd = sum(d.label == name for d in dets)
        nl = sum(lab.label == name for lab in truths)
        nm = sum(m.label.label == name for m in matches)
        p, r, f = prf(nm, nd, nl)
        per_label[name] = {
            "precision": p,
            "recall": r,
            "f1": f,
            "n_detections": nd,
            "n_labels": nl,
            "n_matched": nm,
        }
    p, r, f = prf(len(matches), len(dets), len(truths))
    return {
        "event_precision": p,
        "event_recall": r,
        "event_f1": f,
        "boundary_error_s": mean_or_none(
            (abs(m.detection.start - m.label.start) + abs(m.detection.end - m.label.end)) / 2.0
            for m in matches
        ),
        "latency_s": mean_or_none(m.detection.decided_at - m.label.end for m in matches),
        "n_detections": len(dets),
        "n_labels": len(truths),
        "n_matched": len(matches),
        "per_label": per_label,
        "confusion": {t: dict(sorted(row.items())) for t, row in sorted(confusion.items())},
        "iou": thr,
        "part": part,
    }


# -- action points (MSRC-12) ------------------------------------------------------------------


def action_point_scores(
    detections: Iterable[Detection],
    points: Iterable[tuple[float, str]],
    tolerance_s: float = 0.0,
    *,
    part: str | None = None,
) -> dict[str, Any]:
    """Precision / recall / F1 against action points ``(time, gesture)``, MSRC-12 style.

    A detection *hits* an action point of the same gesture whose time lies in
    ``[start - tolerance_s, end + tolerance_s]``; each detection hits at most one point and
    each point is hit at most once. The pairing is a maximum one-to-one matching, computed
    per gesture by the interval-point greedy: detections in order of ``end`` (then
    ``start``, then position given), each takes the earliest unmatched point it contains.

    ``precision`` = hits / detections, ``recall`` = hits / points, ``f1`` (vacuous
    convention of :mod:`streamrec.evaluation.metrics`); ``latency_s`` is the mean over hits of
    ``decided_at - point time`` (``None`` with no hit); ``per_label`` gives ``precision``,
    ``recall``, ``f1``, ``n_detections``, ``n_points``, ``n_hits`` per gesture. ``part``
    keeps only detections of that part.
    """
    if not (is_number(tolerance_s) and math.isfinite(tolerance_s) and tolerance_s >= 0):
        raise ConfigError(f"tolerance_s must be a finite number >= 0, got {tolerance_s!r}")
    dets = select(detections, part)
    pts: list[tuple[float, str]] = []
    for point in points:
        t, name = point
        if not (is_number(t) and math.isfinite(t)) or not isinstance(name, str) or not name:
            raise InputError(f"action point must be (finite time, gesture name), got {point!r}")
        pts.append((float(t), name))
    names = sorted({d.label for d in dets} | {n for _, n in pts})
    hits: list[tuple[Detection, float]] = []
    per_label: dict[str, dict[str, Any]] = {}
    for name in names:
        mine = sorted(
            ((i, d) for i, d in enumerate(dets) if d.label == name),
            key=lambda id_: (id_[1].end, id_[1].start, id_[0]),
        )
        times = sorted(t for t, n in pts if n == name)
        free = [True] * len(times)
        n_hits = 0
        for _, d in mine:
            lo, hi = d.start - tolerance_s, d.end + tolerance_s
            for k, t in enumerate(times):
                if free[k] and lo <= t <= hi:
                    free[k] = False
                    hits.append((d, t))
                    n_hits += 1
                    break
        p, r, f = prf(n_hits, len(mine), len(times))
        per_label[name] = {
            "precision": p,
            "recall": r,
            "f1": f,
            "n_detections": len(mine),
            "n_points": len(times),
            "n_hits": n_hits,
        }
    p, r, f = prf(len(hits), len(dets), len(pts))
    return {
        "precision": p,
        "recall": r,
        "f1": f,
        "latency_s": mean_or_none(d.decided_at - t for d, t in hits),
        "n_detections": len(dets),
        "n_points": len(pts),
        "n_hits": len(hits),
        "per_label": per_label,
        "tolerance_s": float(tolerance_s),
        "part": part,
    }
