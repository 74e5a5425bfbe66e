"""Metrics on hand-built cases whose answers are worked out by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from streamrec import ConfigError, InputError, Label
from streamrec.evaluation.metrics import (
    NONE,
    action_point_scores,
    clustering_table,
    evaluate,
    event_scores,
    format_table,
    iou,
    match_events,
    prf,
    segment_accuracy,
)
from streamrec.events import Detection, Segment, Symbol


def det(
    label: str,
    start: float,
    end: float,
    *,
    part: str = "body",
    score: float = 0.1,
    decided_at: float | None = None,
) -> Detection:
    return Detection(label, part, start, end, score, end if decided_at is None else decided_at)


def sym(part: str, start: float, end: float, *, rest: bool = False) -> Symbol:
    return Symbol(part, 0, 0, 0, start, end, 0.0, rest, 0)


# -- IoU and the vacuous convention ---------------------------------------------------------


@pytest.mark.parametrize(
    ("a", "b", "want"),
    [
        ((0, 2), (0, 2), 1.0),
        ((0, 2), (0, 1), 0.5),
        ((0, 3), (1, 4), 0.5),
        ((0, 2), (1, 3), 1 / 3),
        ((0, 1), (1, 2), 0.0),  # touching
        ((0, 1), (2, 3), 0.0),
        ((1, 1), (1, 1), 1.0),  # same instant
        ((1, 1), (2, 2), 0.0),
        ((1, 1), (0, 2), 0.0),  # a zero-length span has no intersection length
    ],
)
def test_iou(a: tuple[float, float], b: tuple[float, float], want: float) -> None:
    assert iou(*a, *b) == pytest.approx(want)
    assert iou(*b, *a) == pytest.approx(want)


def test_prf_vacuous_convention() -> None:
    assert prf(0, 0, 0) == (1.0, 1.0, 1.0)
    assert prf(0, 0, 3) == (1.0, 0.0, 0.0)
    assert prf(0, 2, 0) == (0.0, 1.0, 0.0)
    assert prf(1, 2, 4) == pytest.approx((0.5, 0.25, 1 / 3))


# -- event matching ---------------------------------------------------------------------


def test_perfect_events() -> None:
    labels = [Label("wave", 0, 2), Label("clap", 3, 4)]
    dets = [det("wave", 0, 2, decided_at=2.5), det("clap", 3, 4, decided_at=4.25)]
    r = event_scores(dets, labels)
    assert (r["event_precision"], r["event_recall"], r["event_f1"]) == (1.0, 1.0, 1.0)
    assert r["boundary_error_s"] == 0.0
    assert r["latency_s"] == pytest.approx(0.375)
    assert r["confusion"] == {"clap": {"clap": 1}, "wave": {"wave": 1}}
    assert (r["n_detections"], r["n_labels"], r["n_matched"]) == (2, 2, 2)


def test_iou_exactly_half_counts_and_just_below_does_not() -> None:
    labels = [Label("wave", 0.0, 2.0)]
    assert len(match_events([det("wave", 0.0, 1.0)], labels)) == 1  # IoU = 0.5
    assert len(match_events([det("wave", 0.0, 0.999)], labels)) == 0
    # decimal times that overlap by exactly the threshold survive rounding
    assert len(match_events([det("wave", 0.1, 0.3)], [Label("wave", 0.1, 0.5)])) == 1


def test_wrong_label_with_perfect_overlap_is_a_miss_and_a_false_alarm() -> None:
    r = event_scores([det("clap", 0, 2)], [Label("wave", 0, 2)])
    assert (r["event_precision"], r["event_recall"], r["event_f1"]) == (0.0, 0.0, 0.0)
    assert r["n_matched"] == 0
    assert r["boundary_error_s"] is None and r["latency_s"] is None
    assert r["confusion"] == {"wave": {"clap": 1}}  # a substitution, not a miss + alarm
    assert r["per_label"]["clap"]["precision"] == 0.0
    assert r["per_label"]["wave"]["recall"] == 0.0


def test_one_detection_for_two_labels_matches_one() -> None:
    labels = [Label("wave", 0, 2), Label("wave", 2, 4)]
    r = event_scores([det("wave", 0, 4)], labels)  # IoU 0.5 with each
    assert r["n_matched"] == 1
    assert (r["event_precision"], r["event_recall"]) == (1.0, 0.5)
    assert r["event_f1"] == pytest.approx(2 / 3)
    m = match_events([det("wave", 0, 4)], labels)
    assert m[0].label == Label("wave", 0, 2)  # tie on IoU and error: the earlier label
    assert r["confusion"] == {"wave": {NONE: 1, "wave": 1}}
    assert r["boundary_error_s"] == pytest.approx(1.0)  # (0 + 2) / 2


def test_many_detections_for_one_label_match_once() -> None:
    labels = [Label("wave", 0, 2)]
    dets = [det("wave", 0.5, 2), det("wave", 0, 2), det("wave", 0, 1.5)]
    m = match_events(dets, labels)
    assert len(m) == 1 and m[0].detection is dets[1] and m[0].iou == 1.0
    r = event_scores(dets, labels)
    assert (r["event_precision"], r["event_recall"]) == (pytest.approx(1 / 3), 1.0)
    assert r["confusion"] == {NONE: {"wave": 2}, "wave": {"wave": 1}}


def test_greedy_takes_best_iou_first() -> None:
    # d0 overlaps both labels; best-first gives d0 to l1 (IoU 0.8) and d1 to l0
    labels = [Label("a", 0, 10), Label("a", 2, 12)]
    dets = [det("a", 2, 10), det("a", 0, 9)]
    m = match_events(dets, labels)
    assert [(x.label.start, x.detection.start) for x in m] == [(0, 0), (2, 2)]
    assert m[0].iou == pytest.approx(0.9) and m[1].iou == pytest.approx(0.8)


def test_event_scores_latency_boundary_and_part_filter() -> None:
    labels = [Label("a", 0, 2), Label("b", 4, 6)]
    dets = [
        det("a", 0.5, 2.5, decided_at=3.0),  # IoU 1.5/2.5 = 0.6; errors 0.5, 0.5
        det("b", 4.0, 5.5, decided_at=5.8),  # IoU 0.75; errors 0, 0.5
        det("a", 0, 2, part="LWRIST"),
    ]
    r = event_scores(dets, labels, part="body")
    assert r["n_detections"] == 2 and r["n_matched"] == 2
    assert r["boundary_error_s"] == pytest.approx((0.5 + 0.25) / 2)
    assert r["latency_s"] == pytest.approx((1.0 + -0.2) / 2)
    assert event_scores(dets, labels, 0.7, part="body")["n_matched"] == 1
    assert event_scores(dets, labels)["n_detections"] == 3


@pytest.mark.parametrize(
    ("dets", "labels", "want"),
    [
        ([], [], (1.0, 1.0, 1.0)),
        ([], [Label("a", 0, 1)], (1.0, 0.0, 0.0)),
        ([det("a", 0, 1)], [], (0.0, 1.0, 0.0)),
    ],
)
def test_event_scores_empty_inputs(dets, labels, want) -> None:
    r = event_scores(dets, labels)
    assert (r["event_precision"], r["event_recall"], r["event_f1"]) == want
    assert r["boundary_error_s"] is None and r["latency_s"] is None
    json.dumps(r, allow_nan=False)  # plain JSON, no NaN


def test_zero_length_spans() -> None:
    assert event_scores([det("a", 1, 1)], [Label("a", 1, 1)])["n_matched"] == 1
    assert event_scores([det("a", 1, 1)], [Label("a", 0, 2)])["n_matched"] == 0


def test_confusion_counts_misses_and_false_alarms() -> None:
    labels = [Label("a", 0, 1), Label("b", 2, 3)]
    dets = [det("a", 0, 1), det("c", 5, 6)]
    r = event_scores(dets, labels)
    assert r["confusion"] == {NONE: {"c": 1}, "a": {"a": 1}, "b": {NONE: 1}}
    assert r["per_label"]["c"] == {
        "precision": 0.0,
        "recall": 1.0,
        "f1": 0.0,
        "n_detections": 1,
        "n_labels": 0,
        "n_matched": 0,
    }


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="iou"):
        event_scores([], [], 0.0)
    with pytest.raises(InputError, match="span"):
        event_scores([det("a", 2, 1)], [])
    with pytest.raises(InputError, match="span"):
        match_events([det("a", float("nan"), 1)], [])


# -- segment accuracy (Table 2) ---------------------------------------------------------------


def test_segment_accuracy_by_part() -> None:
    labels = [Label("wave", 0, 4), Label("clap", 6, 8)]
    segs = {
        "L": [sym("L", 0, 2), sym("L", 2, 4), sym("L", 4, 6), sym("L", 6, 8)],
        "R": [sym("R", 0, 4), sym("R", 4.5, 5.5)],
    }
    dets = [
        det("wave", 0, 4, part="L"),
        det("clap", 6.5, 8, part="L"),
        det("clap", 0, 3, part="R"),
        det("wave", 1, 3, part="R", score=0.05),  # better score wins at R's midpoint 2
        det("wave", 4, 5.5, part="R"),  # R segment 2 is idle, predicted wave: wrong
    ]
    r = segment_accuracy(segs, dets, labels)
    # L: 1 wave ok, 3 wave ok, 5 idle & nothing ok, 7 clap ok; R: 2 wave ok, 5 idle x wave
    assert r["per_part"] == {"L": 1.0, "R": 0.5}
    assert r["n_segments"] == {"L": 4, "R": 2}
    assert r["n_correct"] == {"L": 4, "R": 1}
    assert r["overall"] == pytest.approx(5 / 6)
    only = segment_accuracy(segs, dets, labels, labelled_only=True)
    assert only["n_segments"] == {"L": 3, "R": 1} and only["overall"] == 1.0


def test_segment_accuracy_body_detections_and_flat_input() -> None:
    labels = [Label("wave", 0, 4)]
    flat = [sym("L", 0, 2), sym("R", 0, 2), sym("R", 2, 4)]
    dets = [det("wave", 0, 3, part="body"), det("clap", 0, 4, part="L")]
    body = segment_accuracy(flat, dets, labels, use="body")
    assert body["per_part"] == {"L": 1.0, "R": 1.0}
    part = segment_accuracy(flat, dets, labels, use="part")
    assert part["per_part"] == {"L": 0.0, "R": 0.0}  # R has no detection of its own


def test_segment_accuracy_midpoint_rules() -> None:
    # the midpoint 2.0 lies on the border of both labels: the nearer centre wins
    labels = [Label("a", 0, 2), Label("b", 2, 2.5)]
    r = segment_accuracy({"L": [sym("L", 1, 3)]}, [det("b", 2, 2, part="L")], labels)
    assert r["per_part"]["L"] == 1.0  # zero-length detection containing the midpoint
    rest = {"L": [sym("L", 0, 1, rest=True), sym("L", 1, 2)]}
    r = segment_accuracy(rest, [], [Label("a", 0, 2)], include_rest=False)
    assert r["n_segments"] == {"L": 1} and r["overall"] == 0.0


def test_segment_accuracy_takes_segments_too() -> None:
    seg = Segment("L", 0, 10, 0.0, 1.0, np.zeros((11, 3)), np.linspace(0, 1, 11), False, 12)
    r = segment_accuracy({"L": [seg]}, [det("a", 0, 1, part="L")], [Label("a", 0, 1)])
    assert r["overall"] == 1.0


def test_segment_accuracy_edge_cases() -> None:
    assert segment_accuracy({}, [], [])["overall"] is None
    r = segment_accuracy({"L": []}, [], [Label("a", 0, 1)])
    assert r["per_part"] == {"L": None} and r["overall"] is None
    # no labels: idle segments are right when nothing is detected
    r = segment_accuracy({"L": [sym("L", 0, 1), sym("L", 1, 2)]}, [det("a", 0, 1, part="L")], [])
    assert r["overall"] == 0.5
    assert segment_accuracy({"L": [sym("L", 0, 1)]}, [], [], labelled_only=True)["overall"] is None
    with pytest.raises(ConfigError, match="use"):
        segment_accuracy({}, [], [], use="all")  # type: ignore[arg-type]


# -- action points --------------------------------------------------------------------------


def test_action_points() -> None:
    points = [(1.0, "duck"), (3.0, "duck"), (5.0, "kick")]
    dets = [
        det("duck", 0.5, 1.5, decided_at=1.7),  # contains 1.0 only, already taken: false alarm
        det("duck", 0.0, 1.2, decided_at=1.4),  # ends first, so takes 1.0: hit
        det("kick", 3.5, 4.8, decided_at=5.3),  # misses 5.0 without tolerance
    ]
    r = action_point_scores(dets, points)
    assert (r["n_hits"], r["n_detections"], r["n_points"]) == (1, 3, 3)
    assert r["precision"] == pytest.approx(1 / 3) and r["recall"] == pytest.approx(1 / 3)
    assert r["latency_s"] == pytest.approx(0.4)
    assert r["per_label"]["kick"]["n_hits"] == 0
    assert r["per_label"]["duck"]["precision"] == 0.5
    t = action_point_scores(dets, points, tolerance_s=0.25)
    assert t["n_hits"] == 2 and t["per_label"]["kick"]["n_hits"] == 1
    assert t["latency_s"] == pytest.approx((0.4 + 0.3) / 2)


def test_action_points_wrong_gesture_and_one_point_per_detection() -> None:
    assert action_point_scores([det("kick", 0, 2)], [(1.0, "duck")])["n_hits"] == 0
    # one long detection over two points hits one of them
    r = action_point_scores([det("duck", 0, 10)], [(1.0, "duck"), (2.0, "duck")])
    assert (r["n_hits"], r["precision"], r["recall"]) == (1, 1.0, 0.5)


def test_action_points_matching_is_maximal() -> None:
    # a first-come greedy would give point 1.0 to the long detection and leave the short
    # one with nothing; the matching pairs both
    dets = [det("duck", 0.0, 3.0), det("duck", 0.5, 1.5)]
    r = action_point_scores(dets, [(1.0, "duck"), (2.5, "duck")])
    assert r["n_hits"] == 2


def test_action_points_edge_cases() -> None:
    assert action_point_scores([], [])["f1"] == 1.0
    r = action_point_scores([], [(1.0, "duck")])
    assert (r["precision"], r["recall"], r["f1"], r["latency_s"]) == (1.0, 0.0, 0.0, None)
    assert action_point_scores([det("a", 1, 1)], [(1.0, "a")])["n_hits"] == 1
    with pytest.raises(ConfigError, match="tolerance_s"):
        action_point_scores([], [], tolerance_s=-1)
    with pytest.raises(InputError, match="action point"):
        action_point_scores([], [(float("nan"), "a")])


# -- clustering (Table 1) ---------------------------------------------------------------------


def test_clustering_table() -> None:
    r = clustering_table(["LWRIST", "RWRIST"], [100, 80], {"LWRIST": 20, "RWRIST": 16}, [5, 0])
    assert r["per_part"]["LWRIST"] == {
        "segments": 100,
        "clusters": 20,
        "misclassified": 5,
        "misclassified_rate": 0.05,
        "segments_per_cluster": 5.0,
    }
    assert r["total"]["segments"] == 180 and r["total"]["misclassified_rate"] == pytest.approx(
        5 / 180
    )
    empty = clustering_table(["L"], [0], [0], [0])["per_part"]["L"]
    assert empty["misclassified_rate"] is None and empty["segments_per_cluster"] is None


@pytest.mark.parametrize(
    "args",
    [
        (["L"], [1, 2], [1], [0]),
        (["L"], {"R": 1}, [1], [0]),
        (["L"], [1], [2], [0]),
        (["L"], [1], [1], [-1]),
        (["L", "L"], [1, 1], [1, 1], [0, 0]),
    ],
)
def test_clustering_table_rejects_bad_counts(args) -> None:
    with pytest.raises(ConfigError):
        clustering_table(*args)


# -- evaluate and the table ---------------------------------------------------------------


def test_evaluate_and_format_table() -> None:
    labels = [Label("wave", 0, 2), Label("clap", 3, 4)]
    dets = [det("wave", 0, 2, decided_at=2.5), det("wave", 3, 4)]
    segs = {"LWRIST": [sym("LWRIST", 0, 2), sym("LWRIST", 3, 4)]}
    r = evaluate(dets, labels, segments=segs, points=[(1.0, "wave")], use="body")
    assert set(r) == {"events", "segments", "action_points"}
    assert r["segments"]["overall"] == 0.5
    json.dumps(r, allow_nan=False)
    text = format_table(r)
    assert "Segment accuracy" in text and "LWRIST" in text and "50.0 %" in text
    assert "Events (IoU >= 0.5)" in text and "Confusion" in text
    assert "Action points" in text and "latency 0.500 s" in text
    lines = text.splitlines()
    assert all(line == line.rstrip() for line in lines)
    assert format_table(r["events"]).startswith("Events")
    assert format_table(clustering_table(["L"], [3], [1], [0])).startswith("Clustering")
    assert "n/a" in format_table(event_scores([], [Label("a", 0, 1)]))
    with pytest.raises(ConfigError, match="not a metrics result"):
        format_table({"x": 1})
