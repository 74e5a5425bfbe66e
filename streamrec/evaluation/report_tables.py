"""The plain-text report of an evaluation result: :func:`format_report`.

Table 1, Table 2 (segment accuracy), the event scores with the confusion table, and one
line per recording, from the result of
:func:`~streamrec.evaluation.runs.evaluate_recordings`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from streamrec.errors import ConfigError
from streamrec.evaluation.conventions import NONE
from streamrec.evaluation.runs import IOU, RESULT_KEYS
from streamrec.evaluation.tables import format_table, pct, text_grid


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
    return "Clustering of the training data (Table 1)\n" + text_grid(head, rows) + "\n" + note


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
    return title + "\n" + text_grid(["", *cols], rows)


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
            pct(r["segment_accuracy"]),
        ]
        for r in runs
    ]
    return "Per recording (body events)\n" + text_grid(head, rows)


def _num(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"
