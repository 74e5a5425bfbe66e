"""Segment accuracy, the paper's Table 2 measure: correctly labelled segments / segments.

:func:`segment_accuracy` and what it needs of a segment (:class:`TimedSegment`). The shared
conventions are those of :mod:`streamrec.evaluation.metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal, Protocol

from streamrec.errors import ConfigError
from streamrec.evaluation.conventions import checked
from streamrec.events import Detection
from streamrec.recording import Label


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
    dets = [checked(d) for d in detections]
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
