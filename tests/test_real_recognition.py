"""Recognition on real Kinect skeletons of people the model has never seen (MSR Action3D
in ``../shared/data``; skipped with the reason where that folder is absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from streamrec.events import Detection
from streamrec.formats.datasets import MSR_ACTION3D_ACTIONS, msr_action3d_info, read_msr_action3d
from streamrec.recognizer import Recognizer, recognize
from streamrec.recording import Label, Recording
from streamrec.training.trainer import train

ACTIONS = (1, 2, 5, 6, 13, 14)  # high arm wave, horizontal wave, forward punch, high
# throw, bend, forward kick: one- and two-arm, torso and leg motions


@pytest.fixture(scope="module")
def msr(shared_data: Path) -> dict[int, list[tuple[int, Recording]]]:
    """Per subject 1-3, its clips of ``ACTIONS``: ``(action, clip)``."""
    out: dict[int, list[tuple[int, Recording]]] = {}
    for f in sorted((shared_data / "msr_action3d_subset" / "real_world_coordinates").glob("*.txt")):
        a, s, _ = msr_action3d_info(f)
        if a in ACTIONS:
            out.setdefault(s, []).append((a, read_msr_action3d(f)))
    if not all(out.get(s) for s in (1, 2, 3)):
        pytest.skip("MSR Action3D subjects 1-3 are not all in the shared data")
    return out


@pytest.fixture(scope="module")
def msr_model(msr):
    takes = [
        (rec, [Label(MSR_ACTION3D_ACTIONS[a], float(rec.times[0]), float(rec.times[-1]))])
        for s in (1, 3)
        for a, rec in msr[s]
    ]
    return train(takes)


def joined(clips: list[tuple[int, Recording]]) -> tuple[Recording, list[str]]:
    """The clips one after another with a 1 s rest (the last frame held) between them."""
    pieces, labels = [], []
    for a, rec in clips:
        pos = np.where(np.isnan(rec.positions), 0.0, rec.positions)
        if pieces:
            pieces.append(np.repeat(pieces[-1][-1:], round(rec.fps), axis=0))
        pieces.append(pos)
        labels.append(MSR_ACTION3D_ACTIONS[a])
    positions = np.concatenate(pieces)
    first = clips[0][1]
    times = np.arange(len(positions)) / first.fps
    return Recording(positions, times, first.markers, first.fps, "m", "joined"), labels


def test_most_whole_clips_of_other_people_are_recognized(msr, msr_model) -> None:
    """Clips of subject 2, never seen: the lowest-score motion names the action far
    more often than chance (1 in 6); the references were whole activities (rest around
    them), so each clip is matched whole."""
    assert sum(r.whole for r in msr_model.pose.references) > len(msr_model.pose.references) / 2
    right = total = 0
    for s in (2,):
        for a, rec in msr[s]:
            found = [e for e in recognize(msr_model, rec.positions, rec.times)
                     if isinstance(e, Detection)]  # fmt: skip
            right += (
                bool(found) and min(found, key=lambda d: d.score).label == MSR_ACTION3D_ACTIONS[a]
            )
            total += 1
    assert right / total >= 0.4  # 11 of 18 here; chance is 3 of 18


def test_a_real_stream_frame_by_frame_equals_one_call(msr, msr_model) -> None:
    rec, labels = joined(msr[2])
    batch = recognize(msr_model, rec.positions, rec.times)
    motions = [e for e in batch if isinstance(e, Detection)]
    assert len(motions) >= len(labels) // 2
    r = Recognizer(msr_model)
    stream = []
    for i in range(rec.n_frames):
        stream.extend(r.update(rec.positions[i], rec.times[i]))
    stream.extend(r.flush())
    assert stream == batch
    # sound: one label's events never overlap, none ends after it is decided
    for e in motions:
        assert rec.times[0] <= e.start <= e.end <= e.decided_at
    for x in motions:
        for y in motions:
            if x is not y and x.label == y.label:
                assert x.end <= y.start or y.end <= x.start


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 10_000), cut=st.integers(1, 600), jump=st.floats(0.0, 2.0))
def test_whole_activity_events_are_sound_on_random_real_streams(msr, msr_model, seed, cut, jump):
    """A model whose references are whole activities (the whole-activity path runs):
    random orders of subject 2's clips, re-timed with a jump and fed in random blocks,
    give what one call gives, and the events are sound."""
    rng = np.random.default_rng(seed)
    clips = [msr[2][i] for i in rng.permutation(len(msr[2]))[:6]]
    rec, _ = joined(clips)
    times = rec.times + 3.0
    times[cut:] += jump
    whole = recognize(msr_model, rec.positions, times)
    r = Recognizer(msr_model)
    got, i = [], 0
    while i < len(times):
        n = int(rng.integers(1, 200))
        got += r.update_block(rec.positions[i : i + n], times[i : i + n])
        i += n
    got += r.flush()
    assert got == whole
    dets = [e for e in got if isinstance(e, Detection)]
    for k, d in enumerate(dets):
        assert times[0] <= d.start <= d.end <= d.decided_at
        for e in dets[:k]:
            if e.label == d.label:
                assert min(d.end, e.end) <= max(d.start, e.start)
