"""Marker names: a model reads takes of any performer, whatever their subject prefix."""

from __future__ import annotations

import numpy as np
import pytest

from streamrec.errors import ConfigError, RecordingError
from streamrec.evaluation.runs import run_recognizer
from streamrec.marker_names import MarkerIndex, marker_key
from streamrec.recording import Recording
from streamrec.synth import synthesize_session
from streamrec.training.trainer import TrainOptions, train


def renamed(rec: Recording, prefix: str) -> Recording:
    return Recording(
        rec.positions, rec.times, tuple(prefix + m for m in rec.markers), rec.fps, rec.units,
        rec.name,
    )  # fmt: skip


def test_a_name_matches_itself_then_its_key() -> None:
    index = MarkerIndex(["Daniel:LFHD", "Daniel:RFHD", "C7"])
    assert marker_key("Anna:LFHD") == "lfhd"
    assert index.get("Daniel:LFHD") == 0
    assert index.get("Anna:LFHD") == 0
    assert index.get("rfhd") == 1
    assert index.get("Bob:c7") == 2
    assert index.get("LBHD") is None and "LBHD" not in index
    assert index.missing(["Anna:LFHD", "Anna:LBHD"]) == ["Anna:LBHD"]
    with pytest.raises(KeyError):
        index["Anna:LBHD"]


def test_two_subjects_with_one_name_match_neither() -> None:
    index = MarkerIndex(["Anna:LFHD", "Bob:LFHD", "Anna:RFHD"])
    assert index.get("Anna:LFHD") == 0  # the exact name still matches
    assert index.get("Daniel:LFHD") is None
    assert index.get("Daniel:RFHD") == 2
    why = index.why_missing(["Daniel:LFHD"])
    assert "Daniel:LFHD" in why and "more than one marker" in why


def test_an_index_remembers_a_bounded_number_of_names() -> None:
    index = MarkerIndex(["S:A"])
    for i in range(10_000):
        assert index.get(f"P{i}:a") == 0
    assert len(index._found) <= 1 + 4096


def test_select_takes_the_names_asked_for() -> None:
    rec = Recording(np.zeros((3, 2, 3)), np.arange(3) / 30.0, ("Anna:A", "Anna:B"), 30.0)
    sel = rec.select(["Daniel:B", "Daniel:A"])
    assert sel.markers == ("Daniel:B", "Daniel:A")
    assert rec.missing(["Daniel:A", "Daniel:C"]) == ["Daniel:C"]
    with pytest.raises(RecordingError, match="Daniel:C"):
        rec.marker_index("Daniel:C")


def test_a_model_of_one_performer_reads_another_performers_take() -> None:
    """Trained on takes whose markers say 'Daniel:', a take saying 'Anna:' (or no prefix)
    gives the events it gives with 'Daniel:'."""
    take, labels = synthesize_session(0)
    model = train([(renamed(take, "Daniel:"), labels)], TrainOptions(methods=("pose",)))
    assert all(m.startswith("Daniel:") for m in model.markers)
    test, _ = synthesize_session(100)
    want = run_recognizer(model, renamed(test, "Daniel:"), symbols=False)
    assert want, "the test take gives events"
    assert run_recognizer(model, renamed(test, "Anna:"), symbols=False) == want
    assert run_recognizer(model, test, symbols=False) == want
    both = Recording(
        np.concatenate([test.positions, test.positions], axis=1), test.times,
        tuple("Anna:" + m for m in test.markers) + tuple("Bob:" + m for m in test.markers),
        test.fps,
    )  # fmt: skip
    with pytest.raises(ConfigError, match="more than one marker"):
        run_recognizer(model, both, symbols=False)


def test_a_live_json_frame_of_another_performer_fills_the_models_markers() -> None:
    import json

    from streamrec.live.codecs.frames import decode_json_frame

    payload = json.dumps(
        {"time": 1.0, "markers": {"Anna:LFHD": [1, 2, 3], "anna:rfhd": None, "Anna:X": [0, 0, 0]}}
    )
    out = decode_json_frame(payload, ("Daniel:LFHD", "Daniel:RFHD"))
    assert out.frame.positions[0].tolist() == [1.0, 2.0, 3.0]
    assert np.isnan(out.frame.positions[1]).all()
    assert out.unknown == ("Anna:X",)
