"""Resampling and extent kernels against plain numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from streamrec.kernels.segment_ops import any_beyond, any_infinite, max_extent, resample_into
from streamrec.stages.symbolizer import resample


def numpy_resample(positions: np.ndarray, points: int) -> np.ndarray:
    """Linear interpolation at ``numpy.linspace(0, n - 1, points)`` (the reference)."""
    n = positions.shape[0]
    x = np.linspace(0.0, n - 1.0, points)
    return np.stack([np.interp(x, np.arange(n), positions[:, c]) for c in range(3)], axis=1)


@pytest.mark.parametrize("n", [2, 3, 7, 16, 17, 70, 301])
@pytest.mark.parametrize("points", [2, 5, 16, 40])
def test_resample_matches_numpy_interpolation(n: int, points: int) -> None:
    rng = np.random.default_rng(n * 100 + points)
    positions = rng.normal(size=(n, 3))
    out = np.empty((points, 3))
    resample_into(positions, out)
    np.testing.assert_allclose(out, numpy_resample(positions, points), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out[0], positions[0])
    np.testing.assert_array_equal(out[-1], positions[-1])


def test_resample_of_one_frame_repeats_it_and_zero_points_keeps_every_frame() -> None:
    one = np.array([[1.0, 2.0, 3.0]])
    assert resample(one, 4).tolist() == [[1.0, 2.0, 3.0]] * 4
    positions = np.arange(12.0).reshape(4, 3)
    assert resample(positions, 0) is positions
    assert resample(positions, 4) is positions


def test_max_extent_is_the_largest_axis_range() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2, 9, 50):
        positions = rng.normal(size=(n, 3)) * np.array([1.0, 3.0, 0.5])
        expected = float((positions.max(axis=0) - positions.min(axis=0)).max())
        assert max_extent(positions) == expected


def test_any_infinite_finds_either_infinity_and_ignores_nan() -> None:
    values = np.zeros(30)
    assert not any_infinite(values)
    values[7] = np.nan
    assert not any_infinite(values)
    for bad in (np.inf, -np.inf):
        values[21] = bad
        assert any_infinite(values) == bool(np.isinf(values).any())
    assert not any_infinite(np.zeros(0))


def test_any_beyond_finds_large_or_infinite_values_and_ignores_nan() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        values = rng.normal(0, 600, int(rng.integers(0, 40)))
        values[rng.random(values.size) < 0.2] = np.nan
        if values.size and rng.random() < 0.3:
            values[int(rng.integers(values.size))] = rng.choice([np.inf, -np.inf])
        want = bool((np.abs(values) > 1000.0).any())  # (NaN compares False)
        assert any_beyond(values, 1000.0) == want
    assert not any_beyond(np.array([np.nan, 1000.0, -1000.0]), 1000.0)
