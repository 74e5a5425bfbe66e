"""The pose method: pose vectors, its CDP against a plain reference, sound spans."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from naive_body_cdp import as_stored, cdp_table

from streamrec import ConfigError, InputError
from streamrec.events import Detection
from streamrec.kernels.body_cdp import least_gated, least_moving, least_ratio
from streamrec.kernels.pose_cdp import pose_distances_rows
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.spotter import BodyReference, BodySpotter
from streamrec.stages.pose import PoseOptions, PoseStates, part_speeds, pose_sequence
from streamrec.stages.snapping import SpanGuard


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt(sum((float(u) - float(v)) ** 2 for u, v in zip(a, b, strict=True)) / len(a))


@pytest.mark.parametrize("n_refs,dims", [(1, 1), (5, 6), (40, 12)])
def test_pose_distances_match_numpy(n_refs: int, dims: int) -> None:
    rng = np.random.default_rng(n_refs)
    lengths = np.sort(rng.integers(1, 9, n_refs))[::-1]  # longest first, as the CDP keeps them
    nmax = int(lengths[0])
    poses_m = rng.normal(size=(dims, nmax, n_refs))
    counts = np.array([np.count_nonzero(lengths > m) for m in range(nmax)], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    x = rng.normal(size=dims)
    du = np.full(int(lengths.sum()), -1.0)
    pose_distances_rows(poses_m, counts, offsets, x, du)
    want = [rms(x, poses_m[:, m, j]) for m in range(nmax) for j in range(counts[m])]
    assert du == pytest.approx(want, abs=1e-12)  # every state once, row by row


def test_the_stored_references_cost_each_distance_under_1e7_of_float64() -> None:
    rng = np.random.default_rng(5)
    refs = [rng.normal(size=(int(rng.integers(1, 30)), 19)) for _ in range(40)]
    cdp = PoseCdp(refs)
    x = rng.normal(size=19)
    got = np.empty(cdp.n_states)
    cdp.distances(x, got)
    want = np.empty(cdp.n_states)
    for r, states in enumerate(refs):
        for m, state in enumerate(states):
            j = int(cdp.rank[r])
            want[cdp.offsets[m] + j] = np.sqrt(np.mean((x - state) ** 2))
    np.testing.assert_allclose(got, want, rtol=1e-7)
    assert cdp.row_poses.dtype == np.float32


@pytest.mark.parametrize("seed", range(6))
def test_pose_cdp_matches_the_plain_recurrence(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dims = int(rng.integers(1, 5))
    refs = as_stored([rng.normal(size=(int(rng.integers(1, 7)), dims)) for _ in range(3)])
    x = rng.normal(size=(int(rng.integers(1, 15)), dims))
    # ties matter: repeat some input steps so equal costs occur
    x[1::3] = x[::3][: len(x[1::3])]
    scores, starts = PoseCdp(refs).run(x)
    for r, ref in enumerate(refs):
        S, L, sts = cdp_table(list(x), list(ref), rms)
        n = len(ref)
        for t in range(1, len(x) + 1):
            if S[t][n] == math.inf:
                assert scores[t - 1, r] == math.inf and starts[t - 1, r] == -1
            else:
                assert scores[t - 1, r] == pytest.approx(S[t][n] / L[t][n], rel=1e-12)
                assert starts[t - 1, r] == sts[t][n]


@pytest.mark.parametrize("seed", range(8))
def test_pose_partial_starts_match_the_plain_recurrence(seed: int) -> None:
    # references of unequal lengths, in no order: the kernel keeps them longest first
    rng = np.random.default_rng(50 + seed)
    dims = int(rng.integers(1, 4))
    refs = as_stored([rng.normal(size=(int(rng.integers(1, 9)), dims)) for _ in range(5)])
    x = rng.normal(size=(int(rng.integers(1, 20)), dims))
    inv = 1.0 / rng.uniform(0.5, 2.0, len(refs))
    progress = float(rng.choice([0.0, 0.5]))
    cdp = PoseCdp(refs)
    got = []
    for row in x:
        cdp.step(row)
        got.append((cdp.partial_starts(inv, progress).tolist(), cdp.partial_scores.copy()))
    for r, ref in enumerate(refs):
        S, L, sts = cdp_table(list(x), list(ref), rms)
        n = len(ref)
        lo = max(1, math.ceil(progress * n))
        for t in range(1, len(x) + 1):
            cells = [m for m in range(lo, n) if S[t][m] < math.inf and S[t][m] * inv[r] < L[t][m]]
            assert got[t - 1][0][r] == (min(sts[t][m] for m in cells) if cells else -1)
            best = min((S[t][m] / L[t][m] for m in cells), default=math.inf)
            assert got[t - 1][1][r] == pytest.approx(best, rel=1e-12)


def test_pose_cdp_refuses_bad_input() -> None:
    with pytest.raises(ConfigError, match="at least one"):
        PoseCdp([])
    with pytest.raises(ConfigError, match="one D"):
        PoseCdp([np.zeros((2, 3)), np.zeros((2, 4))])
    with pytest.raises(ConfigError, match="finite"):
        PoseCdp([np.full((2, 3), np.nan)])
    cdp = PoseCdp([np.zeros((2, 3))])
    with pytest.raises(InputError, match="shape"):
        cdp.step(np.zeros(4))
    with pytest.raises(InputError, match="NaN"):
        cdp.step(np.array([0.0, np.nan, 0.0]))


@pytest.mark.parametrize("seed", range(5))
def test_least_gated_matches_a_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scores = rng.choice([0.1, 0.2, 0.3, np.inf], size=9)
    inv = 1 / rng.choice([0.15, 0.25, 0.35], size=9)
    ok = [(s, r) for r, s in enumerate(scores) if s * inv[r] < 1]
    want = min(ok) if ok else (np.inf, 0)
    r, s = least_gated(scores, inv)
    assert (s, r) == (want[0], want[1]) or (s == want[0] == np.inf)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("gated", [True, False])
def test_least_moving_is_the_least_after_masking_the_still_matches(seed: int, gated: bool) -> None:
    # the spotter's numpy rule: matches of too few moving steps count as inf
    rng = np.random.default_rng(seed)
    n, k = 12, 30
    scores = rng.choice([0.1, 0.2, 0.3, np.inf], size=n)
    inv = 1 / rng.choice([0.15, 0.25, 0.35], size=n)
    starts = rng.integers(-1, k + 1, size=n)
    moving = np.concatenate([[0], np.cumsum(rng.random(k + 1) < 0.6)]).astype(np.int64)
    need = rng.uniform(0.0, 1.0, size=n)
    enough = (starts >= 0) & (
        moving[k + 1] - moving[np.maximum(starts, 0)] >= need * (k - starts + 1)
    )
    masked = np.where(enough, scores, np.inf)
    want = least_gated(masked, inv) if gated else least_ratio(masked, inv)
    got = least_moving(scores, inv, starts, moving, need, k, gated)
    assert got[1] == want[1] and (got[0] == want[0] or got[1] == np.inf)


def test_shared_pose_cdps_read_one_copy_of_the_references_and_keep_their_own_state() -> None:
    rng = np.random.default_rng(3)
    refs = [rng.normal(size=(int(rng.integers(2, 6)), 4)) for _ in range(4)]
    template = PoseCdp(refs)
    a, b = template.fresh(), template.fresh()
    assert a._poses_m is b._poses_m and a._S is not b._S and a.scratch is b.scratch
    alone = PoseCdp(refs)
    x = rng.normal(size=(12, 4))
    for k in range(len(x)):
        want = [v.copy() for v in alone.step(x[k])]
        got = [v.copy() for v in a.step(x[k])]
        b.step(x[-1 - k])  # another session in between
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    assert PoseCdp(refs).fresh()._poses_m is not a._poses_m  # another template: its own


@pytest.mark.parametrize("scale", [0.0, 0.6])
def test_one_pose_kernels_equal_the_numpy_of_many(scale: float) -> None:
    """kernels/pose.py against the array functions training uses: the fastest part's
    speed (part_speeds) and the projection (project)."""
    from streamrec.kernels.pose import fastest_speed, project_into
    from streamrec.stages.pose import projection_scale
    from streamrec.training.pose import project

    rng = np.random.default_rng(7)
    n = 5
    opts = PoseOptions(velocity_weight=0.75, velocity_scale=scale)
    poses = pose_sequence(np.cumsum(rng.normal(scale=0.02, size=(80, n, 3)), axis=0),
                          np.arange(80) / 60.0, opts)  # fmt: skip
    want = part_speeds(poses, n, opts)
    got = [fastest_speed(x, n, opts.velocity_weight, opts.velocity_scale) for x in poses]
    np.testing.assert_array_equal(got, want)
    assert (
        fastest_speed(poses[5], n, 0.0, scale)
        == np.inf
        == part_speeds(poses[5:6], n, PoseOptions(velocity_weight=0.0))[0]
    )
    mean, basis = rng.normal(size=6 * n), rng.normal(size=(6 * n, 4))
    out = np.empty(4)
    for x in poses[:10]:
        project_into(x, mean, basis, projection_scale(basis), out)
        np.testing.assert_allclose(out, project(x, mean, basis), rtol=1e-12, atol=1e-12)


def stream(seed: int, n: int = 200, parts: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 0.07, size=n))
    pos = np.cumsum(rng.normal(scale=0.01, size=(n, parts, 3)), axis=0)
    pos[rng.random((n, parts)) < 0.1] = np.nan
    return pos, times


@pytest.mark.parametrize("seed", range(4))
def test_pose_states_stream_equals_one_block(seed: int) -> None:
    pos, times = stream(seed)
    whole = pose_sequence(pos, times)
    states = PoseStates(pos.shape[1])
    steps = []
    for i in range(len(times)):
        got = states.update_block(pos[i : i + 1], times[i : i + 1])
        assert all(s.frame == 0 for s in got)  # decided by the frame just fed
        steps += got
    steps += states.flush()
    assert [s.index for s in steps] == list(range(len(whole)))
    np.testing.assert_array_equal(np.stack([s.pose for s in steps]), whole)
    assert states.flush() == []


def test_pose_vector_is_the_mean_position_and_its_velocity() -> None:
    # one part moving at 1 m/s along x, 4 frames per 0.1 s step
    times = np.arange(0, 1.0001, 0.025)
    pos = np.zeros((len(times), 1, 3))
    pos[:, 0, 0] = times
    opts = PoseOptions(step_s=0.1, velocity_weight=0.5, velocity_steps=2)
    x = pose_sequence(pos, times, opts)
    assert x.shape == (11, 6)
    # step k averages the frames in (0.1 (k - 1), 0.1 k]: mean time 0.1 k - 0.0375
    assert x[3, 0] == pytest.approx(0.3 - 0.0375)
    assert x[5, 3] == pytest.approx(0.5 * 1.0)  # velocity 1 m/s times the weight
    assert np.all(x[:, [1, 2, 4, 5]] == 0)


@pytest.mark.parametrize("speed", [0.2, 1.0, 3.0])
def test_directional_velocity_is_the_same_for_slow_and_fast_and_gives_back_the_speed(
    speed: float,
) -> None:
    # one part moving along x at `speed` m/s; velocity_scale s: w v / (|v| + s)
    times = np.arange(0, 1.0001, 0.025)
    pos = np.zeros((len(times), 2, 3))
    pos[:, 0, 0] = speed * times
    plain = PoseOptions(velocity_weight=0.5)
    soft = PoseOptions(velocity_weight=0.75, velocity_scale=0.6)
    x = pose_sequence(pos, times, soft)
    assert x[5, 6] == pytest.approx(0.75 * speed / (speed + 0.6))
    assert np.all(x[5, 7:] == 0)  # the resting part has no direction
    assert np.all(x[:, :6] == pose_sequence(pos, times, plain)[:, :6])  # positions unchanged
    for opts in (plain, soft):
        assert part_speeds(pose_sequence(pos, times, opts), 2, opts)[5] == pytest.approx(speed)
    with pytest.raises(ConfigError, match="velocity_scale"):
        PoseOptions(velocity_scale=-1.0)
    # models saved before the option read as plain velocities
    assert (
        PoseOptions.from_dict({"step_s": 0.1, "velocity_weight": 0.5, "velocity_steps": 2}) == plain
    )


def test_pose_states_hold_a_lost_part_and_refuse_bad_input() -> None:
    times = np.array([0.0, 0.1, 0.2, 0.3])
    pos = np.ones((4, 2, 3))
    pos[2:, 1] = np.nan
    x = pose_sequence(pos, times)
    assert np.all(np.isfinite(x)) and np.all(x[:, :6] == 1)
    states = PoseStates(2)
    with pytest.raises(InputError, match="shape"):
        states.update_block(np.zeros((2, 3, 3)), np.zeros(2))
    states.update_block(pos[:2], times[:2])
    with pytest.raises(InputError, match="decrease"):
        states.update_block(pos[:1], np.array([0.05]))
    with pytest.raises(ConfigError, match="step_s"):
        PoseOptions(step_s=0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["a", "b"]),
            st.floats(-5, 20),
            st.floats(0, 5),
            st.floats(0, 3),
        ),
        max_size=12,
    )
)
def test_span_guard_makes_sound_spans(items: list[tuple[str, float, float, float]]) -> None:
    guard = SpanGuard(origin=0.0)
    out = []
    decided = 0.0
    for label, start, length, wait in items:
        decided = max(decided, start + length + wait)
        d = guard.check(Detection(label, "body", start, start + length, 0.1, decided))
        if d is not None:
            out.append(d)
    for i, d in enumerate(out):
        assert 0.0 <= d.start < d.end <= d.decided_at
        for e in out[:i]:
            if e.label == d.label:
                assert min(d.end, e.end) <= max(d.start, e.start)  # never overlap
    assert guard.merged == len(items) - len(out)


def test_spotter_ranks_by_score_gated_by_threshold_and_skips_still_matches() -> None:
    ref_a = np.linspace(0, 1, 5)[:, None] * np.ones((1, 6))
    refs = [BodyReference("a", ref_a, 0.2), BodyReference("b", ref_a + 0.05, 0.5)]

    def run(moving: bool) -> list[Detection]:
        sp = BodySpotter(refs, cdp=PoseCdp([r.states for r in refs]), step_s=0.1, horizon=2,
                         rank="score", min_moving=0.7)  # fmt: skip
        out = []
        for k, x in enumerate([*ref_a, *np.full((4, 6), 5.0)]):
            out += sp.update(x, 0.1 * k, moving=moving)
        return out + sp.flush(1.0)

    found = run(True)
    assert [d.label for d in found] == ["a"]  # "b" has the higher score, though a lower q
    assert found[0].score == pytest.approx(0.0)
    assert run(False) == []


@pytest.fixture(scope="module")
def small_model():
    from streamrec.synth import synthesize_session
    from streamrec.training.trainer import TrainOptions, train

    takes = [synthesize_session(s, exercises=["squat", "left_punch"], reps=(2, 3)) for s in (0, 1)]
    return train(takes, TrainOptions(methods=("pose", "body", "parts")))


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), cut=st.integers(1, 400), jump=st.floats(0.0, 2.0))
def test_recognized_events_are_sound_on_random_streams(small_model, seed, cut, jump) -> None:
    """Random stretches of synthetic motion, re-timed with a jump and fed in random blocks:
    no two events of a label overlap, none starts before the first frame or ends after
    its decision, and the events equal one call on the same frames."""
    from streamrec.recognizer import Recognizer, recognize
    from streamrec.synth import synthesize_session

    rec, _ = synthesize_session(seed % 7 + 10, exercises=["squat", "left_punch"], reps=(1, 2))
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, max(1, rec.n_frames // 2)))
    pos = rec.positions[start:]
    times = rec.times[start:] + 3.0
    times[cut:] += jump  # a gap in the stream
    whole = recognize(small_model, pos, times)
    r = Recognizer(small_model)
    got, i = [], 0
    while i < len(times):
        n = int(rng.integers(1, 300))
        got += r.update_block(pos[i : i + n], times[i : i + n])
        i += n
    got += r.flush()
    assert got == whole
    dets = [e for e in got if isinstance(e, Detection)]
    for k, d in enumerate(dets):
        assert times[0] <= d.start < d.end <= d.decided_at
        for e in dets[:k]:
            if e.label == d.label:
                assert min(d.end, e.end) <= max(d.start, e.start)


@pytest.mark.parametrize("method", ["pose", "body"])
def test_candidates_are_each_ended_once_and_change_no_motion(small_model, method) -> None:
    """possible / began -> ended | cancelled: every candidate is followed by exactly one
    motion of its label or one cancel, before the next candidate; motions are unchanged."""
    from streamrec.events import Cancel, Candidate
    from streamrec.recognizer import Recognizer, recognize
    from streamrec.synth import synthesize_session

    rec, _ = synthesize_session(20, exercises=["squat", "left_punch"], reps=(2, 3))
    plain = recognize(small_model, rec.positions, rec.times, method=method)
    r = Recognizer(small_model, method=method, candidates=True)
    events = []
    for i in range(0, rec.n_frames, 97):  # blocks: streaming equals one call
        events += r.update_block(rec.positions[i : i + 97], rec.times[i : i + 97])
    events += r.flush()
    assert [e for e in events if not isinstance(e, Candidate | Cancel)] == plain
    one = recognize(small_model, rec.positions, rec.times, method=method, candidates=True)
    assert events == one
    open_: Candidate | None = None
    n_candidates = 0
    for e in events:
        if isinstance(e, Candidate):
            assert open_ is None
            assert 0.0 < e.progress <= 1.0 and e.start <= e.decided_at
            open_, n_candidates = e, n_candidates + 1
        elif isinstance(e, Cancel):
            assert open_ is not None and (e.label, e.start) == (open_.label, open_.start)
            open_ = None
        elif isinstance(e, Detection) and open_ is not None and e.label == open_.label:
            assert e.decided_at >= open_.decided_at
            open_ = None
    assert open_ is None and n_candidates > 0


def test_candidates_are_refused_for_the_parts_method(small_model) -> None:
    from streamrec.recognizer import Recognizer

    with pytest.raises(ConfigError, match="candidates"):
        Recognizer(small_model, method="parts", candidates=True)


def test_a_pose_step_is_spread_over_frames(small_model) -> None:
    """Where a grid step holds several frames, the decoder's work for a step is spread
    over the frames after the one that closes it (distances, step, decisions: one part a
    frame), so that no live frame carries a whole step; the events equal one call's."""
    from streamrec.recognizer import Recognizer, recognize
    from streamrec.spotting.body import decoder, method
    from streamrec.stages.pose import PoseStates
    from streamrec.synth import synthesize_session

    assert method.spread_lags(6) == (1, 2, 3, 4) and method.spread_lags(5) == (1, 2, 3, 4)
    assert method.spread_lags(4.999) == (0,) * 4 and method.spread_lags(1.5) == (0,) * 4
    fps = small_model.fps
    step = small_model.pose.options.step_s
    lags = method.spread_lags(step * fps)
    assert lags != (0, 0, 0), f"the fixture's {fps:g} Hz on a {step:g} s grid spreads nothing"
    rec, _ = synthesize_session(12, exercises=["squat", "left_punch"], reps=(2, 2))
    done: list[tuple[str, int]] = []
    frame = [0]
    originals = {}
    seg = decoder.SegmentDecoder
    for cls, name in ((PoseStates, "_close"), (seg, "prepare"), (seg, "step"), (seg, "decide")):
        originals[(cls, name)] = f = getattr(cls, name)

        def noted(self, *a, _f=f, _name=name, **k):
            done.append((_name, frame[0]))
            return _f(self, *a, **k)

        setattr(cls, name, noted)
    try:
        r = Recognizer(small_model)
        got = []
        for i in range(rec.n_frames):
            frame[0] = i
            got += r.update(rec.positions[i], float(rec.times[i]))
        got += r.flush()
    finally:
        for (cls, name), f in originals.items():
            setattr(cls, name, f)
    closes = [f for n, f in done if n == "_close"]
    steps = [f for m, f in done if m == "step"]
    by_part = {"prepare": [f for m, f in done if m == "prepare"], "upper": steps[0::2],
               "lower": steps[1::2], "decide": [f for m, f in done if m == "decide"]}  # fmt: skip
    n = min(len(v) for v in by_part.values())
    assert n > 20 and len(closes) >= n
    lagged = [tuple(by_part[p][i] - closes[i] for p in by_part) for i in range(n)]
    assert sum(x == lags for x in lagged) > 0.9 * n  # (a step's parts on later frames)
    per_frame: dict[int, int] = {}
    for name, f in done:
        if name in ("_close", "prepare", "step"):
            per_frame[f] = per_frame.get(f, 0) + 1
    assert sum(c > 1 for c in per_frame.values()) < 0.05 * n
    key = lambda e: repr(e)  # noqa: E731
    assert [key(e) for e in got] == [
        key(e) for e in recognize(small_model, rec.positions, rec.times)
    ]


def test_tempo_variants_play_each_few_example_reference_faster_and_slower() -> None:
    from streamrec.spotting.body.spotter import BodyReference
    from streamrec.training.pose import is_tempo_variant, tempo_variants

    rng = np.random.default_rng(3)
    few = BodyReference("few", rng.normal(size=(10, 4)), 0.7, "take-a", pause=5)
    many = [BodyReference("many", rng.normal(size=(8, 4)), 0.5, f"t{i}") for i in range(3)]
    out = tempo_variants([few, *many], 1.25, up_to=2)
    assert out[:4] == [few, *many]  # (the examples first, as they were)
    slow, fast = out[4:]
    assert [len(slow.states), len(fast.states)] == [round(10 * 1.25), round(10 / 1.25)]
    for v in (slow, fast):
        assert (v.label, v.threshold) == ("few", 0.7)
        np.testing.assert_allclose(v.states[[0, -1]], few.states[[0, -1]])  # same ends
        assert v.states.flags.c_contiguous
    assert (slow.pause, fast.pause) == (round(5 * 1.25), round(5 / 1.25))
    assert slow.source == "take-a@0.8x" and fast.source == "take-a@1.25x"
    assert [is_tempo_variant(r) for r in out] == [False] * 4 + [True] * 2
    # between the ends, the straight line between the example's states
    t = 6 * 9 / (len(slow.states) - 1)  # where its state 6 sits on the example's steps
    lo = int(t)
    want = few.states[lo] + (t - lo) * (few.states[lo + 1] - few.states[lo])
    np.testing.assert_allclose(slow.states[6], want)
    assert tempo_variants([few], 1.0, up_to=5) == [few]
    assert tempo_variants([few], 1.25, up_to=0) == [few]
    assert tempo_variants([few], 1.25, up_to=5, steps=0) == [few]
    # two steps: 1.25 and 1.25 ** 2 times as fast and as slow, in that order
    ladder = tempo_variants([few, *many], 1.25, up_to=2, steps=2)
    assert [r.source for r in ladder[:4]] == [r.source for r in out[:4]]
    assert [r.source for r in ladder[4:]] == [
        "take-a@0.8x",
        "take-a@1.25x",
        "take-a@0.64x",
        "take-a@1.5625x",
    ]
    assert [len(r.states) for r in ladder[6:]] == [round(10 * 1.5625), round(10 / 1.5625)]


@pytest.mark.parametrize(
    ("option", "why"),
    [
        ({"tempo_steps": 1.5}, "tempo_steps must be a whole number, got 1.5"),
        ({"tempo_steps": 5}, "tempo_steps must be a number in [0, 4], got 5"),
        ({"variants_up_to": 2.5}, "variants_up_to must be a whole number, got 2.5"),
        ({"tempo_variant": 0.8}, "tempo_variant must be a number in [1, 3], got 0.8"),
        # (every option whose default is a count: its default's type says so)
        ({"max_components": 3.5}, "max_components must be a whole number, got 3.5"),
        ({"velocity_steps": "x"}, "velocity_steps must be a whole number, got 'x'"),
    ],
)
def test_tempo_variant_options_are_checked(option: dict[str, float], why: str) -> None:
    from streamrec.errors import ConfigError
    from streamrec.model_options import PoseMethodOptions

    with pytest.raises(ConfigError, match=re.escape(why)):
        PoseMethodOptions(**option)  # type: ignore[arg-type]


def test_tempo_variants_are_references_the_fit_does_not_see(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One take per motion: each example gets its two variants in the model, and the fit
    of the decoder's costs decodes the takes with the examples alone."""
    import streamrec.training.trainer as trainer
    from streamrec.model_options import PoseMethodOptions
    from streamrec.synth import synthesize_session

    takes = [synthesize_session(s, exercises=["squat", "left_punch"], reps=(1, 1)) for s in (0, 1)]
    seen: list[int] = []
    fit = trainer.fit_filler

    def spy(refs, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(len(refs))
        return fit(refs, *args, **kwargs)

    monkeypatch.setattr(trainer, "fit_filler", spy)

    def model(tempo: float):  # type: ignore[no-untyped-def]
        pose = PoseMethodOptions(tempo_variant=tempo)
        return trainer.train(takes, trainer.TrainOptions(methods=("pose",), pose=pose))

    plain, varied = model(1.0), model(1.25)
    n = len(plain.pose.references)
    assert varied.pose.options.tempo_steps == 2  # (the default: 1.25x and 1.5625x)
    assert len(varied.pose.references) == 5 * n
    assert varied.training["pose_tempo_variants"].startswith(
        f"pose: {4 * n} tempo variants (1.25x and 1.5625x as fast and as slow)"
    )
    assert "pose_tempo_variants" not in plain.training
    assert seen == [n, n]
    assert varied.training["pose_filler"] == plain.training["pose_filler"]
    # what `train` prints counts the examples' references, and the variants apart
    from streamrec.training.pose import motion_summary

    plain_lines = motion_summary(takes, plain.pose.references)
    varied_lines = motion_summary(takes, varied.pose.references)
    for p_line, v_line in zip(plain_lines[:2], varied_lines[:2], strict=True):
        assert " (and 8 tempo variants)" in v_line  # (2 examples, 4 variants each)
        assert v_line.replace(" (and 8 tempo variants)", "") == p_line
    assert plain_lines[2:] == varied_lines[2:]
