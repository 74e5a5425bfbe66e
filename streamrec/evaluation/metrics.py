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

The code lives in :mod:`~streamrec.evaluation.conventions` (:data:`NONE`, :func:`iou`,
:func:`prf` and the shared checks), :mod:`~streamrec.evaluation.accuracy` (segment
accuracy, Table 2), :mod:`~streamrec.evaluation.matching` (event matching and scores,
action points), :mod:`~streamrec.evaluation.clustering` (Table 1) and
:mod:`~streamrec.evaluation.tables` (:func:`format_table`); this module re-exports them and
computes everything at once (:func:`evaluate`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

from streamrec.evaluation.accuracy import TimedSegment, segment_accuracy
from streamrec.evaluation.clustering import clustering_table
from streamrec.evaluation.conventions import IOU_SLACK, NONE, iou, prf
from streamrec.evaluation.matching import Match, action_point_scores, event_scores, match_events
from streamrec.evaluation.tables import format_table
from streamrec.events import Detection
from streamrec.recording import Label

__all__ = [
    "IOU_SLACK",
    "NONE",
    "Match",
    "TimedSegment",
    "action_point_scores",
    "clustering_table",
    "evaluate",
    "event_scores",
    "format_table",
    "iou",
    "match_events",
    "prf",
    "segment_accuracy",
]


# -- everything at once ---------------------------------------------------------------------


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
