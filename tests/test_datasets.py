"""Readers of the public datasets, on their real files and on small broken copies."""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pytest

from streamrec.errors import RecordingError
from streamrec.formats.datasets import (
    GESTURE_PHASE_MARKERS,
    GESTURE_PHASES,
    KINECT_V1_JOINTS,
    MSR_ACTION3D_ACTIONS,
    MSR_ACTION3D_JOINTS,
    MSRC12_JOINTS,
    msr_action3d_info,
    msrc12_start_us,
    read_gesture_phase,
    read_msr_action3d,
    read_msrc12,
    read_msrc12_tags,
    read_msrc12_take,
)

GESTURE_FILES = ["a1", "a2", "a3", "b1", "b3", "c1", "c3"]
MSRC12_FILES = ["P1_1_1_p22", "P1_1_1A_p22", "P1_1_10_p22", "P1_1_11_p22", "P1_1_12_p22"]
MSRC12_FILES += ["P1_1_12A_p22"]
GESTURE_HEADER = "lhx,lhy,lhz,rhx,rhy,rhz,hx,hy,hz,sx,sy,sz,lwx,lwy,lwz,rwx,rwy,rwz,timestamp,phase"


def _match(path: Path, text: str) -> str:
    return f"^{re.escape(str(path))}: .*{text}"


def _gesture_row(stamp: int, phase: str = "Rest", x: float = 1.0) -> str:
    return ",".join([str(x)] * 18 + [str(stamp), phase])


# --- Gesture Phase Segmentation -------------------------------------------------------------


@pytest.mark.parametrize("stem", GESTURE_FILES)
def test_gesture_phase_real_files(shared_data: Path, stem: str) -> None:
    rec, phases = read_gesture_phase(
        shared_data / "gesture_phase_segmentation_uci" / f"{stem}_raw.csv"
    )
    assert rec.markers == GESTURE_PHASE_MARKERS
    assert rec.positions.shape == (rec.n_frames, 6, 3)
    assert phases.shape == (rec.n_frames,)
    assert set(phases) == set(GESTURE_PHASES)  # every phase occurs in every file
    assert rec.times[0] == 0.0
    steps = np.diff(rec.times)
    assert (steps > 0).all()
    # Decoded as MMSSmmm: no 40 s jump at minute boundaries; Kinect frames ~31-33 ms apart.
    assert steps.max() < 0.5
    assert 0.030 <= np.median(steps) <= 0.034
    assert 35 < rec.duration < 70
    assert not np.isnan(rec.positions).any()
    assert rec.fps == 30.0 and rec.name == f"{stem}_raw"


def test_gesture_phase_frame_counts_match_description(shared_data: Path) -> None:
    # data_description.txt lists A1 1747 ... C3 1448 frames: none is dropped.
    counts = {"a1": 1747, "a2": 1264, "a3": 1834, "b1": 1073, "b3": 1423, "c1": 1111}
    counts["c3"] = 1448
    folder = shared_data / "gesture_phase_segmentation_uci"
    for stem, count in counts.items():
        rec, _ = read_gesture_phase(folder / f"{stem}_raw.csv")
        n_rows = len((folder / f"{stem}_raw.csv").read_text(encoding="utf-8-sig").split())
        assert rec.n_frames == n_rows - 1
        assert abs(rec.n_frames - count) <= 1  # b3 has one row more than the description says


def test_gesture_phase_b1_normalised(shared_data: Path) -> None:
    path = shared_data / "gesture_phase_segmentation_uci" / "b1_raw.csv"
    assert path.read_bytes().startswith(b"\xef\xbb\xbf")
    assert "Preparação" in path.read_text(encoding="utf-8-sig")
    _, phases = read_gesture_phase(path)
    assert "Preparação" not in set(phases)


def test_gesture_phase_clock_and_duplicates(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # 57:59.950, 57:59.983, duplicate, 58:00.016 (minute boundary), an earlier stamp.
    stamps = [5759950, 5759983, 5759983, 5800016, 5800000, 5800049]
    text = GESTURE_HEADER + "\n" + "\n".join(_gesture_row(s, x=i) for i, s in enumerate(stamps))
    path = tmp_path / "dup_raw.csv"
    path.write_text(text + "\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger="streamrec.formats.datasets"):
        rec, phases = read_gesture_phase(path)
    np.testing.assert_allclose(rec.times, [0.0, 0.033, 0.066, 0.099])
    np.testing.assert_array_equal(rec.positions[:, 0, 0], [0, 1, 3, 5])
    assert len(phases) == 4
    assert "dropped 2 of 6 frames" in caplog.text


def test_gesture_phase_hour_rollover(tmp_path: Path) -> None:
    stamps = [5959990, 23, 56]  # 59:59.990 -> 00:00.023 on a clock without hours
    text = GESTURE_HEADER + "\n" + "\n".join(_gesture_row(s) for s in stamps)
    path = tmp_path / "wrap_raw.csv"
    path.write_text(text, encoding="utf-8")
    rec, _ = read_gesture_phase(path)
    np.testing.assert_allclose(rec.times, [0.0, 0.033, 0.066])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("lhx,lhy\n1,2\n", "bad header"),
        (
            GESTURE_HEADER + "\n" + _gesture_row(1000) + ",extra\n",
            "row 2 has 21 cells, expected 20",
        ),
        (
            GESTURE_HEADER + "\n" + _gesture_row(1000).replace("1.0", "x", 1),
            "non-numeric cell at line 2",
        ),
        (
            GESTURE_HEADER + "\n" + _gesture_row(1000, "Dance") + "\n",
            "unknown phase 'Dance' at line 2",
        ),
        (
            GESTURE_HEADER + "\n" + _gesture_row(1000) + "\n" + _gesture_row(1070000),
            "not a clock reading",
        ),
        (GESTURE_HEADER + "\n" + _gesture_row(1000) + "\n", r"1 frame\(s\)"),
    ],
)
def test_gesture_phase_bad_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad_raw.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_gesture_phase(path)


# --- MSRC-12 --------------------------------------------------------------------------------


@pytest.mark.parametrize("stem", MSRC12_FILES)
def test_msrc12_real_files(shared_data: Path, stem: str) -> None:
    csv_path = shared_data / "msrc12_subset" / f"{stem}.csv"
    rec, tags = read_msrc12_take(csv_path)
    assert rec.markers == KINECT_V1_JOINTS == MSRC12_JOINTS
    assert rec.positions.shape == (rec.n_frames, 20, 3)
    assert rec.times[0] == 0.0 and (np.diff(rec.times) > 0).all()
    assert 0.032 < np.median(np.diff(rec.times)) < 0.034  # microseconds at 30 Hz
    # Leading rows have no skeleton: NaN, then every joint is tracked.
    missing = np.isnan(rec.positions).all(axis=(1, 2))
    first = int(np.argmin(missing))
    assert 15 <= first <= 50 and missing[:first].all() and not np.isnan(rec.positions[first:]).any()
    assert 9 <= len(tags) <= 11
    times = [t for t, _ in tags]
    assert all(rec.times[first] < t < rec.duration for t in times)
    assert times == sorted(times)
    gesture = {"1": "G1  lift outstretched arms", "10": "G10 Change weapon"}
    gesture |= {"11": "G11 Beat both", "12": "G12 Kick"}
    number = stem.split("_")[2].rstrip("A")
    assert {name for _, name in tags} == {gesture[number]}
    # Kinect SDK order and metres: the head is ~0.6 m above the hip centre.
    head, hip = rec.marker_index("Head"), rec.marker_index("HipCenter")
    height = np.nanmedian(rec.positions[:, head, 1] - rec.positions[:, hip, 1])
    assert 0.4 < height < 0.8
    assert 2.0 < np.nanmedian(rec.positions[:, hip, 2]) < 4.0  # depth from the sensor


def test_msrc12_tags_on_the_recording_clock(shared_data: Path) -> None:
    csv_path = shared_data / "msrc12_subset" / "P1_1_1_p22.csv"
    t0 = msrc12_start_us(csv_path)
    assert t0 == 4772120570
    tags = read_msrc12_tags(csv_path.with_suffix(".tagstream"), t0)
    # First tick 238205071241 -> round(238205071241000 / 49875) us.
    assert tags[0][0] == pytest.approx((4776041529 - t0) / 1e6)
    assert read_msrc12(csv_path).n_frames == 943


def test_msrc12_tag_conversion(tmp_path: Path) -> None:
    path = tmp_path / "t.tagstream"
    path.write_text("XQPCTick;Tag\n49875000;G12 Kick\n\n99750000;G12 Kick\n", encoding="utf-8")
    assert read_msrc12_tags(path, 0) == [(1.0, "G12 Kick"), (2.0, "G12 Kick")]
    assert read_msrc12_tags(path, 500_000) == [(0.5, "G12 Kick"), (1.5, "G12 Kick")]


def _msrc12_row(time_us: int, value: float = 0.5) -> str:
    return " ".join([str(time_us)] + [f"{value} {value} {value} 1"] * 20)


def test_msrc12_take_rejects_tags_outside(tmp_path: Path) -> None:
    csv_path = tmp_path / "s.csv"
    csv_path.write_text("\n".join(_msrc12_row(1_000_000 + 33_333 * i) for i in range(5)))
    tag_path = tmp_path / "s.tagstream"
    tag_path.write_text("XQPCTick;Tag\n4987500000;G1  lift outstretched arms\n")  # 100 s
    with pytest.raises(RecordingError, match=_match(tag_path, "lies outside s.csv")):
        read_msrc12_take(csv_path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 2 3\n", "wrong shape: rows have 3 values, expected 81"),
        (_msrc12_row(10) + "\n" + _msrc12_row(10) + "\n", "times not increasing at line 2"),
        (_msrc12_row(10) + "\n1 x\n", "not an MSRC-12 skeleton file"),
    ],
)
def test_msrc12_bad_csv(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_msrc12(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("Tick;Tag\n1;G1\n", "bad header 'Tick;Tag'"),
        ("XQPCTick;Tag\n12;\n", "bad tag at line 2"),
        ("XQPCTick;Tag\nabc;G1\n", "bad tag at line 2"),
    ],
)
def test_msrc12_bad_tagstream(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.tagstream"
    path.write_text(text)
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_msrc12_tags(path, 0)


# --- MSR Action3D ---------------------------------------------------------------------------


def test_msr_action3d_real_files(shared_data: Path) -> None:
    files = sorted((shared_data / "msr_action3d_subset" / "real_world_coordinates").glob("*.txt"))
    assert len(files) == 175
    left_minus_right = []
    for path in files:
        rec = read_msr_action3d(path)
        action, subject, repetition = msr_action3d_info(path)
        assert 1 <= action <= 20 and 1 <= subject <= 3 and 1 <= repetition <= 3
        assert rec.markers == MSR_ACTION3D_JOINTS
        assert rec.positions.shape == (rec.n_frames, 20, 3) and 13 <= rec.n_frames <= 100
        np.testing.assert_allclose(rec.times, np.arange(rec.n_frames) / 15.0)
        pos = rec.positions
        # Metres, y up: the head is above the feet by a body height.
        height = np.nanmedian(
            pos[:, rec.marker_index("Head"), 1] - pos[:, rec.marker_index("FootLeft"), 1]
        )
        assert 1.2 < height < 2.0, path.name
        left_minus_right.append(
            np.nanmedian(
                pos[:, rec.marker_index("ShoulderLeft"), 0]
                - pos[:, rec.marker_index("ShoulderRight"), 0]
            )
        )
    # Same left/right convention as MSRC-12's Kinect SDK skeletons (ShoulderLeft has smaller x).
    assert np.median(left_minus_right) < -0.2


def test_msr_action3d_no_skeleton_frames_are_nan(shared_data: Path) -> None:
    rec = read_msr_action3d(
        shared_data
        / "msr_action3d_subset"
        / "real_world_coordinates"
        / "a20_s02_e01_skeleton3D.txt"
    )
    empty = np.isnan(rec.positions).all(axis=(1, 2))
    assert empty.sum() == 32 and rec.n_frames == 56
    assert not np.isnan(rec.positions[~empty]).any()


def test_msr_action3d_info_and_actions() -> None:
    assert msr_action3d_info("a07_s10_e02_skeleton3D.txt") == (7, 10, 2)
    assert msr_action3d_info(Path("x") / "a20_s01_e03_skeleton3D.txt") == (20, 1, 3)
    assert len(MSR_ACTION3D_ACTIONS) == 20
    assert (
        MSR_ACTION3D_ACTIONS[1] == "high arm wave"
        and MSR_ACTION3D_ACTIONS[20] == "pickup and throw"
    )
    for bad in ("take1.txt", "a21_s01_e01_skeleton3D.txt"):
        with pytest.raises(RecordingError, match=f"^{re.escape(bad)}: "):
            msr_action3d_info(bad)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 2 3 1\n" * 19, "wrong shape: 19 rows of 4 values"),
        ("1 2 3\n" * 20, "wrong shape: 20 rows of 3 values"),
        ("1 2 3 1\n" * 19 + "1 2 x 1\n", "not an MSR Action3D skeleton file"),
    ],
)
def test_msr_action3d_bad_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "a01_s01_e01_skeleton3D.txt"
    path.write_text(text)
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_msr_action3d(path)


@pytest.mark.parametrize(
    "reader", [read_gesture_phase, read_msrc12, read_msr_action3d, msrc12_start_us]
)
def test_dataset_readers_missing_and_empty(tmp_path: Path, reader: object) -> None:
    missing = tmp_path / "nope.txt"
    with pytest.raises(RecordingError, match=_match(missing, "no such file")):
        reader(missing)  # type: ignore[operator]
    empty = tmp_path / "empty.txt"
    empty.touch()
    with pytest.raises(RecordingError, match=_match(empty, "empty file")):
        reader(empty)  # type: ignore[operator]
