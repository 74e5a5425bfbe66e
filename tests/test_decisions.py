"""The pose spotter's unexplained cost, chosen by spotting the training takes
(:mod:`streamrec.training.decisions`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from streamrec.errors import ConfigError
from streamrec.evaluation.matching import event_scores
from streamrec.evaluation.runs import run_recognizer
from streamrec.events import Detection
from streamrec.model import PoseModel
from streamrec.model_options import POSE_DEFAULTS, PoseMethodOptions, check_pose_options
from streamrec.spotting.body.spotter import BodyReference
from streamrec.synth import synthesize_session
from streamrec.training.decisions import (
    FACTORS,
    UnexplainedFit,
    _held_out,
    choose_factor,
    spotted_takes,
)
from streamrec.training.trainer import TrainOptions, train

EXERCISES = ["left_punch", "right_punch", "one_two_punch", "squat"]


@pytest.fixture(scope="module")
def takes():
    return [synthesize_session(s, exercises=EXERCISES, reps=(3, 3)) for s in range(3)]


@pytest.fixture(scope="module")
def model(takes):
    """A model of the spotter (``decoder=spotter``), whose unexplained cost is fitted."""
    return train(takes, TrainOptions(methods=("pose",), pose=PoseMethodOptions(decoder="spotter")))


def _ref(label: str) -> BodyReference:
    return BodyReference(label, np.zeros((3, 2)), 0.1)


def test_a_take_is_spotted_with_the_other_takes_references() -> None:
    refs = [_ref("a"), _ref("b"), _ref("a"), _ref("c")]
    take_of = [0, 0, 1, 0]
    # take 0: its own "a" held out (take 1 has one), its "b" and "c" kept (nobody else's)
    assert _held_out(refs, take_of, 0) == [1, 2, 3]
    assert _held_out(refs, take_of, 1) == [0, 1, 3]


def test_the_best_factor_wins_and_ties_go_to_the_given_one() -> None:
    assert choose_factor({0.7: 0.90, 1.0: 0.95, 2.5: 0.93}, 2.5) == 1.0
    assert choose_factor({0.7: 0.95, 1.0: 0.95, 1.5: 0.95, 2.5: 0.95}, 2.5) == 2.5
    assert choose_factor({0.7: 0.95, 1.0: 0.95, 2.5: 0.90}, 2.5) == 1.0
    assert choose_factor({}, 2.5) == 2.5


def test_training_keeps_the_factor_of_its_best_spotting(model) -> None:
    f1 = {float(f): v for f, v in model.training["pose_unexplained_f1"].items()}
    assert set(f1) == {*FACTORS, model.pose.options.unexplained_factor}
    chosen = choose_factor(f1, model.pose.options.unexplained_factor)
    assert f"costs {chosen:g} x" in model.training["pose_unexplained"]
    median = float(np.median([r.threshold for r in model.pose.references]))
    assert model.pose.options.unexplained == pytest.approx(chosen * median)


def test_without_the_fit_or_with_one_take_the_given_factor_stays(takes) -> None:
    for t, pose in ((takes, {"fit_unexplained": False}), (takes[:1], {})):
        options = PoseMethodOptions(**pose, unexplained_factor=2.0, decoder="spotter")
        m = train(t, TrainOptions(methods=("pose",), pose=options))
        assert "pose_unexplained" not in m.training
        median = float(np.median([r.threshold for r in m.pose.references]))
        assert m.pose.options.unexplained == pytest.approx(2.0 * median)


def test_the_fit_scores_what_the_recognizer_finds(takes, model) -> None:
    """The fit's own spotting (pose steps straight into the spotter) gives the event F1
    that the recognizer, fed each take's frames, gives with the other takes' references."""
    factor = 1.0
    expected = model.training["pose_unexplained_f1"]["1"]
    median = float(np.median([r.threshold for r in model.pose.references]))
    matched = detected = labelled = 0
    for rec, labels in takes:
        mine = [r.source.startswith(f"{rec.name}@") for r in model.pose.references]
        held = [r for r, m in zip(model.pose.references, mine, strict=True) if not m]
        # every motion is in every take: the take's own references are all held out
        assert {r.label for r in held} == set(EXERCISES)
        options = dataclasses.replace(model.pose.options, unexplained=factor * median)
        m = dataclasses.replace(model, pose=PoseModel(options, held, model.pose.projection))
        dets = [e for e in run_recognizer(m, rec, method="pose", symbols=False)
                if isinstance(e, Detection) and e.part == "body"]  # fmt: skip
        sc = event_scores(dets, labels, 0.5)
        matched += sc["n_matched"]
        detected += sc["n_detections"]
        labelled += sc["n_labels"]
    assert 2 * matched / (detected + labelled) == pytest.approx(expected, abs=5e-4)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "2"])
def test_a_cost_factor_of_zero_or_less_is_refused_before_training(bad) -> None:
    with pytest.raises(ConfigError, match="unexplained_factor must be a number > 0"):
        check_pose_options({**POSE_DEFAULTS, "unexplained_factor": bad})


def test_the_fit_option_must_be_a_switch() -> None:
    with pytest.raises(ConfigError, match="fit_unexplained must be true or false"):
        check_pose_options({**POSE_DEFAULTS, "fit_unexplained": "yes"})


def test_long_training_data_is_spotted_in_part_spread_evenly() -> None:
    assert spotted_takes([10, 10, 10], 30) == [0, 1, 2]
    assert spotted_takes([10] * 10, 50) == [0, 2, 4, 6, 8]
    assert spotted_takes([10] * 10, 40) == [0, 3, 6, 9]
    assert spotted_takes([1000, 1000, 1000], 10) == [0, 2]  # at least two takes


def test_the_summary_says_when_only_some_takes_were_spotted() -> None:
    f1 = {0.7: 0.9, 2.5: 0.95}
    assert "spotting each training take" in UnexplainedFit(2.5, f1, (3, 3)).summary()
    line = UnexplainedFit(2.5, f1, (4, 10)).summary()
    assert "spotting 4 of the 10 training takes" in line and "0.7: 0.900, 2.5: 0.950" in line
