"""The pose grid by the source's frame rate (streamrec.model_options.rate_grid)."""

from __future__ import annotations

import pytest

from streamrec.errors import ConfigError
from streamrec.model_options import FINE_GRID, POSE_DEFAULTS, check_pose_options, rate_grid
from streamrec.synth import synthesize_session
from streamrec.training.trainer import TrainOptions, train


@pytest.mark.parametrize(
    "fps, given, step",
    [(15.0, {}, 0.1), (30.0, {}, 0.1), (60.0, {}, FINE_GRID["step_s"]),
     (120.0, {}, FINE_GRID["step_s"]), (120.0, {"step_s": 0.2}, 0.2),
     (120.0, {"fine_rate_hz": 121.0}, 0.1), (15.0, {"fine_rate_hz": 0.0}, FINE_GRID["step_s"])],
)  # fmt: skip
def test_fine_steps_only_for_fast_sources_and_never_over_a_given_step(fps, given, step) -> None:
    pose, line = rate_grid({**POSE_DEFAULTS, **given}, fps)
    assert pose["step_s"] == step and f"pose grid: {step:g} s steps" in line
    fine = step == FINE_GRID["step_s"]
    gap = FINE_GRID["anchor_gap_s"] if fine else POSE_DEFAULTS["anchor_gap_s"]
    assert pose["anchor_gap_s"] == gap and f"activities end after {gap:g} s still" in line
    assert {k: v for k, v in pose.items() if k not in FINE_GRID} == {
        k: v for k, v in {**POSE_DEFAULTS, **given}.items() if k not in FINE_GRID
    }


def test_a_grid_option_given_is_kept_on_the_fine_grid() -> None:
    pose, _ = rate_grid({**POSE_DEFAULTS, "anchor_gap_s": 0.4}, 120.0)
    assert pose["anchor_gap_s"] == 0.4 and pose["step_s"] == FINE_GRID["step_s"]


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "60"])
def test_a_bad_fine_rate_is_refused_by_name(bad) -> None:
    with pytest.raises(ConfigError, match="fine_rate_hz"):
        check_pose_options({**POSE_DEFAULTS, "fine_rate_hz": bad})


@pytest.mark.parametrize("fps, step", [(120.0, 0.05), (30.0, 0.1)])
def test_the_model_keeps_the_grid_it_was_trained_on(fps, step) -> None:
    takes = [synthesize_session(0, fps=fps, exercises=["squat", "arm_circle"], reps=(2, 2))]
    model = train(takes, TrainOptions(methods=("pose",)))
    assert model.pose.options.step_s == step
    assert model.training["pose_grid"].startswith(f"pose grid: {step:g} s steps")


# -- the pose step's kernel against numpy ----------------------------------------------


class NumpyPoseSteps:
    """The pose steps as numpy computes them (the plain reference of
    :func:`streamrec.kernels.pose.close_step`): per part the mean of its valid positions
    in the step's frames (none: its last pose), less the parts' mean where ``center``,
    then the velocities against the oldest of the last ``velocity_steps`` poses."""

    def __init__(self, n_parts: int, options) -> None:
        from collections import deque

        import numpy as np

        self.o = options
        self.last = np.zeros((n_parts, 3))
        self.history: deque = deque(maxlen=options.velocity_steps)

    def step(self, frames):
        import numpy as np

        o = self.o
        if len(frames):
            nan = np.isnan(frames)
            if not nan.any():
                self.last[:] = frames[0] if len(frames) == 1 else frames.sum(axis=0) / len(frames)
            else:
                valid = ~nan.any(axis=2)
                count = valid.sum(axis=0)
                have = count > 0
                total = np.where(valid[..., None], frames, 0.0).sum(axis=0)
                self.last[have] = total[have] / count[have, None]
        pose = self.last - self.last.mean(axis=0) if o.center else self.last.copy()
        if self.history:
            vel = (pose - self.history[0]) / (len(self.history) * o.step_s)
        else:
            vel = np.zeros_like(pose)
        self.history.append(pose)
        if o.velocity_scale > 0:
            speed = np.sqrt((vel * vel).sum(axis=1, keepdims=True))
            vel = vel / (speed + o.velocity_scale)
        return np.concatenate([pose.ravel(), (o.velocity_weight * vel).ravel()])


@pytest.mark.parametrize("center", [False, True])
@pytest.mark.parametrize("scale", [0.0, 0.3])
@pytest.mark.parametrize("velocity_steps", [1, 2, 3])
def test_the_pose_step_kernel_equals_numpy(center, scale, velocity_steps) -> None:
    """Bit for bit, over steps of 0-7 frames with missing positions (a part missing in
    every frame of a step keeps its last pose)."""
    import numpy as np

    from streamrec.kernels.pose import close_step
    from streamrec.stages.pose import PoseOptions

    rng = np.random.default_rng(velocity_steps + 10 * center + int(100 * scale))
    o = PoseOptions(step_s=0.05, velocity_weight=0.5, velocity_steps=velocity_steps,
                    velocity_scale=scale, center=center)  # fmt: skip
    parts = 5
    ref = NumpyPoseSteps(parts, o)
    last = np.zeros((parts, 3))
    history = np.zeros((velocity_steps, parts, 3))
    ring = np.zeros(2, dtype=np.int64)
    for _ in range(60):
        frames = rng.normal(size=(int(rng.integers(0, 8)), parts, 3))
        frames[rng.random(frames.shape[:2]) < 0.2] = np.nan
        frames[rng.random(frames.shape) < 0.03] = np.nan  # (one coordinate: the part's lost)
        out = np.empty(6 * parts)
        close_step(np.ascontiguousarray(frames), len(frames), last, history, ring, center,
                   o.step_s, o.velocity_weight, o.velocity_scale, out)  # fmt: skip
        want = ref.step(frames)
        assert np.array_equal(out, want), out - want
