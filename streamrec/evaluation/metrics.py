"""How well recognition worked: the paper's measures (Tables 1 and 2) and event scores.

Pure functions over events (:class:`~streamrec.events.Detection`, segments / symbols) and
ground truth (:class:`~streamrec.recording.Label`, action points); each docstring states its
definition exactly. Conventions shared by all of them:

- spans are closed intervals ``[start, end]`` in seconds; a zero-length span is allowed;
- a ratio ``a / b`` whose denominator counts *claims* or *truths* follows the vacuous
  convention: precision is 1.0 when nothing was detected (no false alarm was made), recall
  is 1.0 when there was nothing to find (nothing was missed), and F1 = 2PR / (P + R) is 0.0
  when P + R = 0. So no detections and no labels give P = R = F1 = 1; no detections but
  some labels give P = 1, R = 0, F1 = 0;
- an average over an empty set (accuracy of zero segments, boundary error or latency with
  no match) is ``None``, never NaN, so results serialise as plain JSON;
- :data:`NONE` stands for "no label" (idle, unlabelled, missed, false alarm) in confusion
  tables.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from streamrec.errors import ConfigError, InputError
from streamrec.events import Detection
from streamrec.recording import Label

#: The label of "nothing": idle or unlabelled time, a missed motion, a false alarm.
NONE = "(none)"

#: Slack on the IoU threshold so that spans written in decimal seconds (0.1, 0.3) that
#: overlap by exactly the threshold are not lost to rounding.
IOU_SLACK = 1e-9


class TimedSegment(Protocol):
    """What :func:`segment_accuracy` needs of a segment: a :class:`Symbol` or a
    :class:`Segment` of :mod:`streamrec.events` will do."""

    @property
    def part(self) -> str: ...
    @property
    def start(self) -> float: ...
    @property
    def end(self) -> float: ...
    @property
    def rest(self) -> bool: ...


@dataclass(frozen=True)
class Match:
    """A detection paired with the labelled motion it found, and their IoU."""

    detection: Detection
    label: Label
    iou: float


# -- spans ----------------------------------------------------------------------------------


def iou(a_start: float, a_end: float, b_start: float, b_end: float) -> float:
    """Intersection over union of ``[a_start, a_end]`` and ``[b_start, b_end]``.

    ``|a ∩ b| / |a ∪ b|`` with ``|a ∪ b| = |a| + |b| - |a ∩ b|``. Two zero-length spans
    give 1 if they are the same instant, else 0; a zero-length span against a longer one
    gives 0 (its intersection has no length).
    """
    inter = max(0.0, min(a_end, b_end) - max(a_start, b_start))
    union = (a_end - a_start) + (b_end - b_start) - inter
    if union <= 0:
        return 1.0 if a_start == b_start and a_end == b_end else 0.0
    return inter / union


def prf(n_matched: int, n_detections: int, n_truths: int) -> tuple[float, float, float]:
    """Precision, recall, F1 with the vacuous convention of the module docstring."""
    p = n_matched / n_detections if n_detections else 1.0
    r = n_matched / n_truths if n_truths else 1.0
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


# -- segment accuracy (Table 2) ---------------------------------------------------------------


def segment_accuracy(
    segments: Mapping[str, Sequence[TimedSegment]] | Iterable[TimedSegment],
    detections: Iterable[Detection],
    labels: Iterable[Label],
    *,
    use: Literal["part", "body"] = "part",
    labelled_only: bool = False,
    include_rest: bool = True,
) -> dict[str, Any]:
    """The paper's recognition accuracy (Table 2): correctly labelled segments / segments.

    ``segments`` are the input's segments (or symbols) per body part, as a mapping
    ``part -> segments`` or a flat iterable grouped by ``segment.part``. For a segment
    with midpoint ``m = (start + end) / 2``:

    - its *true* label is that of the label whose span contains ``m`` (ends included); if
      several do, the one whose centre is nearest ``m`` (ties: the first given); if none,
      ``None`` (idle / unlabelled);
    - its *predicted* label is that of the detection containing ``m`` (ends included),
      taken among the detections of the segment's part when ``use="part"``, or among the
      fused ``part == "body"`` detections when ``use="body"``; if several, the one of
      lowest score (ties: the first given); if none, ``None``.

    It is correct when the two are equal, so a segment of idle time is correct when nothing
    was detected there. ``labelled_only=True`` leaves out the segments whose true label is
    ``None``; ``include_rest=False`` leaves out segments with ``rest`` set.

    Returns ``{"overall", "per_part", "n_segments", "n_correct", "use", "labelled_only"}``:
    per part the accuracy (``None`` for a part with no counted segment) and the counts;
    ``overall`` is the accuracy over the segments of all parts pooled.
    """
    if use not in ("part", "body"):
        raise ConfigError(f"segment_accuracy use must be 'part' or 'body', got {use!r}")
    by_part = _segments_by_part(segments)
    truths = list(labels)
    dets = [_checked(d) for d in detections]
    per_part: dict[str, float | None] = {}
    n_segments: dict[str, int] = {}
    n_correct: dict[str, int] = {}
    for part, segs in by_part.items():
        want = "body" if use == "body" else part
        own = [d for d in dets if d.part == want]
        n = c = 0
        for s in segs:
            if s.rest and not include_rest:
                continue
            m = (s.start + s.end) / 2.0
            true = _label_at(truths, m)
            if true is None and labelled_only:
                continue
            n += 1
            c += _detection_at(own, m) == true
        per_part[part] = c / n if n else None
        n_segments[part] = n
        n_correct[part] = c
    total, good = sum(n_segments.values()), sum(n_correct.values())
    return {
        "overall": good / total if total else None,
        "per_part": per_part,
        "n_segments": n_segments,
        "n_correct": n_correct,
        "use": use,
        "labelled_only": labelled_only,
    }


def _segments_by_part(
    segments: Mapping[str, Sequence[TimedSegment]] | Iterable[TimedSegment],
) -> dict[str, list[TimedSegment]]:
    if isinstance(segments, Mapping):
        return {str(p): list(s) for p, s in segments.items()}
    out: dict[str, list[TimedSegment]] = {}
    for s in segments:
        out.setdefault(s.part, []).append(s)
    return out


def _label_at(labels: Sequence[Label], t: float) -> str | None:
    best: Label | None = None
    best_dist = math.inf
    for lab in labels:
        if lab.start <= t <= lab.end:
            dist = abs((lab.start + lab.end) / 2.0 - t)
            if dist < best_dist:
                best, best_dist = lab, dist
    return best.label if best is not None else None


def _detection_at(detections: Sequence[Detection], t: float) -> str | None:
    best: Detection | None = None
    for d in detections:
        if d.start <= t <= d.end and (best is None or d.score < best.score):
            best = d
    return best.label if best is not None else None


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
    thr = _check_iou(iou)
    dets = _select(detections, part)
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
            v = _iou(d, lab)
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
      ``event_f1`` their harmonic mean (vacuous convention of the module docstring);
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
    thr = _check_iou(iou)
    dets = _select(detections, part)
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
        "boundary_error_s": _mean(
            (abs(m.detection.start - m.label.start) + abs(m.detection.end - m.label.end)) / 2.0
            for m in matches
        ),
        "latency_s": _mean(m.detection.decided_at - m.label.end for m in matches),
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
    convention of the module docstring); ``latency_s`` is the mean over hits of
    ``decided_at - point time`` (``None`` with no hit); ``per_label`` gives ``precision``,
    ``recall``, ``f1``, ``n_detections``, ``n_points``, ``n_hits`` per gesture. ``part``
    keeps only detections of that part.
    """
    if not (_is_number(tolerance_s) and math.isfinite(tolerance_s) and tolerance_s >= 0):
        raise ConfigError(f"tolerance_s must be a finite number >= 0, got {tolerance_s!r}")
    dets = _select(detections, part)
    pts: list[tuple[float, str]] = []
    for point in points:
        t, name = point
        if not (_is_number(t) and math.isfinite(t)) or not isinstance(name, str) or not name:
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
        "latency_s": _mean(d.decided_at - t for d, t in hits),
        "n_detections": len(dets),
        "n_points": len(pts),
        "n_hits": len(hits),
        "per_label": per_label,
        "tolerance_s": float(tolerance_s),
        "part": part,
    }


# -- clustering (Table 1) ---------------------------------------------------------------------


def clustering_table(
    parts: Sequence[str],
    n_segments: Mapping[str, int] | Sequence[int],
    n_clusters: Mapping[str, int] | Sequence[int],
    n_misclassified: Mapping[str, int] | Sequence[int],
) -> dict[str, Any]:
    """The paper's Table 1: per body part, segments, clusters and misclassified segments.

    Each count is a mapping ``part -> count`` or a sequence aligned with ``parts``.
    Per part (and in ``total``, the sums over parts) the result holds ``segments``,
    ``clusters``, ``misclassified``, ``misclassified_rate`` = misclassified / segments and
    ``segments_per_cluster`` = segments / clusters (``None`` when the denominator is 0).
    """
    names = [str(p) for p in parts]
    if len(set(names)) != len(names):
        raise ConfigError(f"clustering_table parts must be distinct, got {names}")
    cols = {
        "segments": _aligned("n_segments", names, n_segments),
        "clusters": _aligned("n_clusters", names, n_clusters),
        "misclassified": _aligned("n_misclassified", names, n_misclassified),
    }
    per_part: dict[str, dict[str, Any]] = {}
    for i, p in enumerate(names):
        s, c, m = (cols[k][i] for k in ("segments", "clusters", "misclassified"))
        if c > s or m > s:
            raise ConfigError(
                f"part {p!r}: {c} clusters and {m} misclassified segments cannot exceed its "
                f"{s} segments"
            )
        per_part[p] = _cluster_row(s, c, m)
    total = _cluster_row(*(sum(cols[k]) for k in ("segments", "clusters", "misclassified")))
    return {"per_part": per_part, "total": total}


def _cluster_row(s: int, c: int, m: int) -> dict[str, Any]:
    return {
        "segments": s,
        "clusters": c,
        "misclassified": m,
        "misclassified_rate": m / s if s else None,
        "segments_per_cluster": s / c if c else None,
    }


def _aligned(name: str, parts: list[str], counts: Mapping[str, int] | Sequence[int]) -> list[int]:
    if isinstance(counts, Mapping):
        missing = [p for p in parts if p not in counts]
        if missing:
            raise ConfigError(f"clustering_table {name} has no count for parts {missing}")
        values = [counts[p] for p in parts]
    else:
        values = list(counts)
        if len(values) != len(parts):
            raise ConfigError(
                f"clustering_table {name} has {len(values)} counts for {len(parts)} parts"
            )
    for p, v in zip(parts, values, strict=True):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ConfigError(f"clustering_table {name} of {p!r} must be an int >= 0, got {v!r}")
    return values


# -- everything at once, and a table of it ---------------------------------------------------


def evaluate(
    detections: Iterable[Detection],
    labels: Iterable[Label] | None = None,
    *,
    segments: Mapping[str, Sequence[TimedSegment]] | Iterable[TimedSegment] | None = None,
    points: Iterable[tuple[float, str]] | None = None,
    iou: float = 0.5,
    tolerance_s: float = 0.0,
    part: str | None = None,
    use: Literal["part", "body"] = "part",
    labelled_only: bool = False,
) -> dict[str, Any]:
    """The measures the ground truth allows, keyed ``"events"`` (:func:`event_scores`, with
    ``labels``), ``"segments"`` (:func:`segment_accuracy`, with ``labels`` and
    ``segments``) and ``"action_points"`` (:func:`action_point_scores`, with ``points``).

    ``part`` selects the detections scored as events and against action points.
    """
    dets = list(detections)
    out: dict[str, Any] = {}
    if labels is not None:
        truths = list(labels)
        out["events"] = event_scores(dets, truths, iou, part=part)
        if segments is not None:
            out["segments"] = segment_accuracy(
                segments, dets, truths, use=use, labelled_only=labelled_only
            )
    if points is not None:
        out["action_points"] = action_point_scores(dets, points, tolerance_s, part=part)
    return out


def format_table(result: Mapping[str, Any]) -> str:
    """A plain-text report of :func:`evaluate`'s output, or of the result of any one of
    :func:`segment_accuracy`, :func:`event_scores`, :func:`action_point_scores` or
    :func:`clustering_table` (or a mapping holding them under ``"segments"``,
    ``"events"``, ``"action_points"``, ``"clustering"``)."""
    sections: list[str] = []
    keyed = {
        k: result[k] for k in ("clustering", "segments", "events", "action_points") if k in result
    }
    if not keyed:
        if "event_f1" in result:
            keyed = {"events": result}
        elif "overall" in result:
            keyed = {"segments": result}
        elif "n_points" in result:
            keyed = {"action_points": result}
        elif "total" in result and "per_part" in result:
            keyed = {"clustering": result}
        else:
            raise ConfigError(f"format_table: not a metrics result (keys {sorted(result)})")
    render = {
        "clustering": _format_clustering,
        "segments": _format_segments,
        "events": _format_events,
        "action_points": _format_points,
    }
    for key, value in keyed.items():
        sections.append(render[key](value))
    return "\n\n".join(sections) + "\n"


def _format_clustering(r: Mapping[str, Any]) -> str:
    rows = [
        [p, v["segments"], v["clusters"], v["misclassified"], _pct(v["misclassified_rate"])]
        for p, v in r["per_part"].items()
    ]
    t = r["total"]
    rows.append(
        ["total", t["segments"], t["clusters"], t["misclassified"], _pct(t["misclassified_rate"])]
    )
    head = ["part", "segments", "clusters", "misclassified", "rate"]
    return "Clustering (Table 1)\n" + _grid(head, rows, total=True)


def _format_segments(r: Mapping[str, Any]) -> str:
    rows = [
        [p, r["n_segments"][p], r["n_correct"][p], _pct(acc)] for p, acc in r["per_part"].items()
    ]
    rows.append(
        ["overall", sum(r["n_segments"].values()), sum(r["n_correct"].values()), _pct(r["overall"])]
    )
    whose = "each part" if r["use"] == "part" else "the body"
    title = f"Segment accuracy (Table 2; detections of {whose}"
    title += ", labelled segments only)" if r.get("labelled_only") else ")"
    return title + "\n" + _grid(["part", "segments", "correct", "accuracy"], rows, total=True)


def _score_rows(
    r: Mapping[str, Any], counts: Sequence[str], totals: Sequence[str]
) -> list[list[Any]]:
    """One table row per label (its ``counts`` and precision / recall / F1), then ``all``
    with the result's own counts and its ``totals`` keys for precision / recall / F1."""
    rows: list[list[Any]] = [
        [name, *(v[k] for k in counts), _num(v["precision"]), _num(v["recall"]), _num(v["f1"])]
        for name, v in r["per_label"].items()
    ]
    rows.append(["all", *(r[k] for k in counts), *(_num(r[k]) for k in totals)])
    return rows


def _format_events(r: Mapping[str, Any]) -> str:
    head = ["label", "labels", "detections", "matched", "precision", "recall", "F1"]
    counts = ("n_labels", "n_detections", "n_matched")
    rows = _score_rows(r, counts, ("event_precision", "event_recall", "event_f1"))
    which = f", part {r['part']}" if r.get("part") else ""
    lines = [f"Events (IoU >= {r['iou']:g}{which})", _grid(head, rows, total=True)]
    lines.append(f"boundary error {_secs(r['boundary_error_s'])}   latency {_secs(r['latency_s'])}")
    confusion: Mapping[str, Mapping[str, int]] = r["confusion"]
    if confusion:
        names = sorted(({g for row in confusion.values() for g in row} | set(confusion)) - {NONE})
        got = [*names, NONE]
        crow = [[t, *(confusion.get(t, {}).get(g, 0) or "." for g in got)] for t in got]
        lines.append("")
        lines.append("Confusion (rows: truth, columns: detected)")
        lines.append(_grid(["", *got], crow))
    return "\n".join(lines)


def _format_points(r: Mapping[str, Any]) -> str:
    head = ["gesture", "points", "detections", "hits", "precision", "recall", "F1"]
    rows = _score_rows(r, ("n_points", "n_detections", "n_hits"), ("precision", "recall", "f1"))
    title = f"Action points (tolerance {r['tolerance_s']:g} s)"
    return f"{title}\n{_grid(head, rows, total=True)}\nlatency {_secs(r['latency_s'])}"


def _grid(head: Sequence[str], rows: Sequence[Sequence[Any]], *, total: bool = False) -> str:
    cells = [[str(c) for c in head], *[[str(c) for c in row] for row in rows]]
    widths = [max(len(row[k]) for row in cells) for k in range(len(head))]

    def line(row: Sequence[str]) -> str:
        first = row[0].ljust(widths[0])
        rest = (c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True))
        return "  ".join((first, *rest)).rstrip()

    rule = "  ".join("-" * w for w in widths)
    out = [line(cells[0]), rule, *(line(r) for r in cells[1:])]
    if total and len(out) > 3:
        out.insert(len(out) - 1, rule)
    return "\n".join(out)


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _secs(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f} s"


# -- helpers --------------------------------------------------------------------------------


def _check_iou(value: float) -> float:
    if not (_is_number(value) and 0 < value <= 1):
        raise ConfigError(f"iou threshold must be in (0, 1], got {value!r}")
    return float(value)


def _checked(d: Detection) -> Detection:
    if not (math.isfinite(d.start) and math.isfinite(d.end)) or d.end < d.start:
        raise InputError(
            f"detection {d.label!r} of {d.part!r} has span [{d.start}, {d.end}]: expected "
            "finite times with end >= start"
        )
    return d


def _select(detections: Iterable[Detection], part: str | None) -> list[Detection]:
    return [_checked(d) for d in detections if part is None or d.part == part]


def _iou(d: Detection, lab: Label) -> float:
    return iou(d.start, d.end, lab.start, lab.end)


def _mean(values: Iterable[float]) -> float | None:
    vals = list(values)
    return math.fsum(vals) / len(vals) if vals else None


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
