"""The pose method's learned distance (streamrec.training.metric) and its DTW alignment."""

from __future__ import annotations

import numpy as np
import pytest
from naive_dtw import warping_path as naive_path

from streamrec import ConfigError
from streamrec.kernels.alignment import warping_path
from streamrec.model_options import PoseMethodOptions
from streamrec.recording import Label
from streamrec.training.metric import _pairs, motion_metric


@pytest.mark.parametrize("seed", range(12))
def test_warping_path_equals_the_plain_full_matrix(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n, d = (int(x) for x in rng.integers(1, 12, 3))
    a, b = rng.normal(size=(m, d)), rng.normal(size=(n, d))
    path = warping_path(a, b)
    assert [tuple(p) for p in path.tolist()] == naive_path(a, b)
    assert path[0].tolist() == [0, 0] and path[-1].tolist() == [m - 1, n - 1]
    assert np.all(np.diff(path, axis=0) >= 0) and np.all(np.diff(path, axis=0).sum(axis=1) >= 1)


def test_warping_path_follows_a_time_warp() -> None:
    t = np.linspace(0, 1, 20)
    a = np.sin(3 * t)[:, None]
    b = np.sin(3 * t**2)[:, None]  # the same curve, slow then fast
    path = warping_path(a, b)
    assert np.abs(a[path[:, 0]] - b[path[:, 1]]).max() < 0.2


def _takes(
    n_takes: int, reps: int, rng: np.random.Generator
) -> tuple[list[np.ndarray], list[float], list[list[Label]]]:
    """Recordings of 4-D poses: motion ``up`` ramps axis 0 up, ``down`` ramps it down by
    a little (0.3), and every recording (performer) has its own large offset (about 1)
    on axis 1 while it moves. Axes 2-3 are noise."""
    poses, origins, labels = [], [], []
    ramp = np.linspace(0.0, 0.3, 10)
    for _ in range(n_takes):
        style = rng.normal(0.0, 1.0)
        steps, labs = [np.zeros((5, 4))], []
        for _ in range(reps):
            for name, sign in (("up", 1.0), ("down", -1.0)):
                x = np.zeros((10, 4))
                x[:, 0] = sign * ramp
                x[:, 1] = style * np.sin(np.linspace(0, np.pi, 10))
                start = sum(len(s) for s in steps)
                labs.append(Label(name, start * 0.1, (start + 9) * 0.1))
                steps += [x, np.zeros((5, 4))]
        poses.append(np.concatenate(steps) + rng.normal(0, 0.01, (sum(map(len, steps)), 4)))
        origins.append(0.0)
        labels.append(labs)
    return poses, origins, labels


def test_the_metric_weighs_what_tells_motions_apart_over_how_performers_differ() -> None:
    poses, origins, labels = _takes(6, 3, np.random.default_rng(1))
    metric = motion_metric(poses, origins, labels, 0.1, shrink=0.5)
    t = metric.transform
    assert t is not None and t.shape == (4, 4)
    assert metric.across_recordings == 2 and metric.within_pairs > 0
    motion, performer = np.array([1.0, 0, 0, 0]), np.array([0, 1.0, 0, 0])
    # per unit of difference: before, the two axes count alike; after, the motion's
    # axis counts over twice as much as the performer's
    assert np.linalg.norm(motion @ t) > 2 * np.linalg.norm(performer @ t)
    # the training poses keep their total variance
    x = np.concatenate(poses)
    spread = ((x - x.mean(axis=0)) ** 2).sum(axis=1).mean()
    y = x @ t
    assert ((y - y.mean(axis=0)) ** 2).sum(axis=1).mean() == pytest.approx(spread)
    again = motion_metric(poses, origins, labels, 0.1, shrink=0.5)
    assert again.transform is not None and np.array_equal(again.transform, t)  # seeded
    assert "learned from" in metric.summary()


def test_no_metric_from_one_take_or_too_few_pairs() -> None:
    """Two performances in one take are what thresholds are calibrated on: a metric fit
    to them would fit the take, so none is learned (nor from fewer pairs than axes)."""
    poses, origins, labels = _takes(1, 4, np.random.default_rng(2))
    one = motion_metric(poses, origins, labels, 0.1, shrink=0.8)
    assert one.transform is None and one.within_pairs == 0
    assert "not learned (0 pairs of one motion in different recordings" in one.summary()
    poses, origins, labels = _takes(2, 1, np.random.default_rng(3))  # 2 pairs, 4 axes
    assert motion_metric(poses, origins, labels, 0.1, shrink=0.8).transform is None
    still = [np.zeros_like(x) for x in _takes(6, 3, np.random.default_rng(4))[0]]
    none = motion_metric(still, *_takes(6, 3, np.random.default_rng(4))[1:], 0.1, shrink=0.8)
    assert none.transform is None and "do not move" in none.summary()
    with pytest.raises(ConfigError, match="metric_shrink"):
        motion_metric(poses, origins, labels, 0.1, shrink=1.5)


@pytest.mark.parametrize("n", [5, 40, 400])
def test_pairs_are_distinct_ordered_and_kept_by_the_rule(n: int) -> None:
    rng = np.random.default_rng(0)
    got = _pairs(n, 50, rng, lambda i, j: (i + j) % 3 == 0)
    every = [(i, j) for i in range(n) for j in range(i + 1, n) if (i + j) % 3 == 0]
    assert len(got) == min(50, len(every)) and len(set(got)) == len(got)
    assert all(0 <= i < j < n and (i + j) % 3 == 0 for i, j in got)


def test_training_folds_the_metric_into_the_projection_and_can_leave_it_out() -> None:
    from streamrec.synth import synthesize_session
    from streamrec.training.pose import fit_projection, project, recording_poses
    from streamrec.training.trainer import TrainOptions, train

    takes = [synthesize_session(s, exercises=["squat", "left_punch", "march"], reps=(3, 3))
             for s in (0, 1, 2)]  # fmt: skip
    plain = train(takes, TrainOptions(pose=PoseMethodOptions(metric=False)))
    learned = train(takes)
    assert "pose_metric" not in plain.training
    assert "learned from" in learned.training["pose_metric"]
    assert plain.pose.projection is not None and learned.pose.projection is not None
    (m0, b0), (m1, b1) = plain.pose.projection, learned.pose.projection
    assert np.array_equal(m0, m1) and b0.shape == b1.shape and not np.allclose(b0, b1)
    # without the metric the axes are the training poses' principal axes
    from streamrec.model_options import pose_options
    from streamrec.training.trainer import to_points

    grid = pose_options(plain.pose.options)
    recs = [to_points(rec.select(plain.markers), plain.skeleton_map()) for rec, _ in takes]
    xs = [recording_poses(r, plain.pose.parts, plain.body_frame, plain.fps, grid) for r in recs]
    mean, basis = fit_projection(xs, plain.pose.options.variance, plain.pose.options.max_components)
    assert np.allclose(basis, b0) and np.allclose(project(xs[0], mean, basis)[:3],
                                                  project(xs[0], m0, b0)[:3])  # fmt: skip
