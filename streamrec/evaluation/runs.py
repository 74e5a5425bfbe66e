"""Running a model over labelled recordings and pooling its scores over them.

:func:`run_recognizer` gives every event of one recording; :func:`evaluate_recordings` runs
it over each labelled recording and :func:`evaluate_events` scores what was emitted, pooled
(the result's keys, :data:`RESULT_KEYS`, are described in
:mod:`streamrec.evaluation.report`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from streamrec.errors import ConfigError
from streamrec.evaluation.accuracy import segment_accuracy
from streamrec.evaluation.clustering import table1
from streamrec.evaluation.conventions import prf
from streamrec.evaluation.matching import event_scores
from streamrec.events import Detection, Symbol
from streamrec.model import Model
from streamrec.recognizer import Recognizer
from streamrec.recording import Label, Recording

#: IoU a detection needs with a labelled motion of its name to count as found.
IOU = 0.5

#: The keys of :func:`evaluate_recordings`'s result, in the order they are printed.
RESULT_KEYS: tuple[str, ...] = (
    "segment_accuracy",
    "event_precision",
    "event_recall",
    "event_f1",
    "boundary_error_s",
    "latency_s",
    "table1",
    "per_recording",
    "per_label",
    "confusion",
)

SEGMENTS_USED = "per-part Symbol events of the recognizer (all segments, still ones included)"
PREDICTIONS_USED = "fused whole-body detections (part='body') containing the segment midpoint"


@dataclass(frozen=True)
class RecordingEvents:
    """What the recognizer emitted on one recording, with the recording's truth."""

    name: str
    n_frames: int
    duration_s: float
    events: Sequence[Symbol | Detection]
    labels: Sequence[Label]


def run_recognizer(
    model: Model,
    recording: Recording,
    *,
    mode: str | None = None,
    method: str | None = None,
    symbols: bool = True,
) -> list[Any]:
    """Every event of ``recording`` (symbols, part and body detections), in decision order.

    The recording's markers are reordered to the model's; a missing one is a
    :class:`ConfigError` that names it. ``symbols=False`` leaves the symbol events out
    where the method does not need them (the pose method without snapping).
    """
    rec = recording
    if rec.markers != model.markers:
        if rec.missing(model.markers):
            raise ConfigError(
                f"recording {rec.name!r} lacks the model's markers "
                f"{rec.why_missing(model.markers)}; it has {list(rec.markers)}"
            )
        rec = rec.select(model.markers)
    recognizer = Recognizer(model, mode=mode, method=method, parts_events=True, symbols=symbols)
    return recognizer.update_block(rec.positions, rec.times) + recognizer.flush()


def evaluate_recordings(
    model: Model,
    takes: Sequence[tuple[Recording, Sequence[Label]]],
    *,
    mode: str | None = None,
    method: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run the recognizer over each ``(recording, labels)`` and score it (the result is
    described in :mod:`streamrec.evaluation.report`).

    ``method`` overrides the model's recognition method (``"body"`` or the paper's
    ``"parts"``), ``mode`` the per-part spotting mode (``"spotting"`` or the paper's
    ``"sequential"``); ``progress(done, total)`` is called before each recording and once
    at the end.
    """
    if mode is not None and mode not in ("spotting", "sequential"):
        raise ConfigError(f"mode must be 'spotting' or 'sequential', got {mode!r}")
    runs = []
    for n, (rec, labels) in enumerate(takes):
        if progress:
            progress(n, len(takes))
        events = run_recognizer(model, rec, mode=mode, method=method)
        runs.append(RecordingEvents(rec.name, rec.n_frames, rec.duration, events, list(labels)))
    if progress:
        progress(len(takes), len(takes))
    return evaluate_events(model, runs)


def evaluate_events(model: Model, runs: Sequence[RecordingEvents]) -> dict[str, Any]:
    """The result of :func:`evaluate_recordings` from events already emitted: the metric
    path on its own (``model`` gives the parts and the Table 1 figures)."""
    parts = list(model.parts)
    seg_all = _SegmentCounts(parts)
    seg_lab = _SegmentCounts(parts)
    matched = detected = truths = 0
    err_sum = lat_sum = 0.0
    label_counts: dict[str, list[int]] = {}
    confusion: dict[str, dict[str, int]] = {}
    per_recording: list[dict[str, Any]] = []
    for run in runs:
        symbols = [e for e in run.events if isinstance(e, Symbol)]
        body = [e for e in run.events if isinstance(e, Detection) and e.part == "body"]
        n_part = sum(1 for e in run.events if isinstance(e, Detection) and e.part != "body")
        by_part: dict[str, list[Symbol]] = {p: [] for p in parts}
        for s in symbols:
            by_part.setdefault(s.part, []).append(s)
        acc = segment_accuracy(by_part, body, run.labels, use="body")
        acc_lab = segment_accuracy(by_part, body, run.labels, use="body", labelled_only=True)
        seg_all.add(acc)
        seg_lab.add(acc_lab)
        ev = event_scores(body, run.labels, IOU, part="body")
        m = ev["n_matched"]
        matched += m
        detected += ev["n_detections"]
        truths += ev["n_labels"]
        if m:
            err_sum += ev["boundary_error_s"] * m
            lat_sum += ev["latency_s"] * m
        for name, row in ev["per_label"].items():
            c = label_counts.setdefault(name, [0, 0, 0])
            c[0] += row["n_detections"]
            c[1] += row["n_labels"]
            c[2] += row["n_matched"]
        for true, row in ev["confusion"].items():
            out = confusion.setdefault(true, {})
            for got, k in row.items():
                out[got] = out.get(got, 0) + k
        per_recording.append(
            {
                "name": run.name,
                "n_frames": int(run.n_frames),
                "duration_s": float(run.duration_s),
                "n_labels": ev["n_labels"],
                "n_detections": ev["n_detections"],
                "n_part_detections": n_part,
                "n_matched": m,
                "event_precision": ev["event_precision"],
                "event_recall": ev["event_recall"],
                "event_f1": ev["event_f1"],
                "boundary_error_s": ev["boundary_error_s"],
                "latency_s": ev["latency_s"],
                "n_segments": sum(acc["n_segments"].values()),
                "segment_accuracy": acc["overall"],
            }
        )
    p, r, f = prf(matched, detected, truths)
    per_label: dict[str, dict[str, Any]] = {}
    for name in sorted(label_counts):
        nd, nl, nm = label_counts[name]
        lp, lr, lf = prf(nm, nd, nl)
        per_label[name] = {
            "precision": lp,
            "recall": lr,
            "f1": lf,
            "n_detections": nd,
            "n_labels": nl,
            "n_matched": nm,
        }
    segment = seg_all.result()
    segment["labelled"] = seg_lab.result()
    segment["segment_source"] = SEGMENTS_USED
    segment["prediction_source"] = PREDICTIONS_USED
    return {
        "segment_accuracy": segment,
        "event_precision": p,
        "event_recall": r,
        "event_f1": f,
        "boundary_error_s": err_sum / matched if matched else None,
        "latency_s": lat_sum / matched if matched else None,
        "table1": table1(model),
        "per_recording": per_recording,
        "per_label": per_label,
        "confusion": {t: dict(sorted(row.items())) for t, row in sorted(confusion.items())},
    }


class _SegmentCounts:
    """Segment accuracy counts pooled over recordings."""

    def __init__(self, parts: Sequence[str]) -> None:
        self.n = dict.fromkeys(parts, 0)
        self.c = dict.fromkeys(parts, 0)

    def add(self, acc: Mapping[str, Any]) -> None:
        for part, k in acc["n_segments"].items():
            self.n[part] = self.n.get(part, 0) + int(k)
            self.c[part] = self.c.get(part, 0) + int(acc["n_correct"][part])

    def result(self) -> dict[str, Any]:
        total, good = sum(self.n.values()), sum(self.c.values())
        return {
            "overall": good / total if total else None,
            "per_part": {p: (self.c[p] / k if k else None) for p, k in self.n.items()},
            "n_segments": dict(self.n),
            "n_correct": dict(self.c),
        }
