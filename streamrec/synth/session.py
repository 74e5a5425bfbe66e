"""Whole capture sessions: bouts of exercises, rests, distractors, sway and sensor effects."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from streamrec.errors import ConfigError
from streamrec.recording import Label, Recording
from streamrec.synth.body import (
    DOF_INDEX,
    DOFS,
    MARKERS,
    NEUTRAL,
    Performer,
    forward_kinematics,
    sample_performer,
)
from streamrec.synth.exercises import DISTRACTORS, EXERCISES
from streamrec.synth.motion import Exercise, Span, Timeline
from streamrec.synth.noise import NoiseOptions, apply_noise

#: Postural sway, RMS degrees per DOF at ``Performer.sway == 1`` (slow, 0.05-0.4 Hz).
SWAY_DEG: dict[str, float] = {
    "spine_flex": 0.4,
    "spine_bend": 0.3,
    "neck_flex": 0.7,
    "neck_twist": 1.0,
    "l_sh_flex": 0.5,
    "r_sh_flex": 0.5,
    "l_sh_abd": 0.4,
    "r_sh_abd": 0.4,
    "l_elbow": 0.7,
    "r_elbow": 0.7,
}
#: RMS degrees of the whole-body inverted-pendulum sway about the ankles.
PENDULUM_DEG = 0.25


@dataclass(frozen=True)
class SynthSession:
    """A generated session and everything known about it.

    ``labels`` are the exercise repetitions; ``spans`` is the full timeline (repetitions,
    transitions, rests, pauses between repetitions, distractors and every stroke).
    """

    recording: Recording
    labels: list[Label]
    spans: list[Span]
    performer: Performer
    seed: int


@dataclass(frozen=True)
class Take:
    """Clean rendering of one exercise (no sway, no sensor effects) for inspection and tests."""

    positions: np.ndarray
    times: np.ndarray
    spans: list[Span]


def session_seed(seed: int, index: int) -> int:
    """The seed of session ``index`` of a batch generated from ``seed``."""
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1)[0])


def _sway(
    rng: np.random.Generator, times: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Slow random DOF offsets ``(T, D)`` and pendulum angles ``(T, 2)`` (degrees)."""

    def wander(rms: float) -> np.ndarray:
        freqs = rng.uniform(0.05, 0.4, size=3)
        phases = rng.uniform(0.0, 2 * np.pi, size=3)
        weights = rng.uniform(0.5, 1.0, size=3)
        weights *= rms * np.sqrt(2.0) / np.sqrt(np.sum(weights**2))
        return np.sin(2 * np.pi * freqs * times[:, None] + phases) @ weights

    q = np.zeros((times.size, len(DOFS)))
    for name, rms in SWAY_DEG.items():
        q[:, DOF_INDEX[name]] = wander(rms * scale)
    pendulum = np.stack([wander(PENDULUM_DEG * scale), wander(PENDULUM_DEG * scale)], axis=1)
    # The body leans over the ankles: the feet stay flat (pitch; the roll is too small to see).
    q[:, DOF_INDEX["l_ankle"]] -= pendulum[:, 0]
    q[:, DOF_INDEX["r_ankle"]] -= pendulum[:, 0]
    return q, pendulum


def _place(pos: np.ndarray, performer: Performer) -> np.ndarray:
    """Turn and move the performer into the room."""
    c, s = np.cos(performer.heading), np.sin(performer.heading)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pos @ turn.T + np.array([performer.offset[0], performer.offset[1], 0.0])


def _jitter(rng: np.random.Generator, spread: float) -> float:
    return float(np.clip(1.0 + spread * rng.normal(), 1.0 - 2.5 * spread, 1.0 + 2.5 * spread))


def _perform(
    tl: Timeline,
    ex: Exercise,
    kind: str,
    tempo: float,
    amplitude: float,
) -> tuple[float, float]:
    """Append one repetition (beats only) and record it; returns its (start, end)."""
    start = tl.t
    for beat in ex.beats:
        tl.beat(beat, tempo=tempo, amplitude=amplitude)
    tl.spans.append(Span(kind, ex.name, start, tl.t))
    return start, tl.t


def _transition(tl: Timeline, pose: Mapping[str, float], seconds: float, amp: float) -> None:
    start = tl.t
    if tl.to_pose(pose, seconds, amp):
        tl.spans.append(Span("transition", "transition", start, tl.t))


def _plan(
    rng: np.random.Generator,
    performer: Performer,
    names: Sequence[str],
    reps: tuple[int, int],
    distractors: bool,
    rests: bool = True,
) -> tuple[Timeline, list[Label]]:
    """The session's timeline: bouts in random order with rests and distractors between
    (``rests`` False: no rest between bouts, no pause between repetitions, the same
    draws otherwise, so the same seed performs the same movements closer together)."""
    tl = Timeline(performer)
    labels: list[Label] = []
    order = [names[i] for i in rng.permutation(len(names))]
    n_gaps = len(order) + 1  # before each bout, and after the last
    with_distractor: set[int] = set()
    if distractors:
        k = min(n_gaps, max(2, int(rng.integers(n_gaps // 4, n_gaps // 3 + 2))))
        with_distractor = {int(i) for i in rng.choice(n_gaps, size=k, replace=False)}
    pool = sorted(DISTRACTORS)
    p = performer

    def hold(seconds: float, kind: str, always: bool = False) -> None:
        if rests or always:
            tl.hold(seconds, kind)

    def rest(gap: int, seconds: float) -> None:
        ends = gap in (0, len(order))  # (a take begins and ends still, rests or not)
        if gap in with_distractor:
            hold(rng.uniform(0.6, 1.5), "rest", always=gap == 0)
            d = DISTRACTORS[pool[int(rng.integers(len(pool)))]]
            tempo = p.tempo * _jitter(rng, 0.1)
            _perform(tl, d, "distractor", tempo, p.amplitude * _jitter(rng, 0.1))
            hold(rng.uniform(0.8, 2.0), "rest", always=gap == len(order))
        else:
            hold(seconds, "rest", always=ends)

    for gap, name in enumerate(order):
        rest(gap, rng.uniform(1.0, 4.0) if gap else rng.uniform(1.0, 2.0))
        ex = EXERCISES[name]
        bout_tempo = p.tempo * _jitter(rng, 0.04)
        bout_amp = p.amplitude * _jitter(rng, 0.03)
        _transition(tl, ex.start_pose(), rng.uniform(0.7, 1.1) / bout_tempo, bout_amp)
        n = int(rng.integers(reps[0], reps[1] + 1))
        for r in range(n):
            tempo = bout_tempo * _jitter(rng, p.tempo_jitter)
            amp = bout_amp * _jitter(rng, p.amplitude_jitter)
            start, end = _perform(tl, ex, "rep", tempo, amp)
            labels.append(Label(name, start, end))
            if r < n - 1 and rng.random() < 0.7:
                hold(rng.uniform(0.05, 0.35) / tempo, "pause")
        _transition(tl, NEUTRAL, rng.uniform(0.7, 1.1) / bout_tempo, 1.0)
    rest(len(order), rng.uniform(1.0, 2.5))
    return tl, labels


def _check(fps: float, reps: tuple[int, int], names: Sequence[str]) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be positive, got {fps}")
    lo, hi = reps
    if not 1 <= lo <= hi:
        raise ConfigError(f"reps must be (low, high) with 1 <= low <= high, got {reps}")
    unknown = [n for n in names if n not in EXERCISES]
    if unknown or not names:
        raise ConfigError(f"unknown exercises {unknown}: expected names from {sorted(EXERCISES)}")
    if len(set(names)) != len(names):
        raise ConfigError(
            f"exercises named twice: {sorted(n for n in set(names) if names.count(n) > 1)}"
        )


def synthesize_session_full(
    seed: int,
    *,
    performer: Performer | None = None,
    fps: float = 120.0,
    reps: tuple[int, int] = (2, 4),
    distractors: bool = True,
    noise: NoiseOptions | None = None,
    exercises: Sequence[str] | None = None,
    rests: bool = True,
) -> SynthSession:
    """Like :func:`synthesize_session`, also returning the timeline and the performer."""
    names = list(EXERCISES) if exercises is None else list(exercises)
    _check(fps, reps, names)
    if seed < 0:
        raise ConfigError(f"seed must be >= 0, got {seed}")
    noise = NoiseOptions() if noise is None else noise
    perf_ss, plan_ss, sway_ss, noise_ss = np.random.SeedSequence(seed).spawn(4)
    if performer is None:
        performer = sample_performer(np.random.default_rng(perf_ss))
    tl, labels = _plan(np.random.default_rng(plan_ss), performer, names, reps, distractors,
                       rests)  # fmt: skip
    n = int(np.ceil(tl.t * fps)) + 1
    times = np.arange(n) / fps
    sway_q, pendulum = _sway(np.random.default_rng(sway_ss), times, performer.sway)
    pos = _place(forward_kinematics(tl.render(times) + sway_q, performer, pendulum), performer)
    pos, times = apply_noise(pos, times, fps, noise, np.random.default_rng(noise_ss))
    rec = Recording(pos, times, MARKERS, fps, name=f"synth-{seed}")
    return SynthSession(rec, labels, tl.spans, performer, seed)


def synthesize_session(
    seed: int,
    *,
    performer: Performer | None = None,
    fps: float = 120.0,
    reps: tuple[int, int] = (2, 4),
    distractors: bool = True,
    noise: NoiseOptions | None = None,
    exercises: Sequence[str] | None = None,
    rests: bool = True,
) -> tuple[Recording, list[Label]]:
    """One performer's session from ``seed``: a recording and its labels (seconds).

    Every exercise (or those named in ``exercises``) is done in a bout of ``reps`` (inclusive
    range) repetitions, bouts in random order with rests, transitions and, if
    ``distractors``, unlabelled non-exercise movements between them. Each repetition is one
    label, from the start of its movement to its end. ``noise`` defaults to
    :class:`NoiseOptions` (``NoiseOptions.off()`` for clean data); ``performer`` defaults
    to one sampled from the seed. ``rests=False``: between the take's first rest and its
    last, no rest between bouts and movements and no pause between repetitions (an
    exercise's own holds stay; the same performance otherwise).
    """
    s = synthesize_session_full(
        seed,
        performer=performer,
        fps=fps,
        reps=reps,
        distractors=distractors,
        noise=noise,
        exercises=exercises,
        rests=rests,
    )
    return s.recording, s.labels


def render_exercise(
    name: str, performer: Performer | None = None, *, fps: float = 120.0, reps: int = 1
) -> Take:
    """``reps`` clean repetitions of exercise (or distractor) ``name`` at the performer's tempo
    and amplitude, from its start pose, with no jitter, sway or sensor effects."""
    ex = EXERCISES.get(name) or DISTRACTORS.get(name)
    if ex is None:
        raise ConfigError(
            f"unknown exercise {name!r}: expected one of {sorted(EXERCISES) + sorted(DISTRACTORS)}"
        )
    p = Performer() if performer is None else performer
    tl = Timeline(p)
    if tl.to_pose(ex.start_pose(), 0.8 / p.tempo, p.amplitude):
        tl.spans.append(Span("transition", "transition", 0.0, tl.t))
    tl.hold(0.5)
    for _ in range(reps):
        _perform(tl, ex, "rep", p.tempo, p.amplitude)
    tl.hold(0.5)
    times = np.arange(int(np.ceil(tl.t * fps)) + 1) / fps
    return Take(_place(forward_kinematics(tl.render(times), p), p), times, tl.spans)


def write_sessions(
    out_dir: Path,
    n_sessions: int,
    seed: int,
    *,
    fmt: str = "csv",
    fps: float = 120.0,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Write ``n_sessions`` sessions as ``session_000.<fmt>`` with ``session_000.labels.csv``.

    Session ``i`` uses :func:`session_seed` ``(seed, i)``; the same ``seed`` gives the same
    files. Returns the recording paths. ``progress(done, total)`` is called after each one.
    """
    from streamrec.formats import write_labels, write_recording

    if fmt not in ("csv", "npz"):
        raise ConfigError(f"fmt must be 'csv' or 'npz', got {fmt!r}")
    if n_sessions < 0:
        raise ConfigError(f"n_sessions must be >= 0, got {n_sessions}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n_sessions):
        rec, labels = synthesize_session(session_seed(seed, i), fps=fps)
        path = out / f"session_{i:03d}.{fmt}"
        write_recording(path, rec)
        write_labels(out / f"session_{i:03d}.labels.csv", labels)
        paths.append(path)
        if progress is not None:
            progress(i + 1, n_sessions)
    return paths
