"""Time jumps: a gap beyond ``max_gap`` (either way) restarts the stream in O(1)."""

from __future__ import annotations

import pytest

from streamrec import ConfigError, InputError
from streamrec.events import Detection, Symbol
from streamrec.recognizer import Recognizer, recognize
from streamrec.synth import synthesize_session
from streamrec.training.trainer import TrainOptions, train

EXERCISES = ["jumping_jack", "squat", "left_punch"]
METHODS = ["pose", "body", "parts"]


@pytest.fixture(scope="module")
def model():
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in range(3)]
    return train(takes, TrainOptions(methods=("pose", "body", "parts")))


@pytest.fixture(scope="module")
def take():
    rec, _ = synthesize_session(40, exercises=EXERCISES, reps=(2, 2))
    return rec.frames(0, 2400)


def key(e, shift: int = 0):
    if isinstance(e, Symbol):
        return ("s", e.part, e.symbol, e.start_frame + shift, e.end_frame + shift)
    if isinstance(e, Detection):
        return ("m", e.label, e.start, e.end, e.score, e.start_frame + shift * (e.start_frame >= 0))
    return (type(e).__name__, e.label, e.start)


def split_equals_two_streams(model, take, method, jump):
    """Events of the take with a jump in the middle == the two halves recognized alone."""
    n = take.n_frames // 2
    times = take.times.copy()
    times[n:] += jump - (times[n] - times[n - 1])
    whole = recognize(model, take.positions, times, method=method)
    first = recognize(model, take.positions[:n], times[:n], method=method)
    second = recognize(model, take.positions[n:], times[n:], method=method)
    return whole, first, second, n


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("jump", [1e5, -1e4, 6.0])
def test_a_gap_restarts_the_stream(model, take, method, jump) -> None:
    whole, first, second, n = split_equals_two_streams(model, take, method, jump)
    assert [key(e) for e in whole] == [key(e) for e in first] + [key(e, n) for e in second]
    assert any(isinstance(e, Detection) for e in second)


@pytest.mark.parametrize("method", ["pose", "body"])
def test_gap_frame_by_frame_equals_one_call(model, take, method) -> None:
    times = take.times.copy()
    times[1000:] += 1e6
    batch = recognize(model, take.positions, times, method=method)
    r = Recognizer(model, method=method)
    out = []
    for i in range(take.n_frames):
        out.extend(r.update(take.positions[i], times[i]))
    out.extend(r.flush())
    assert r.restarts == 1 and r.n_frames == take.n_frames
    assert [key(e) for e in out] == [key(e) for e in batch]


def test_a_gap_within_max_gap_does_not_restart(model, take) -> None:
    times = take.times.copy()
    times[1000:] += 3.0
    r = Recognizer(model, max_gap=5.0)
    r.update_block(take.positions, times)
    assert r.restarts == 0


@pytest.mark.parametrize("method", METHODS)
def test_a_refused_frame_changes_nothing(model, take, method) -> None:
    """A backwards time (within max_gap) or a NaN time is refused before any state moves."""
    n = 1200
    clean = Recognizer(model, method=method)
    a = clean.update_block(take.positions[:n], take.times[:n])
    b = clean.update_block(take.positions[n:], take.times[n:]) + clean.flush()
    r = Recognizer(model, method=method)
    got = r.update_block(take.positions[:n], take.times[:n])
    with pytest.raises(InputError, match="does not increase"):
        r.update(take.positions[n], take.times[n - 1] - 0.1)
    with pytest.raises(InputError, match="not finite"):
        r.update(take.positions[n], float("nan"))
    with pytest.raises(InputError, match="does not increase"):
        r.update_block(take.positions[n : n + 3], take.times[[n, n + 2, n + 1]])
    got += r.update_block(take.positions[n:], take.times[n:]) + r.flush()
    assert [key(e) for e in got] == [key(e) for e in a + b]


def test_max_gap_option_is_checked(model) -> None:
    for bad in (0, -1.0, float("nan"), "5"):
        with pytest.raises(ConfigError, match="max_gap"):
            Recognizer(model, max_gap=bad)  # type: ignore[arg-type]


def test_the_frame_gate_is_one_rule() -> None:
    """next / new take / duplicate / late, on floats one frame at a time and on a block
    at once alike; a bad option names itself."""
    import numpy as np

    from streamrec.gate import FrameGate, Order

    gate = FrameGate(2, max_gap=5.0, back_gap=0.5)
    cases = [(None, 3.0, Order.NEXT), (1.0, 1.1, Order.NEXT), (1.0, 6.0, Order.NEXT),
             (1.0, 6.01, Order.NEW_TAKE), (1.0, 0.4, Order.NEW_TAKE),
             (1.0, 1.0, Order.DUPLICATE), (1.0, 0.6, Order.LATE)]  # fmt: skip
    for last, t, want in cases:
        assert gate.order(last, t) is want, (last, t)
    frame = np.zeros((2, 3))
    assert gate.fault(frame, 1.1, 1.0) is None
    assert gate.fault(frame, 0.9, 1.0) == "time 0.900000 s does not increase (last 1.000000 s)"
    assert gate.fault(np.zeros((3, 3)), 1.1, 1.0) == "positions of shape (3, 3), expected (2, 3)"
    assert gate.fault(frame, float("nan"), 1.0) == "time nan is not finite"
    times = np.array([0.0, 0.1, 9.0, 9.1, 8.0, 8.1] + [8.1 + 0.1 * i for i in range(1, 20)])
    for block in (times[:6], times):  # (the float path and the numpy path)
        assert gate.takes(None, block) == ([2, 4], float(block[-1]))
    with pytest.raises(InputError, match="does not increase"):
        gate.takes(None, np.array([0.0, 0.1, 0.1]))
    far = np.zeros((2, 2, 3))
    far[1, 0, 2] = 1e4
    assert gate.far(far).tolist() == [False, True]
    for bad in (0, -1.0, float("nan"), "5"):
        with pytest.raises(ConfigError, match="back_gap must be a positive number"):
            FrameGate(2, back_gap=bad)  # type: ignore[arg-type]


def test_source_pipeline_and_recognizer_share_the_gate(model) -> None:
    from streamrec.gate import FrameGate
    from streamrec.live.sources.base import QueueSource

    r = Recognizer(model, max_gap=2.0)
    assert r.gate == FrameGate(len(model.markers), 2.0, r.gate.back_gap)
    assert QueueSource(max_gap=2.0, back_gap=0.5).gate == FrameGate(None, 2.0, 0.5)
    with pytest.raises(ConfigError, match="max_gap must be a positive number"):
        QueueSource(max_gap=0)
