"""The synthetic capture sessions: determinism, body, labels, variation, sensor effects."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from streamrec import ConfigError, Label, Recording
from streamrec.synth import (
    DISTRACTORS,
    EXERCISES,
    MARKERS,
    NOMINAL_BONES,
    RIGID_PAIRS,
    NoiseOptions,
    Performer,
    SynthSession,
    render_exercise,
    sample_performer,
    session_seed,
    shared_strokes,
    synthesize_session,
    synthesize_session_full,
    write_sessions,
)
from streamrec.synth.body import MARKER_FLOOR
from streamrec.synth.motion import Timeline, minimum_jerk

CLEAN = NoiseOptions.off()
REQUIRED_MARKERS = {
    "head", "neck", "chest", "pelvis", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_wrist", "r_wrist", "l_hand", "r_hand", "l_hip", "r_hip", "l_knee", "r_knee",
    "l_ankle", "r_ankle", "l_toe", "r_toe",
}  # fmt: skip


@pytest.fixture(scope="module")
def clean() -> SynthSession:
    return synthesize_session_full(11, noise=CLEAN)


@pytest.fixture(scope="module")
def noisy() -> SynthSession:
    return synthesize_session_full(11)


def _speed(rec: Recording) -> np.ndarray:
    """Per-marker speed ``(T-1, 24)`` in m/s."""
    return np.linalg.norm(np.diff(rec.positions, axis=0), axis=2) / np.diff(rec.times)[:, None]


def _window(rec: Recording, start: float, end: float) -> slice:
    return slice(int(np.searchsorted(rec.times, start)), int(np.searchsorted(rec.times, end)))


def _spans(s: SynthSession, kind: str) -> list:
    return [sp for sp in s.spans if sp.kind == kind]


# --- determinism ---------------------------------------------------------------------------


def test_same_seed_same_session_and_different_seed_differs() -> None:
    a, la = synthesize_session(5)
    b, lb = synthesize_session(5)
    c, lc = synthesize_session(6)
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert np.array_equal(a.times, b.times)
    assert la == lb
    assert lc != la
    assert a.positions.shape != c.positions.shape or not np.array_equal(
        a.positions, c.positions, equal_nan=True
    )


def test_noise_does_not_change_the_motion(clean: SynthSession, noisy: SynthSession) -> None:
    assert noisy.labels == clean.labels
    assert noisy.performer == clean.performer
    keep = np.searchsorted(clean.recording.times, noisy.recording.times)
    diff = noisy.recording.positions - clean.recording.positions[keep]
    assert np.nanmax(np.abs(diff)) < 0.02


# --- recording shape -----------------------------------------------------------------------


def test_24_markers_shape_and_frame_rate(clean: SynthSession) -> None:
    rec = clean.recording
    assert len(MARKERS) == 24 and len(set(MARKERS)) == 24
    assert set(MARKERS) >= REQUIRED_MARKERS
    assert rec.markers == MARKERS
    assert rec.positions.shape == (rec.n_frames, 24, 3)
    assert rec.fps == 120.0
    assert np.allclose(np.diff(rec.times), 1 / 120.0)
    assert rec.times[0] == 0.0
    assert not np.isnan(rec.positions).any()


def test_frame_rate_parameter() -> None:
    rec, labels = synthesize_session(3, fps=60.0, noise=CLEAN, exercises=["squat"])
    assert rec.fps == 60.0
    assert np.allclose(np.diff(rec.times), 1 / 60.0)
    assert all(lab.end <= rec.times[-1] for lab in labels)


def test_session_length() -> None:  # (its speed: bench/, not a timed test)
    names = sorted(EXERCISES)[:12]
    rec, labels = synthesize_session(4, exercises=names, reps=(3, 3))
    assert 90.0 <= rec.duration <= 180.0
    assert len(labels) == 36


# --- labels --------------------------------------------------------------------------------


def test_labels_sorted_disjoint_and_inside(noisy: SynthSession) -> None:
    labels, rec = noisy.labels, noisy.recording
    assert labels == sorted(labels, key=lambda lab: lab.start)
    for a, b in itertools.pairwise(labels):
        assert a.end <= b.start
    assert labels[0].start > rec.times[0] and labels[-1].end < rec.times[-1]
    for lab in labels:
        assert 0.55 <= lab.end - lab.start <= 4.0, lab


def test_every_exercise_in_one_bout_of_two_to_four(noisy: SynthSession) -> None:
    counts = Counter(lab.label for lab in noisy.labels)
    assert set(counts) == set(EXERCISES)
    assert all(2 <= n <= 4 for n in counts.values()), counts
    # each exercise's repetitions are consecutive: one bout
    names = [lab.label for lab in noisy.labels]
    bouts = [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n]
    assert len(bouts) == len(EXERCISES)


def test_reps_and_exercises_parameters() -> None:
    _, labels = synthesize_session(2, reps=(3, 3), exercises=["lunge", "march"], noise=CLEAN)
    assert Counter(lab.label for lab in labels) == {"lunge": 3, "march": 3}


def test_labels_are_the_generated_repetitions(clean: SynthSession) -> None:
    reps = _spans(clean, "rep")
    assert [Label(r.name, r.start, r.end) for r in reps] == clean.labels
    rec, speed = clean.recording, _speed(clean.recording)
    for lab in clean.labels:
        w = _window(rec, lab.start, lab.end)
        assert speed[w].max() > 0.4, lab  # something moves during every repetition


def test_bad_parameters() -> None:
    with pytest.raises(ConfigError, match="unknown exercises"):
        synthesize_session(0, exercises=["moonwalk"])
    with pytest.raises(ConfigError, match="reps"):
        synthesize_session(0, reps=(3, 2))
    with pytest.raises(ConfigError, match="fps"):
        synthesize_session(0, fps=0.0)
    with pytest.raises(ConfigError, match="twice"):
        synthesize_session(0, exercises=["squat", "squat"])
    with pytest.raises(ConfigError):
        NoiseOptions(noise_mm=-1.0)
    with pytest.raises(ConfigError, match="tempo"):
        Performer(tempo=0.0)
    with pytest.raises(ConfigError, match="lacks"):
        Performer(bones={"thigh": 0.4})


# --- the body ------------------------------------------------------------------------------


def test_bones_keep_their_length_on_clean_data(clean: SynthSession) -> None:
    rec, p = clean.recording, clean.performer
    for a, b in RIGID_PAIRS:
        d = np.linalg.norm(
            rec.positions[:, rec.marker_index(a)] - rec.positions[:, rec.marker_index(b)], axis=1
        )
        assert d.max() - d.min() < 1e-9, (a, b)
    arm = (
        rec.positions[:, rec.marker_index("l_elbow")]
        - rec.positions[:, rec.marker_index("l_shoulder")]
    )
    assert np.allclose(np.linalg.norm(arm, axis=1), p.bone("upper_arm"))
    shank = (
        rec.positions[:, rec.marker_index("r_ankle")] - rec.positions[:, rec.marker_index("r_knee")]
    )
    assert np.allclose(np.linalg.norm(shank, axis=1), p.bone("shank"))


def test_bone_lengths_vary_across_performers_within_15_percent() -> None:
    rng = np.random.default_rng(0)
    performers = [sample_performer(rng) for _ in range(40)]
    for bone, nominal in NOMINAL_BONES.items():
        ratios = np.array([p.bone(bone) / nominal for p in performers])
        assert ratios.min() >= 0.85 and ratios.max() <= 1.15, bone
        assert ratios.std() > 0.03, bone
    heights = np.array([p.height for p in performers])
    assert heights.max() / heights.min() > 1.1
    tempos = np.array([p.tempo for p in performers])
    amps = np.array([p.amplitude for p in performers])
    assert 0.7 <= tempos.min() < 0.85 and 1.15 < tempos.max() <= 1.3
    assert 0.8 <= amps.min() < 0.9 and 1.1 < amps.max() <= 1.2


def test_a_session_without_rests_is_the_same_performance_closer_together() -> None:
    """``rests=False``: the same repetitions (labels, their lengths, the distractors), no
    rest but the take's first and last and no pause, so the take is shorter."""
    with_rests = synthesize_session_full(11, noise=CLEAN)
    without = synthesize_session_full(11, noise=CLEAN, rests=False)
    assert [lab.label for lab in without.labels] == [lab.label for lab in with_rests.labels]
    np.testing.assert_allclose([lab.end - lab.start for lab in without.labels],
                               [lab.end - lab.start for lab in with_rests.labels])  # fmt: skip
    kinds = [sp.kind for sp in without.spans]
    assert "pause" not in kinds and kinds.count("rest") == 2
    rests = [sp for sp in without.spans if sp.kind == "rest"]
    assert rests[0].start == 0.0 and rests[-1].end == pytest.approx(
        max(sp.end for sp in without.spans)
    )
    assert kinds.count("distractor") == [sp.kind for sp in with_rests.spans].count("distractor")
    assert without.recording.duration < 0.8 * with_rests.recording.duration
    # the gaps between labelled repetitions are movement only: transitions, distractors
    for a, b in itertools.pairwise(without.labels):
        between = [sp for sp in without.spans if a.end <= sp.start < b.start]
        assert {sp.kind for sp in between} <= {"transition", "distractor", "stroke"}, between


def test_performers_differ_in_sessions() -> None:
    a = synthesize_session_full(1, noise=CLEAN, exercises=["arm_raise_side"])
    b = synthesize_session_full(2, noise=CLEAN, exercises=["arm_raise_side"])
    assert a.performer != b.performer
    for s in (a, b):  # the arm really is the performer's
        rec = s.recording
        arm = np.linalg.norm(
            rec.positions[:, rec.marker_index("r_wrist")]
            - rec.positions[:, rec.marker_index("r_elbow")],
            axis=1,
        )
        assert np.allclose(arm, s.performer.bone("forearm"))


def test_tempo_and_amplitude_change_the_movement() -> None:
    slow = render_exercise("arm_raise_side", Performer(tempo=0.8))
    fast = render_exercise("arm_raise_side", Performer(tempo=1.2))
    (rs,), (rf,) = ([sp for sp in t.spans if sp.kind == "rep"] for t in (slow, fast))
    assert (rs.end - rs.start) / (rf.end - rf.start) == pytest.approx(1.2 / 0.8)
    top = [
        render_exercise("arm_raise_front", Performer(amplitude=a))
        .positions[:, MARKERS.index("r_hand"), 2]
        .max()
        for a in (0.8, 1.0)
    ]
    assert top[1] - top[0] > 0.1


def test_standing_pose_faces_plus_y_feet_on_floor() -> None:
    take = render_exercise("arm_raise_side")
    p = dict(zip(MARKERS, take.positions[0], strict=True))
    assert p["r_shoulder"][0] > 0 > p["l_shoulder"][0]  # right hand is +x when facing +y
    assert p["l_toe"][1] > p["l_heel"][1]
    assert p["head_top"][2] == pytest.approx(Performer().height)
    for m in ("l_heel", "l_toe", "r_heel", "r_toe"):
        assert p[m][2] == pytest.approx(MARKER_FLOOR)


def test_feet_never_below_the_floor_and_planted_feet_do_not_slide() -> None:
    performer = sample_performer(np.random.default_rng(3))
    feet = [MARKERS.index(m) for m in ("l_heel", "l_toe", "r_heel", "r_toe")]
    for name in EXERCISES:
        pos = render_exercise(name, performer).positions
        low = pos[:, feet, 2].min(axis=1)
        assert low.min() >= MARKER_FLOOR - 1e-9, name
        for k in feet:
            on_floor = (pos[1:, k, 2] < MARKER_FLOOR + 5e-4) & (
                pos[:-1, k, 2] < MARKER_FLOOR + 5e-4
            )
            step = np.linalg.norm(np.diff(pos[:, k, :2], axis=0), axis=1)
            assert step[on_floor].sum() < 0.03, (name, MARKERS[k])


def test_every_exercise_returns_to_its_start_pose() -> None:
    for ex in [*EXERCISES.values(), *DISTRACTORS.values()]:
        tl = Timeline()
        tl.to_pose(ex.start_pose(), 1.0)
        start = tl.state.copy()
        for beat in ex.beats:
            tl.beat(beat)
        assert np.allclose(tl.state, start), ex.name
        assert 0.8 <= ex.duration <= 3.6 or ex.name in DISTRACTORS, ex.name


def test_minimum_jerk_timing() -> None:
    tau = np.linspace(0, 1, 101)
    s = minimum_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and s[50] == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0)
    # speed starts and ends at zero: clear start/stop structure
    take = render_exercise("arm_raise_side")
    v = np.linalg.norm(np.diff(take.positions[:, MARKERS.index("l_wrist")], axis=0), axis=1) * 120
    for sp in take.spans:
        if sp.kind == "stroke":
            i, j = round(sp.start * 120), round(sp.end * 120)
            assert v[i] < 0.01 and v[j - 1] < 0.01 and v[i:j].max() > 1.0


# --- shared strokes ------------------------------------------------------------------------


def _stroke_path(
    name: str, stroke: str, marker: str, origin: str, performer: Performer
) -> np.ndarray:
    """``marker − origin`` during the first ``stroke`` of one repetition, resampled to 60 points."""
    take = render_exercise(name, performer)
    sp = next(s for s in take.spans if s.kind == "stroke" and s.name == stroke)
    rel = take.positions[:, MARKERS.index(marker)] - take.positions[:, MARKERS.index(origin)]
    t = np.linspace(sp.start, sp.end, 60)
    return np.stack([np.interp(t, take.times, rel[:, k]) for k in range(3)], axis=1)


@pytest.mark.parametrize(
    ("a", "b", "stroke", "marker", "origin"),
    [
        ("jumping_jack", "arm_raise_side", "arm_side_up_l", "l_wrist", "l_shoulder"),
        ("side_bend_left", "arm_raise_side", "arm_side_up_r", "r_hand", "r_shoulder"),
        ("overhead_clap", "arm_raise_front", "arm_front_up_r", "r_wrist", "r_shoulder"),
        ("one_two_punch", "left_punch", "punch_back_l", "l_wrist", "l_shoulder"),
        ("lunge", "squat", "knee_bend_r", "r_knee", "r_hip"),
        ("march", "right_knee_lift", "knee_down_r", "r_ankle", "r_hip"),
    ],
)
def test_shared_strokes_move_the_part_identically(
    a: str, b: str, stroke: str, marker: str, origin: str
) -> None:
    performer = sample_performer(np.random.default_rng(8))  # different tempo and size
    path_a = _stroke_path(a, stroke, marker, origin, performer)
    path_b = _stroke_path(b, stroke, marker, origin, performer)
    travel = np.linalg.norm(path_a[-1] - path_a[0]) + np.ptp(path_a, axis=0).max()
    assert travel > 0.1
    assert np.abs(path_a - path_b).max() < 0.003


def test_different_strokes_do_differ() -> None:
    performer = sample_performer(np.random.default_rng(8))
    side = _stroke_path("arm_raise_side", "arm_side_up_l", "l_wrist", "l_shoulder", performer)
    front = _stroke_path("arm_raise_front", "arm_front_up_l", "l_wrist", "l_shoulder", performer)
    assert np.abs(side - front).max() > 0.2


def test_exercises_share_strokes_but_differ_as_sequences() -> None:
    shared = shared_strokes()
    assert {"jumping_jack", "arm_raise_side"} <= set(shared["arm_side_up_l"])
    assert {"overhead_clap", "arm_raise_front"} <= set(shared["arm_front_up_l"])
    assert {"left_punch", "one_two_punch"} <= set(shared["punch_back_l"])
    assert {"squat", "lunge"} <= set(shared["knee_bend_r"])
    assert {"march", "left_knee_lift"} <= set(shared["knee_up_l"])
    assert len(EXERCISES) >= 12
    sequences = [e.strokes for e in EXERCISES.values()]
    assert len(set(sequences)) == len(sequences)
    assert not set(EXERCISES) & set(DISTRACTORS)


# --- rests and distractors -----------------------------------------------------------------


def test_rests_are_near_still_with_feet_on_the_floor(clean: SynthSession) -> None:
    rec, speed = clean.recording, _speed(clean.recording)
    feet = [rec.marker_index(m) for m in ("l_heel", "l_toe", "r_heel", "r_toe")]
    rests = _spans(clean, "rest")
    assert rests
    for sp in rests:
        assert 0.5 <= sp.end - sp.start <= 4.0 + 1e-9
        w = _window(rec, sp.start + 0.05, sp.end - 0.05)
        assert np.percentile(speed[w], 95) < 0.08 and speed[w].max() < 0.15, sp
        z = rec.positions[w][:, feet, 2]
        assert np.all(np.abs(z - MARKER_FLOOR) < 0.005), sp
    still = speed[_window(rec, rests[0].start + 0.05, rests[0].end - 0.05)]
    assert still.max() > 0  # postural sway: never perfectly frozen


def test_distractors_move_but_are_not_labelled(clean: SynthSession) -> None:
    rec, speed = clean.recording, _speed(clean.recording)
    rests = _spans(clean, "rest")
    rest_speed = np.percentile(
        np.concatenate([speed[_window(rec, r.start, r.end)] for r in rests]), 95
    )
    distractors = _spans(clean, "distractor")
    assert len(distractors) >= 2
    for d in distractors:
        assert d.name in DISTRACTORS
        assert speed[_window(rec, d.start, d.end)].max() > max(0.1, 2 * rest_speed), d
        for lab in clean.labels:
            assert lab.end <= d.start or lab.start >= d.end, (lab, d)
    quiet = synthesize_session_full(11, noise=CLEAN, distractors=False)
    assert not _spans(quiet, "distractor")


# --- sensor effects ------------------------------------------------------------------------


def _nan_runs(column: np.ndarray) -> list[int]:
    padded = np.concatenate([[False], column, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(int)))
    return list(edges[1::2] - edges[::2])


def test_occlusion_gaps_when_enabled_absent_when_disabled(
    noisy: SynthSession, clean: SynthSession
) -> None:
    missing = np.isnan(noisy.recording.positions[:, :, 0])
    assert np.array_equal(missing, np.isnan(noisy.recording.positions).any(axis=2))
    runs = [r for k in range(24) for r in _nan_runs(missing[:, k])]
    assert len(runs) > 30
    seconds = np.array(runs) / 120.0
    assert np.median(seconds) < 0.2  # mostly short
    assert np.mean(seconds <= 0.25) > 0.7
    assert not np.isnan(clean.recording.positions).any()
    more = synthesize_session_full(
        11, noise=NoiseOptions(gaps_per_minute=4.0, long_gap_fraction=0.3)
    )
    longest = max(
        r for k in range(24) for r in _nan_runs(np.isnan(more.recording.positions[:, k, 0]))
    )
    assert 0.5 * 120 <= longest <= 3.0 * 120


def test_tremor_shakes_the_hands_only() -> None:
    off = synthesize_session_full(9, noise=CLEAN, exercises=["squat"])
    on = synthesize_session_full(
        9, noise=NoiseOptions(noise_mm=0, gaps_per_minute=0, drop_rate=0), exercises=["squat"]
    )
    d = on.recording.positions - off.recording.positions
    for m in ("l_hand", "r_hand", "l_wrist", "r_wrist"):
        amp = np.abs(d[:, MARKERS.index(m)]).max()
        assert 0.0003 < amp < 0.006, m
    others = [MARKERS.index(m) for m in MARKERS if not m.endswith(("_hand", "_wrist"))]
    assert np.abs(d[:, others]).max() == 0.0
    hand = d[:, MARKERS.index("r_hand")]
    spectrum = np.abs(np.fft.rfft(hand - hand.mean(axis=0), axis=0)).sum(axis=1)
    freqs = np.fft.rfftfreq(hand.shape[0], 1 / 120.0)
    assert 7.0 <= freqs[spectrum.argmax()] <= 13.0


def test_marker_noise_level(clean: SynthSession) -> None:
    jitter = synthesize_session_full(
        11, noise=NoiseOptions(tremor_mm=0, gaps_per_minute=0, drop_rate=0)
    )
    d = jitter.recording.positions - clean.recording.positions
    assert 0.001 <= np.std(d) <= 0.002
    scaled = synthesize_session_full(11, noise=NoiseOptions().scaled(0.0))
    assert np.array_equal(scaled.recording.positions, clean.recording.positions)


def test_dropped_frames_make_times_non_uniform(noisy: SynthSession) -> None:
    steps = np.diff(noisy.recording.times)
    assert steps.max() > 1.5 / 120 and np.median(steps) == pytest.approx(1 / 120)
    assert noisy.recording.n_frames < synthesize_session_full(11, noise=CLEAN).recording.n_frames


def test_performer_placement_in_the_room() -> None:
    p = Performer(offset=(1.0, -0.5), heading=np.pi / 2)
    rec, _ = synthesize_session(0, performer=p, noise=CLEAN, exercises=["squat"])
    first = dict(zip(MARKERS, rec.positions[0], strict=True))
    assert first["pelvis"][:2] == pytest.approx([1.0, -0.5], abs=0.02)
    # turned a quarter left: facing -x, so the right shoulder is towards +y
    assert first["r_shoulder"][1] - first["l_shoulder"][1] > 0.3


# --- files ---------------------------------------------------------------------------------


def test_write_sessions_is_reproducible(tmp_path: Path) -> None:
    from streamrec.formats import read_labels, read_recording

    calls: list[tuple[int, int]] = []
    a = write_sessions(tmp_path / "a", 2, 42, fmt="npz", progress=lambda i, n: calls.append((i, n)))
    b = write_sessions(tmp_path / "b", 2, 42, fmt="npz")
    assert [p.name for p in a] == ["session_000.npz", "session_001.npz"]
    assert calls == [(1, 2), (2, 2)]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes()
        la = pa.with_name(pa.name.replace(".npz", ".labels.csv"))
        assert la.read_bytes() == pb.with_name(la.name).read_bytes()
        assert la.read_text().splitlines()[0] == "label,start,end"
    rec, labels = synthesize_session(session_seed(42, 1))
    back = read_recording(a[1])
    assert np.array_equal(back.positions, rec.positions, equal_nan=True)
    assert read_labels(tmp_path / "a" / "session_001.labels.csv") == labels
    assert session_seed(42, 0) != session_seed(42, 1) != session_seed(43, 1)


def test_write_sessions_csv(tmp_path: Path) -> None:
    from streamrec.formats import read_recording

    (path,) = write_sessions(tmp_path, 1, 5, fmt="csv", fps=60.0)
    assert path.name == "session_000.csv" and (tmp_path / "session_000.labels.csv").exists()
    rec = read_recording(path)
    assert rec.markers == MARKERS and rec.n_frames > 60 * 60
    with pytest.raises(ConfigError, match="fmt"):
        write_sessions(tmp_path, 1, 5, fmt="c3d")
