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

The code lives in :mod:`~streamrec.evaluation.runs` (running the recognizer and scoring
its events), :mod:`~streamrec.evaluation.clustering` (:func:`table1`) and
:mod:`~streamrec.evaluation.report_tables` (:func:`format_report`); this module re-exports
them.
"""

from __future__ import annotations

from streamrec.evaluation.clustering import table1
from streamrec.evaluation.report_tables import format_report
from streamrec.evaluation.runs import (
    IOU,
    PREDICTIONS_USED,
    RESULT_KEYS,
    SEGMENTS_USED,
    RecordingEvents,
    evaluate_events,
    evaluate_recordings,
    run_recognizer,
)

__all__ = [
    "IOU",
    "PREDICTIONS_USED",
    "RESULT_KEYS",
    "SEGMENTS_USED",
    "RecordingEvents",
    "evaluate_events",
    "evaluate_recordings",
    "format_report",
    "run_recognizer",
    "table1",
]
