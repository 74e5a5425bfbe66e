"""The conventions every measure follows, and the helpers that apply them.

The conventions (closed spans in seconds, the vacuous convention for precision / recall /
F1, ``None`` for an average over nothing, :data:`NONE` for "no label") are stated in
:mod:`streamrec.evaluation.metrics`. Here: :data:`NONE`, :data:`IOU_SLACK`, :func:`iou`
and :func:`prf`, and the private checks and averages that
:mod:`~streamrec.evaluation.accuracy` and :mod:`~streamrec.evaluation.matching` share.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from streamrec.errors import ConfigError, InputError
from streamrec.events import Detection
from streamrec.recording import Label

#: The label of "nothing": idle or unlabelled time, a missed motion, a false alarm.
NONE = "(none)"

#: Slack on the IoU threshold so that spans written in decimal seconds (0.1, 0.3) that
#: overlap by exactly the threshold are not lost to rounding.
IOU_SLACK = 1e-9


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
    """Precision, recall, F1 with the vacuous convention of
    :mod:`streamrec.evaluation.metrics`."""
    p = n_matched / n_detections if n_detections else 1.0
    r = n_matched / n_truths if n_truths else 1.0
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


# -- helpers --------------------------------------------------------------------------------


def check_iou(value: float) -> float:
    if not (is_number(value) and 0 < value <= 1):
        raise ConfigError(f"iou threshold must be in (0, 1], got {value!r}")
    return float(value)


def checked(d: Detection) -> Detection:
    if not (math.isfinite(d.start) and math.isfinite(d.end)) or d.end < d.start:
        raise InputError(
            f"detection {d.label!r} of {d.part!r} has span [{d.start}, {d.end}]: expected "
            "finite times with end >= start"
        )
    return d


def select(detections: Iterable[Detection], part: str | None) -> list[Detection]:
    return [checked(d) for d in detections if part is None or d.part == part]


def detection_iou(d: Detection, lab: Label) -> float:
    return iou(d.start, d.end, lab.start, lab.end)


def mean_or_none(values: Iterable[float]) -> float | None:
    vals = list(values)
    return math.fsum(vals) / len(vals) if vals else None


def is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
