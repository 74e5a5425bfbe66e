"""The online segmenter: kernel against the offline reference, streaming against batch."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from naive_segment import naive_breakpoints, naive_segments

from streamrec import InputError, Recording
from streamrec.errors import ConfigError
from streamrec.kernels import breakpoints as kb
from streamrec.stages.segmenter import Segmenter, SegmenterOptions, fill_gaps, segment_recording
from streamrec.testing import random_motion

OPTION_SETS = {
    "default": SegmenterOptions(),
    "sensitive": SegmenterOptions(v_min=0.03, var_min=1e-6, min_gap_s=0.03, rest_s=0.1),
    "coarse": SegmenterOptions(smooth_s=0.06, v_min=0.2, var_min=1e-4, max_segment_s=1.0),
    "no_smoothing": SegmenterOptions(smooth_s=0.0, max_gap_s=0.0),
}


def kernel_breakpoints(rec: Recording, opts: SegmenterOptions) -> list[list[tuple[int, int]]]:
    seg = Segmenter(rec.markers, rec.fps, opts, keep_breakpoints=True)
    seg.update_block(rec.positions, rec.times)
    seg.flush()
    return [[(b.frame, b.kind) for b in seg.breakpoints if b.part == m] for m in rec.markers]


def seg_key(s):
    return (s.part, s.start_frame, s.end_frame, s.decided_frame, s.rest, s.start, s.end)


@pytest.mark.parametrize("opts_name", sorted(OPTION_SETS))
@pytest.mark.parametrize("seed", range(8))
def test_kernel_equals_offline_reference(seed: int, opts_name: str) -> None:
    opts = OPTION_SETS[opts_name]
    rec = random_motion(seed, n_frames=1500, n_parts=3, jitter_times=seed % 2 == 1)
    got = kernel_breakpoints(rec, opts)
    want = naive_breakpoints(rec.positions, rec.times, opts, rec.fps)
    assert got == want
    assert sum(len(p) for p in got) > 10  # the case is not trivial


def test_reference_cases_cover_every_kind_of_breakpoint() -> None:
    kinds = 0
    for seed in range(8):
        for part in kernel_breakpoints(random_motion(seed, 1500), OPTION_SETS["default"]):
            for _, kind in part:
                kinds |= kind
    assert kinds == kb.SOFT | kb.HARD


def test_segments_match_offline_reference() -> None:
    rec = random_motion(11, n_frames=2000, n_parts=4)
    opts = SegmenterOptions()
    segs = segment_recording(rec, opts)
    got = sorted((rec.markers.index(s.part), s.start_frame, s.end_frame) for s in segs)
    assert got == naive_segments(rec.positions, rec.times, opts, rec.fps)


def test_known_signal_breaks_at_rest_edges_and_reversals() -> None:
    fps = 120.0
    t = np.arange(0, 6, 1 / fps)
    x = np.where((t > 1) & (t < 4), 0.3 * np.sin(2 * np.pi * 0.5 * (t - 1)), 0.0)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 0] = x
    segs = segment_recording(Recording(pos, t, ("hand",), fps))
    bounds = [segs[0].start_frame] + [s.end_frame for s in segs]
    # rest until 1 s, extremes at 1.5, 2.5 and 3.5 s, rest from 4 s
    expected = [0, 120, 180, 300, 420, 480, t.size - 1]
    assert len(bounds) == len(expected)
    assert np.all(np.abs(np.array(bounds) - expected) <= 6), bounds
    assert [s.rest for s in segs] == [True, False, False, False, False, True]


def test_vibration_alone_gives_no_soft_breakpoints() -> None:
    fps = 120.0
    t = np.arange(0, 4, 1 / fps)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 0] = 0.004 * np.sin(2 * np.pi * 6 * t)  # tremor: fast enough to move, tiny
    light = SegmenterOptions(smooth_s=0.025)  # light smoothing: the tremor still moves
    seg = Segmenter(("hand",), fps, light, keep_breakpoints=True)
    seg.update_block(pos, t)
    seg.flush()
    assert not [b for b in seg.breakpoints if b.kind & kb.SOFT]
    loose = Segmenter(
        ("hand",), fps, SegmenterOptions(smooth_s=0.025, var_min=0.0), keep_breakpoints=True
    )
    loose.update_block(pos, t)
    loose.flush()
    assert [b for b in loose.breakpoints if b.kind & kb.SOFT]  # the filter did the work


@pytest.mark.parametrize("seed", range(4))
def test_frame_by_frame_equals_one_call(seed: int) -> None:
    rec = random_motion(seed, n_frames=2500, n_parts=3, jitter_times=True)
    batch = segment_recording(rec)
    seg = Segmenter(rec.markers, rec.fps)
    stream = []
    for i in range(rec.n_frames):
        stream.extend(seg.update(rec.positions[i], rec.times[i]))
    stream.extend(seg.flush())
    assert [seg_key(s) for s in stream] == [seg_key(s) for s in batch]
    for a, b in zip(stream, batch, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)


def test_random_chunks_equal_one_call() -> None:
    rec = random_motion(5, n_frames=3000, n_parts=5)
    batch = segment_recording(rec)
    rng = np.random.default_rng(0)
    seg = Segmenter(rec.markers, rec.fps)
    out, i = [], 0
    while i < rec.n_frames:
        n = int(rng.integers(1, 400))
        out.extend(seg.update_block(rec.positions[i : i + n], rec.times[i : i + n]))
        i += n
    out.extend(seg.flush())
    assert [seg_key(s) for s in out] == [seg_key(s) for s in batch]


def test_segments_hold_filled_positions_and_respect_bounds() -> None:
    rec = random_motion(2, n_frames=3000, n_parts=3)
    segs = segment_recording(rec)
    assert segs
    limit = SegmenterOptions().frames(rec.fps)["max_segment"]
    for s in segs:
        assert s.positions.shape == (s.n_frames, 3)
        assert np.all(np.isfinite(s.positions))
        assert s.n_frames - 1 <= limit
        assert s.decided_frame >= s.end_frame
        col = rec.marker_index(s.part)
        raw = rec.positions[s.start_frame : s.end_frame + 1, col]
        ok = np.all(np.isfinite(raw), axis=1)
        np.testing.assert_array_equal(s.positions[ok], raw[ok])


def test_long_gap_ends_segment_and_no_segment_spans_it() -> None:
    rec = random_motion(7, n_frames=2000, n_parts=1, gaps=False)
    pos = np.array(rec.positions)
    pos[800:900] = np.nan  # 0.83 s: longer than max_gap_s
    segs = segment_recording(Recording(pos, rec.times, rec.markers, rec.fps))
    assert any(s.end_frame == 799 for s in segs)
    assert any(s.start_frame == 900 for s in segs)
    assert not any(s.start_frame < 850 < s.end_frame for s in segs)


def test_short_gap_is_interpolated() -> None:
    fps = 120.0
    t = np.arange(0, 3, 1 / fps)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 1] = 0.5 * t  # steady motion along y
    pos[100:105] = np.nan
    segs = segment_recording(Recording(pos, t, ("m",), fps))
    whole = np.concatenate([s.positions for s in segs if s.start_frame <= 100 <= s.end_frame])
    assert np.all(np.isfinite(whole))
    seg = next(s for s in segs if s.start_frame <= 100 <= s.end_frame)
    np.testing.assert_allclose(seg.positions[100 - seg.start_frame, 1], 0.5 * t[100])


def test_frame_time_jump_ends_a_run() -> None:
    fps = 30.0
    t = np.arange(0, 4, 1 / fps)
    t[60:] += 1.0  # the tracker lost one second
    pos = np.zeros((t.size, 1, 3))
    seg = Segmenter(("m",), fps, keep_breakpoints=True)
    seg.update_block(pos, t)
    seg.flush()
    ends = [b.frame for b in seg.breakpoints if b.kind & kb.RUN_END]
    starts = [b.frame for b in seg.breakpoints if b.kind & kb.RUN_START]
    assert ends == [59, t.size - 1] and starts == [0, 60]


def test_latency_is_at_least_the_structural_minimum() -> None:
    rec = random_motion(3, n_frames=3000, n_parts=3, gaps=False)
    opts = SegmenterOptions()
    seg = Segmenter(rec.markers, rec.fps, opts, keep_breakpoints=True)
    for i in range(rec.n_frames):
        seg.update(rec.positions[i], rec.times[i])
    lat = [b.decided_frame - b.frame for b in seg.breakpoints]
    assert lat and min(lat) >= opts.min_latency_frames(rec.fps)


def test_all_missing_marker_gives_nothing() -> None:
    rec = random_motion(1, n_frames=500, n_parts=2, gaps=False)
    pos = np.array(rec.positions)
    pos[:, 1] = np.nan
    segs = segment_recording(Recording(pos, rec.times, rec.markers, rec.fps))
    assert segs and {s.part for s in segs} == {"m0"}


def test_parts_subset_and_order() -> None:
    rec = random_motion(4, n_frames=1200, n_parts=4)
    sub = segment_recording(rec, parts=["m2", "m0"])
    full = segment_recording(rec)
    assert {s.part for s in sub} == {"m0", "m2"}
    assert [seg_key(s) for s in sub if s.part == "m2"] == [
        seg_key(s) for s in full if s.part == "m2"
    ]


def test_memory_stays_bounded_on_a_long_stream() -> None:
    rec = random_motion(9, n_frames=20000, n_parts=2)
    seg = Segmenter(rec.markers, rec.fps)
    for i in range(0, rec.n_frames, 250):
        seg.update_block(rec.positions[i : i + 250], rec.times[i : i + 250])
    # history is trimmed to what segments still need (at most max_segment plus latency)
    assert seg._hist_t.size <= 2048


# --- the stage contract ------------------------------------------------------------


def run_all(seg: Segmenter, rec: Recording, start: int = 0) -> list:
    out = []
    for i in range(start, rec.n_frames):
        out.extend(seg.update(rec.positions[i], rec.times[i]))
    return out + seg.flush()


def test_reset_behaves_like_new() -> None:
    rec = random_motion(6, n_frames=1500)
    seg = Segmenter(rec.markers, rec.fps)
    first = run_all(seg, rec)
    seg.reset()
    again = run_all(seg, rec)
    assert [seg_key(s) for s in first] == [seg_key(s) for s in again]


def test_second_flush_returns_nothing_and_feeding_after_flush_fails() -> None:
    rec = random_motion(6, n_frames=600)
    seg = Segmenter(rec.markers, rec.fps)
    seg.update_block(rec.positions, rec.times)
    seg.flush()
    assert seg.flush() == []
    with pytest.raises(InputError, match="flushed"):
        seg.update(rec.positions[0], 100.0)


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda s: pickle.loads(pickle.dumps(s))])
def test_copy_mid_stream_continues_identically(clone) -> None:
    rec = random_motion(8, n_frames=1500)
    seg = Segmenter(rec.markers, rec.fps)
    head = []
    for i in range(700):
        head.extend(seg.update(rec.positions[i], rec.times[i]))
    twin = clone(seg)
    assert [seg_key(s) for s in run_all(seg, rec, 700)] == [
        seg_key(s) for s in run_all(twin, rec, 700)
    ]


# --- bad input ---------------------------------------------------------------------


def test_bad_frames_get_clear_errors() -> None:
    seg = Segmenter(("a", "b"), 120.0)
    with pytest.raises(InputError, match=r"shape \(3, 3\), expected \(2, 3\)"):
        seg.update(np.zeros((3, 3)), 0.0)
    seg.update(np.zeros((2, 3)), 1.0)
    with pytest.raises(InputError, match="must increase"):
        seg.update(np.zeros((2, 3)), 1.0)
    with pytest.raises(InputError, match="finite"):
        seg.update(np.zeros((2, 3)), float("nan"))
    with pytest.raises(InputError, match="infinity"):
        seg.update(np.full((2, 3), np.inf), 2.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"v_min": 0.0}, "v_min must be > 0"),
        ({"var_min": -1.0}, "var_min must be a finite number >= 0"),
        ({"smooth_s": float("nan")}, "smooth_s"),
        ({"rest_s": 2.0, "max_segment_s": 1.0}, "max_segment_s"),
    ],
)
def test_bad_options_get_clear_errors(kwargs, match) -> None:
    with pytest.raises(ConfigError, match=match):
        SegmenterOptions(**kwargs)


def test_bad_parts_and_rate() -> None:
    with pytest.raises(ConfigError, match=r"\['x'\] are not among the markers"):
        Segmenter(("a",), 120.0, parts=["x"])
    with pytest.raises(ConfigError, match="frame rate"):
        Segmenter(("a",), 0.0)


def test_fill_gaps_interpolates_in_time() -> None:
    t = np.array([0.0, 1.0, 3.0, 4.0])
    x = np.array([[0, 0, 0], [np.nan] * 3, [np.nan] * 3, [4, 8, 0]], dtype=float)
    np.testing.assert_allclose(fill_gaps(x, t)[1:3, :2], [[1, 2], [3, 6]])


# --- real recordings -----------------------------------------------------------------


def real_recordings(shared_data):
    from streamrec.formats.datasets import read_gesture_phase, read_msrc12

    gp = sorted((shared_data / "gesture_phase_segmentation_uci").glob("*_raw.csv"))[:2]
    ms = sorted((shared_data / "msrc12_subset").glob("*.csv"))[:2]
    assert len(gp) == 2 and len(ms) == 2, f"real recordings missing under {shared_data}"
    return [read_gesture_phase(p)[0] for p in gp] + [read_msrc12(p) for p in ms]


def test_real_recordings_stream_equals_batch(shared_data) -> None:
    for rec in real_recordings(shared_data):
        batch = segment_recording(rec)
        assert batch, rec.name
        seg = Segmenter(rec.markers, rec.fps)
        assert [seg_key(s) for s in run_all(seg, rec)] == [seg_key(s) for s in batch]


def test_real_recordings_kernel_equals_reference(shared_data) -> None:
    for rec in real_recordings(shared_data):
        sub = rec.select(rec.markers[:4]).frames(0, 900)
        opts = SegmenterOptions()
        assert kernel_breakpoints(sub, opts) == naive_breakpoints(
            sub.positions, sub.times, opts, sub.fps
        ), rec.name


@pytest.mark.parametrize("start", [0, 22, 200, 313])
def test_gap_of_exactly_max_gap_s_is_filled_wherever_it_falls(start: int) -> None:
    fps = 120.0
    t = np.arange(600) / fps
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 0] = 0.2 * np.sin(2 * np.pi * 0.8 * t)
    pos[start + 1 : start + 24, 0] = np.nan  # 23 missing frames: the span is exactly 0.2 s
    seg = Segmenter(("m",), fps, keep_breakpoints=True)
    seg.update_block(pos, t)
    seg.flush()
    assert [b.frame for b in seg.breakpoints if b.kind & kb.RUN_END] == [t.size - 1]
