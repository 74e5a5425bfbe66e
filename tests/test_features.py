"""Body-frame features: kernel against the numpy reference, and the invariances they buy."""

from __future__ import annotations

import numpy as np
import pytest
from naive_bodyframe import naive_body_frame

from streamrec.errors import ConfigError
from streamrec.stages.body_frame import BodyFrame, BodyFrameOptions
from streamrec.synth import MARKERS, Performer, synthesize_session
from streamrec.synth.noise import NoiseOptions

PARTS = ("l_wrist", "r_knee", "head")
SYNTH = BodyFrameOptions.detect(MARKERS)


def rotate_z(pos: np.ndarray, deg: float) -> np.ndarray:
    a = np.radians(deg)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return pos @ r.T


@pytest.mark.parametrize(
    "opts",
    [
        SYNTH,
        BodyFrameOptions(),
        BodyFrameOptions(root="pelvis"),
        BodyFrameOptions(root="pelvis", left="l_hip", right="r_hip", heading_tau_s=0.0),
        BodyFrameOptions(size=("pelvis", "neck"), up="y"),
    ],
)
def test_kernel_equals_reference(opts: BodyFrameOptions) -> None:
    rec, _ = synthesize_session(3)
    rec = rec.frames(0, 600)
    got = BodyFrame(rec.markers, PARTS, rec.fps, opts).update_block(rec.positions, rec.times)
    want = naive_body_frame(rec.positions, rec.times, rec.markers, PARTS, opts, rec.fps)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert np.array_equal(np.isnan(got), np.isnan(want))


def test_blocks_equal_one_call() -> None:
    rec, _ = synthesize_session(4)
    rec = rec.frames(0, 900)
    whole = BodyFrame(rec.markers, PARTS, rec.fps, SYNTH).update_block(rec.positions, rec.times)
    bf = BodyFrame(rec.markers, PARTS, rec.fps, SYNTH)
    parts = [
        bf.update_block(rec.positions[i : i + 7], rec.times[i : i + 7]) for i in range(0, 900, 7)
    ]
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_heading_position_and_size_do_not_change_body_coordinates() -> None:
    clean = NoiseOptions.off()
    rec, _ = synthesize_session(5, performer=Performer(), noise=clean, exercises=["squat"])
    moved = rotate_z(rec.positions, 35.0) * 1.2 + np.array([1.0, -2.0, 0.0])
    a = BodyFrame(rec.markers, PARTS, rec.fps, SYNTH).update_block(rec.positions, rec.times)
    b = BodyFrame(rec.markers, PARTS, rec.fps, SYNTH).update_block(moved, rec.times)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_missing_root_gives_nan_for_that_frame_only() -> None:
    rec, _ = synthesize_session(6, noise=NoiseOptions.off())
    pos = np.array(rec.positions[:200])
    pos[50, rec.marker_index("pelvis")] = np.nan
    out = BodyFrame(rec.markers, PARTS, rec.fps, SYNTH).update_block(pos, rec.times[:200])
    assert np.isnan(out[50]).all() and np.isfinite(out[49]).all() and np.isfinite(out[51]).all()


def test_detect_and_errors() -> None:
    assert BodyFrameOptions.detect(MARKERS).root == "pelvis"
    assert BodyFrameOptions.detect(["a", "b"]) == BodyFrameOptions()
    with pytest.raises(ConfigError, match="up axis"):
        BodyFrameOptions(up="w")
    with pytest.raises(ConfigError, match="both left and right"):
        BodyFrameOptions(left="a")
    with pytest.raises(ConfigError, match="'nose' is not among the markers"):
        BodyFrame(("a",), ("a",), 30.0, BodyFrameOptions(root="nose"))
