"""evaluate_recordings / format_report: the result's shape, ranges, JSON, and the metric path."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from streamrec import ConfigError, Label
from streamrec.evaluation.report import (
    RESULT_KEYS,
    RecordingEvents,
    evaluate_events,
    evaluate_recordings,
    format_report,
)
from streamrec.events import Detection, Symbol
from streamrec.model import Model
from streamrec.recording import Recording
from streamrec.synth import synthesize_session
from streamrec.training.trainer import TrainOptions, train

EXERCISES = ["jumping_jack", "squat", "left_punch"]

KEYS = {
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
}


@pytest.fixture(scope="module")
def model() -> Model:
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in (0, 1)]
    return train(takes, TrainOptions(methods=("pose", "parts")))


@pytest.fixture(scope="module")
def test_takes() -> list[tuple[Recording, list[Label]]]:
    return [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in (7, 8)]


@pytest.fixture(scope="module")
def result(model: Model, test_takes: list[tuple[Recording, list[Label]]]) -> dict[str, Any]:
    return evaluate_recordings(model, test_takes)


def _fractions(result: dict[str, Any]) -> list[float | None]:
    seg = result["segment_accuracy"]
    values: list[float | None] = [result[k] for k in ("event_precision", "event_recall")]
    values += [result["event_f1"], seg["overall"], *seg["per_part"].values()]
    values += [seg["labelled"]["overall"], *seg["labelled"]["per_part"].values()]
    for row in result["per_label"].values():
        values += [row["precision"], row["recall"], row["f1"]]
    for run in result["per_recording"]:
        values += [run[k] for k in ("event_precision", "event_recall", "event_f1")]
        values.append(run["segment_accuracy"])
    return values


def test_result_has_exactly_the_documented_keys(result: dict[str, Any]) -> None:
    assert set(result) == KEYS
    assert tuple(result) == RESULT_KEYS


def test_fractions_lie_in_unit_interval(result: dict[str, Any]) -> None:
    values = _fractions(result)
    assert values
    for v in values:
        assert v is None or (isinstance(v, float) and 0.0 <= v <= 1.0), v
    assert result["event_f1"] > 0  # the tiny model finds something on unseen performers


def test_segment_accuracy_states_what_it_measures(model: Model, result: dict[str, Any]) -> None:
    seg = result["segment_accuracy"]
    assert set(seg["per_part"]) == set(model.parts)
    assert "Symbol" in seg["segment_source"]
    assert "body" in seg["prediction_source"]
    assert sum(seg["n_segments"].values()) == sum(r["n_segments"] for r in result["per_recording"])
    assert sum(seg["n_correct"].values()) <= sum(seg["n_segments"].values())
    labelled = seg["labelled"]
    assert sum(labelled["n_segments"].values()) <= sum(seg["n_segments"].values())


def test_table1_comes_from_the_training(model: Model, result: dict[str, Any]) -> None:
    t = result["table1"]
    for part in model.parts:
        row = t["per_part"][part]
        assert row["segments"] == model.training["table1"][part]["segments"]
        assert row["clusters"] == model.codebooks[part].n_clusters
        assert row["misclassified"] is None
    assert t["total"]["references"] == len(model.per_part.references)


def test_pooled_counts_agree(
    result: dict[str, Any], test_takes: list[tuple[Recording, list[Label]]]
) -> None:
    runs = result["per_recording"]
    assert [r["name"] for r in runs] == [rec.name for rec, _ in test_takes]
    assert sum(r["n_labels"] for r in runs) == sum(len(labels) for _, labels in test_takes)
    assert sum(row["n_labels"] for row in result["per_label"].values()) == sum(
        r["n_labels"] for r in runs
    )
    confused = sum(k for row in result["confusion"].values() for k in row.values())
    assert confused >= sum(r["n_labels"] for r in runs)


def test_result_is_json_serialisable(result: dict[str, Any]) -> None:
    back = json.loads(json.dumps(result, allow_nan=False))
    assert back["event_f1"] == result["event_f1"]


def test_report_is_a_table_of_the_result(result: dict[str, Any]) -> None:
    text = format_report(result, title="synthetic")
    for needle in ("Table 1", "Table 2", "Events (IoU >= 0.5", "Confusion", "Per recording"):
        assert needle in text
    for run in result["per_recording"]:
        assert run["name"] in text
    with pytest.raises(ConfigError, match="missing keys"):
        format_report({"event_f1": 1.0})


def test_sequential_mode_runs(model: Model, test_takes) -> None:
    seq = evaluate_recordings(model, test_takes[:1], mode="sequential")
    assert set(seq) == KEYS
    with pytest.raises(ConfigError, match="mode"):
        evaluate_recordings(model, test_takes[:1], mode="bogus")


def test_progress_is_reported(model: Model, test_takes) -> None:
    calls: list[tuple[int, int]] = []
    evaluate_recordings(model, test_takes, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(0, 2), (1, 2), (2, 2)]


def test_missing_markers_are_named(model: Model, test_takes) -> None:
    rec, labels = test_takes[0]
    with pytest.raises(ConfigError, match="lacks the model's markers"):
        evaluate_recordings(model, [(rec.select(rec.markers[:3]), labels)])


# -- the metric path on hand-built events -----------------------------------------------------


def _symbols(part: str, spans: list[tuple[float, float]]) -> list[Symbol]:
    return [Symbol(part, i, 0, 0, a, b, 0.0, False, 0) for i, (a, b) in enumerate(spans)]


def test_perfect_detections_score_one(model: Model) -> None:
    labels = [Label("squat", 1.0, 3.0), Label("jumping_jack", 4.0, 5.0)]
    body = [Detection(lab.label, "body", lab.start, lab.end, 0.0, lab.end) for lab in labels]
    part = model.parts[0]
    # one segment per motion, and one of idle time where nothing is detected
    symbols = _symbols(part, [(1.2, 2.8), (4.1, 4.9), (6.0, 7.0)])
    wrong_part = Detection("squat", part, 6.0, 7.0, 0.1, 7.0)  # per-part: not scored
    run = RecordingEvents("hand", 800, 8.0, [*symbols, *body, wrong_part], labels)
    r = evaluate_events(model, [run, run])
    assert set(r) == KEYS
    assert r["event_precision"] == r["event_recall"] == r["event_f1"] == 1.0
    assert r["boundary_error_s"] == 0.0
    assert r["latency_s"] == 0.0
    assert r["segment_accuracy"]["overall"] == 1.0
    assert r["segment_accuracy"]["n_segments"][part] == 6
    assert r["segment_accuracy"]["labelled"]["n_segments"][part] == 4
    assert r["per_label"]["squat"] == {
        "precision": 1.0,
        "recall": 1.0,
        "f1": 1.0,
        "n_detections": 2,
        "n_labels": 2,
        "n_matched": 2,
    }
    assert r["confusion"] == {"jumping_jack": {"jumping_jack": 2}, "squat": {"squat": 2}}
    assert r["per_recording"][0]["n_part_detections"] == 1
    json.dumps(r, allow_nan=False)


def test_misses_and_false_alarms_are_pooled(model: Model) -> None:
    labels = [Label("squat", 0.0, 2.0), Label("squat", 3.0, 5.0)]
    # one good detection late by 0.5 s at both ends (IoU 0.6), one false alarm elsewhere
    body = [
        Detection("squat", "body", 0.5, 2.5, 0.0, 3.0),
        Detection("squat", "body", 8.0, 9.0, 0.0, 9.0),
    ]
    run_a = RecordingEvents("a", 1000, 10.0, body, labels)
    run_b = RecordingEvents("b", 1000, 10.0, [], labels)  # nothing found
    r = evaluate_events(model, [run_a, run_b])
    assert r["event_precision"] == 0.5
    assert r["event_recall"] == 0.25
    assert r["event_f1"] == pytest.approx(2 * 0.5 * 0.25 / 0.75)
    assert r["boundary_error_s"] == pytest.approx(0.5)
    assert r["latency_s"] == pytest.approx(1.0)
    assert r["confusion"] == {"(none)": {"squat": 1}, "squat": {"(none)": 3, "squat": 1}}
    assert r["segment_accuracy"]["overall"] is None  # no segments at all
    assert [run["event_f1"] for run in r["per_recording"]][1] == 0.0
    assert not any(isinstance(v, float) and math.isnan(v) for v in _fractions(r) if v)
    json.dumps(r, allow_nan=False)
