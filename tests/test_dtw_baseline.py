"""The benchmarks' plain DTW template baseline (bench/dtw_baseline.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from dtw_baseline import DtwBaseline

from streamrec.synth import synthesize_session

EXERCISES = ["squat", "arm_circle"]


@pytest.fixture(scope="module")
def takes():
    return [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in (0, 1)]


@pytest.mark.parametrize("every", [False, True])
def test_spots_and_classifies_by_motion_label(takes, every) -> None:
    base = DtwBaseline(every_example=every).fit(takes)
    n_examples = sum(len(labels) for _, labels in takes)
    assert len(base.templates) == (n_examples if every else len(EXERCISES))
    assert set(base.label_of.values()) == set(EXERCISES)
    rec, labels = synthesize_session(7, exercises=EXERCISES, reps=(2, 2))
    dets = base.spot(rec)
    assert {d.label for d in dets} <= set(EXERCISES)
    assert dets
    for a in dets:  # one motion fires once: events of one label never overlap
        same = [b for b in dets if b is not a and b.label == a.label]
        assert all(min(a.end, b.end) <= max(a.start, b.start) for b in same)
    lab = labels[0]
    a, b = rec.times.searchsorted([lab.start, lab.end])
    assert base.classify(rec.frames(int(a), int(b) + 1)) == lab.label
