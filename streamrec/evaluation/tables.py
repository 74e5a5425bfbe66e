"""Plain-text tables of the measures: :func:`format_table`.

It renders the results of :func:`~streamrec.evaluation.metrics.evaluate`,
:func:`~streamrec.evaluation.accuracy.segment_accuracy`,
:func:`~streamrec.evaluation.matching.event_scores`,
:func:`~streamrec.evaluation.matching.action_point_scores` and
:func:`~streamrec.evaluation.clustering.clustering_table`; its grid and percentage format are
shared with :mod:`streamrec.evaluation.report_tables`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from streamrec.errors import ConfigError
from streamrec.evaluation.conventions import NONE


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
        [p, v["segments"], v["clusters"], v["misclassified"], pct(v["misclassified_rate"])]
        for p, v in r["per_part"].items()
    ]
    t = r["total"]
    rows.append(
        ["total", t["segments"], t["clusters"], t["misclassified"], pct(t["misclassified_rate"])]
    )
    head = ["part", "segments", "clusters", "misclassified", "rate"]
    return "Clustering (Table 1)\n" + text_grid(head, rows, total=True)


def _format_segments(r: Mapping[str, Any]) -> str:
    rows = [
        [p, r["n_segments"][p], r["n_correct"][p], pct(acc)] for p, acc in r["per_part"].items()
    ]
    rows.append(
        ["overall", sum(r["n_segments"].values()), sum(r["n_correct"].values()), pct(r["overall"])]
    )
    whose = "each part" if r["use"] == "part" else "the body"
    title = f"Segment accuracy (Table 2; detections of {whose}"
    title += ", labelled segments only)" if r.get("labelled_only") else ")"
    return title + "\n" + text_grid(["part", "segments", "correct", "accuracy"], rows, total=True)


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
    lines = [f"Events (IoU >= {r['iou']:g}{which})", text_grid(head, rows, total=True)]
    lines.append(f"boundary error {_secs(r['boundary_error_s'])}   latency {_secs(r['latency_s'])}")
    confusion: Mapping[str, Mapping[str, int]] = r["confusion"]
    if confusion:
        names = sorted(({g for row in confusion.values() for g in row} | set(confusion)) - {NONE})
        got = [*names, NONE]
        crow = [[t, *(confusion.get(t, {}).get(g, 0) or "." for g in got)] for t in got]
        lines.append("")
        lines.append("Confusion (rows: truth, columns: detected)")
        lines.append(text_grid(["", *got], crow))
    return "\n".join(lines)


def _format_points(r: Mapping[str, Any]) -> str:
    head = ["gesture", "points", "detections", "hits", "precision", "recall", "F1"]
    rows = _score_rows(r, ("n_points", "n_detections", "n_hits"), ("precision", "recall", "f1"))
    title = f"Action points (tolerance {r['tolerance_s']:g} s)"
    return f"{title}\n{text_grid(head, rows, total=True)}\nlatency {_secs(r['latency_s'])}"


def text_grid(head: Sequence[str], rows: Sequence[Sequence[Any]], *, total: bool = False) -> str:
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


def pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _secs(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f} s"
