"""A model against labelled recordings: the paper's measures and event scores, as JSON.

:func:`evaluate_recordings` runs the :class:`~streamrec.recognizer.Recognizer` (with
``parts_events=True``) over each recording and scores what it emitted with the functions of
:mod:`streamrec.evaluation.metrics`; :func:`format_report` prints the result as tables.
These are what
``streamrec evaluate MODEL RECORDING... [--json OUT]`` prints and writes.

The result holds exactly the keys of :data:`RESULT_KEYS`:

- ``segment_accuracy`` -- the paper's Table 2 measure (:func:`metrics.segment_accuracy`):
  correctly labelled segments / segments of the input, overall and per part. The
  *segments* are the per-part :class:`~streamrec.events.Symbol` events the recognizer
  emitted (every one, still ones included); each segment's *predicted* label is that of the
  fused whole-body detection (``part == "body"``) containing its midpoint, its *true* label
  that of the labelled span containing its midpoint (``None`` for idle time, which is
  correct when nothing was detected there). Counts are pooled over the recordings. The
  sub-dict ``labelled`` gives the same measure over the segments inside labelled spans
  only. ``segment_source`` and ``prediction_source`` say in words which events were used.
- ``event_precision`` / ``event_recall`` / ``event_f1`` -- body detections against the
  labels, one-to-one, same label and IoU >= :data:`IOU` (:func:`metrics.event_scores`),
  matches pooled over the recordings;
- ``boundary_error_s`` -- mean over matches of ``(|start error| + |end error|) / 2``;
- ``latency_s`` -- mean over matches of ``decided_at - true end`` (seconds);
- ``table1`` -- the paper's Table 1 from the model's training: per part (and ``total``) the
  training segments, the clusters (primitive motions) and the reference patterns kept.
  The paper's third column, misclassified segments, needs a human judgement of which
  cluster each segment belongs in and is not measured (``misclassified: None``);
- ``per_recording`` -- one summary per recording, in the order given;
- ``per_label`` -- per motion name: precision, recall, F1 and the counts, pooled;
- ``confusion`` -- ``{true: {detected: count}}`` pooled, :data:`metrics.NONE` for a missed
  motion (column) or a false alarm (row).

Every number is a plain ``int`` / ``float`` or ``None`` (an average over nothing), so the
result serialises with ``json.dumps(..., allow_nan=False)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from streamrec.errors import ConfigError
from streamrec.evaluation.metrics import NONE, event_scores, format_table, prf, segment_accuracy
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
        missing = [m for m in model.markers if m not in rec.markers]
        if missing:
            raise ConfigError(
                f"recording {rec.name!r} lacks the model's markers {missing}; it has "
                f"{list(rec.markers)}"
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
    """Run the recognizer over each ``(recording, labels)`` and score it (module docstring).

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


def table1(model: Model) -> dict[str, Any]:
    """The paper's Table 1 from ``model.training["table1"]``: per part and ``total``,
    ``segments`` (training segments), ``clusters``, ``references``,
    ``segments_per_cluster`` and ``misclassified`` (not measured: ``None``)."""
    raw = model.training.get("table1", {}) if isinstance(model.training, dict) else {}
    per_part: dict[str, dict[str, Any]] = {}
    for part in model.parts:
        row = raw.get(part, {})
        segs = int(row.get("segments", 0))
        clusters = int(row.get("clusters", model.codebooks[part].n_clusters))
        refs = int(row.get("references", sum(1 for r in model.references if r.part == part)))
        per_part[part] = _table1_row(segs, clusters, refs)
    total = _table1_row(
        sum(r["segments"] for r in per_part.values()),
        sum(r["clusters"] for r in per_part.values()),
        sum(r["references"] for r in per_part.values()),
    )
    return {"per_part": per_part, "total": total}


def _table1_row(segments: int, clusters: int, references: int) -> dict[str, Any]:
    return {
        "segments": segments,
        "clusters": clusters,
        "references": references,
        "segments_per_cluster": segments / clusters if clusters else None,
        "misclassified": None,
    }


# -- the report -----------------------------------------------------------------------------


def format_report(result: Mapping[str, Any], *, title: str | None = None) -> str:
    """A plain-text report of :func:`evaluate_recordings`'s result: Table 1, Table 2
    (segment accuracy), event scores with the confusion table, and one line per recording."""
    missing = [k for k in RESULT_KEYS if k not in result]
    if missing:
        raise ConfigError(f"format_report: not an evaluation result (missing keys {missing})")
    sections: list[str] = []
    if title:
        sections.append(f"{title}\n{'=' * len(title)}")
    sections.append(_format_table1(result["table1"]))
    seg = result["segment_accuracy"]
    for key, labelled in ((None, False), ("labelled", True)):
        s = seg if key is None else seg[key]
        keep = {k: s[k] for k in ("overall", "per_part", "n_segments", "n_correct")}
        text = format_table({**keep, "use": "body", "labelled_only": labelled}).rstrip()
        if key is None:
            text += f"\nsegments: {seg['segment_source']}\npredicted: {seg['prediction_source']}"
        sections.append(text)
    runs = result["per_recording"]
    events = {
        "event_precision": result["event_precision"],
        "event_recall": result["event_recall"],
        "event_f1": result["event_f1"],
        "boundary_error_s": result["boundary_error_s"],
        "latency_s": result["latency_s"],
        "n_detections": sum(r["n_detections"] for r in runs),
        "n_labels": sum(r["n_labels"] for r in runs),
        "n_matched": sum(r["n_matched"] for r in runs),
        "per_label": result["per_label"],
        "confusion": {},
        "iou": IOU,
        "part": "body",
    }
    text = format_table(events).rstrip()
    if result["confusion"]:
        text += "\n\n" + _format_confusion(result["confusion"])
    sections.append(text)
    sections.append(_format_runs(runs))
    return "\n\n".join(sections) + "\n"


def _format_table1(t: Mapping[str, Any]) -> str:
    rows = [
        [p, v["segments"], v["clusters"], _num(v["segments_per_cluster"], 1), v["references"]]
        for p, v in t["per_part"].items()
    ]
    tot = t["total"]
    rows.append(
        [
            "total",
            tot["segments"],
            tot["clusters"],
            _num(tot["segments_per_cluster"], 1),
            tot["references"],
        ]
    )
    head = ["part", "segments", "clusters", "seg/cluster", "references"]
    note = "misclassified segments: not measured (needs a human judgement of each cluster)"
    return "Clustering of the training data (Table 1)\n" + _grid(head, rows) + "\n" + note


def _format_confusion(confusion: Mapping[str, Mapping[str, int]]) -> str:
    """Rows truth, columns detected; with many motions the columns are numbered like the
    rows so that the table stays narrow."""
    names = sorted(({g for row in confusion.values() for g in row} | set(confusion)) - {NONE})
    order = [*names, NONE]
    wide = len(names) > 6
    cols = [str(i + 1) for i in range(len(names))] + ["-"] if wide else order
    rows = []
    for i, true in enumerate(order):
        head = (f"{i + 1:>2} {true}" if true != NONE else f" - {true}") if wide else true
        counts = confusion.get(true, {})
        rows.append([head, *(counts.get(g, 0) or "." for g in order)])
    title = "Confusion (rows: truth, columns: detected"
    title += ", numbered as the rows; - = none)" if wide else ")"
    return title + "\n" + _grid(["", *cols], rows)


def _format_runs(runs: Sequence[Mapping[str, Any]]) -> str:
    head = ["recording", "seconds", "labels", "detected", "matched", "P", "R", "F1", "seg acc"]
    rows = [
        [
            r["name"] or "(unnamed)",
            f"{r['duration_s']:.1f}",
            r["n_labels"],
            r["n_detections"],
            r["n_matched"],
            _num(r["event_precision"]),
            _num(r["event_recall"]),
            _num(r["event_f1"]),
            _pct(r["segment_accuracy"]),
        ]
        for r in runs
    ]
    return "Per recording (body events)\n" + _grid(head, rows)


def _grid(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[str(c) for c in head], *[[str(c) for c in row] for row in rows]]
    widths = [max(len(row[k]) for row in cells) for k in range(len(head))]

    def line(row: Sequence[str]) -> str:
        first = row[0].ljust(widths[0])
        rest = (c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True))
        return "  ".join((first, *rest)).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(cells[0]), rule, *(line(r) for r in cells[1:])])


def _num(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


__all__ = [
    "IOU",
    "RESULT_KEYS",
    "RecordingEvents",
    "evaluate_events",
    "evaluate_recordings",
    "format_report",
    "run_recognizer",
    "table1",
]
