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
