"""Recording and label files: round trips, units, every error path, and a real C3D file."""

from __future__ import annotations

import os
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from streamrec.errors import RecordingError
from streamrec.formats import (
    read_labels,
    read_recording,
    read_sidecar_labels,
    sidecar_path,
    write_labels,
    write_recording,
)
from streamrec.formats.csv import _fast_parse
from streamrec.formats.npz import FORMAT_TAG
from streamrec.recording import Label, Recording

HDM05 = "hdm05_sample/HDM_dg_06-03_03_120.c3d"


def _match(path: Path, text: str) -> str:
    """A ``match=`` pattern: the message starts with ``path`` and contains ``text``."""
    return f"^{re.escape(str(path))}: .*{text}"


@pytest.fixture
def recording() -> Recording:
    """Irregular times, NaN dropouts, marker names with underscores, metre-ish values."""
    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(0.005, 0.02, size=40)) + 3.25
    positions = rng.normal(scale=[0.5, 0.5, 1.0], size=(40, 3, 3)) + np.array([0.0, 0.0, 1.0])
    positions[5, 1] = np.nan
    positions[10:13, 2] = np.nan
    positions[0, 0] = [123.456789012345, -0.000123456789, 1e-7]
    return Recording(positions, times, ("left_hand", "r_wrist_2", "head"), 100.0, "mm", "take")


def _assert_same(a: Recording, b: Recording, atol: float = 0.0) -> None:
    assert a.markers == b.markers
    np.testing.assert_allclose(a.times, b.times, rtol=0, atol=atol)
    np.testing.assert_array_equal(np.isnan(a.positions), np.isnan(b.positions))
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=atol, equal_nan=True)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# --- CSV ------------------------------------------------------------------------------------


def test_csv_round_trip(tmp_path: Path, recording: Recording) -> None:
    path = tmp_path / "take.csv"
    write_recording(path, recording)
    back = read_recording(path)
    _assert_same(recording, back, atol=1e-9)
    assert back.units == "m"
    assert back.name == "take"
    assert back.fps == pytest.approx(1.0 / np.median(np.diff(recording.times)))
    header, first = path.read_text().splitlines()[:2]
    assert header == (
        "time,left_hand_x,left_hand_y,left_hand_z,r_wrist_2_x,r_wrist_2_y,r_wrist_2_z,"
        "head_x,head_y,head_z"
    )
    assert path.read_text().splitlines()[6].count(",,,") == 1  # NaN marker as empty cells
    assert first.startswith("3.2")


def test_csv_missing_axis_blanks_whole_marker(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "m.csv",
        "time,a_b_x,a_b_y,a_b_z,c_x,c_y,c_z\n"
        "0.0,1,2,3,4,5,6\n"
        "0.1,1,,3,4,5,6\n"
        "0.2,1,2,3,nan,NaN,6\n"
        "0.3,1,2,3,4,5,\n",
    )
    rec = read_recording(path)
    assert rec.markers == ("a_b", "c")
    isnan = np.isnan(rec.positions)
    assert isnan[1, 0].all() and not isnan[1, 1].any()
    assert isnan[2, 1].all() and isnan[3, 1].all()
    assert rec.fps == pytest.approx(10.0)


def test_csv_blank_cells_with_spaces_and_crlf(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_bytes(b"time,p_x,p_y,p_z\r\n0, 1 , 2,3\r\n0.5, ,2,3\r\n\r\n")
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.positions[0, 0], [1, 2, 3])
    assert np.isnan(rec.positions[1, 0]).all()
    assert rec.fps == pytest.approx(2.0)


def test_csv_fast_path_handles_empty_cells() -> None:
    data = _fast_parse("0,,2,\n1,1,,3\n,1,2,3\n", 4)
    assert data is not None
    assert np.isnan(data[[0, 0, 1, 2], [1, 3, 2, 0]]).all()


@pytest.mark.parametrize(("units", "scale"), [("mm", 0.001), ("cm", 0.01), ("m", 1.0)])
def test_csv_units_option(tmp_path: Path, units: str, scale: float) -> None:
    path = _write(tmp_path / "u.csv", "time,p_x,p_y,p_z\n0,1000,-20,3.5\n0.01,1,2,3\n")
    rec = read_recording(path, units=units)
    assert rec.units == units
    np.testing.assert_allclose(rec.positions[0, 0], np.array([1000, -20, 3.5]) * scale)


def test_csv_large_file_reads(tmp_path: Path) -> None:
    n = 100_000
    times = np.arange(n) / 120.0
    positions = np.random.default_rng(0).normal(size=(n, 2, 3))
    positions[::50, 1] = np.nan
    rec = Recording(positions, times, ("a", "b"), 120.0)
    path = tmp_path / "big.csv"
    write_recording(path, rec)
    back = read_recording(path)
    _assert_same(rec, back, atol=1e-9)
    assert back.fps == pytest.approx(120.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("\n\n", "empty file"),
        ("time,p_x,p_y,p_z\n", "no frames, only a header"),
        ("t,p_x,p_y,p_z\n0,1,2,3\n", "bad header: first column must be 'time', found 't'"),
        ("time,p_x,p_y\n0,1,2\n", "bad header: 2 columns after 'time' do not form x,y,z"),
        ("time,p_x,q_y,p_z\n0,1,2,3\n", r"bad header: columns 2-4 are \['p_x', 'q_y', 'p_z'\]"),
        ("time,p_y,p_x,p_z\n0,1,2,3\n", "bad header: columns 2-4"),
        ("time,_x,_y,_z\n0,1,2,3\n", "bad header: columns 2-4"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n0.1,1,2\n", "row 3 has 3 cells, expected 4"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n0.1,1,2,3,4\n", "row 3 has 5 cells, expected 4"),
        (
            "time,p_x,p_y,p_z\n0,1,2,3\n0.1,1,two,3\n",
            r"non-numeric cell 'two' at line 3, column 3 \(p_y\)",
        ),
        ("time,p_x,p_y,p_z\n0,1,2,3\n0.2,1,2,3\n0.1,1,2,3\n", "times not increasing at line 4"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n\n0,1,2,3\n", "times not increasing at line 4"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n,1,2,3\n", "missing or non-finite time at line 3"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n1,inf,2,3\n", r"infinite value at line 3, column 2"),
        ("time,p_x,p_y,p_z\n0,1,2,3\n", r"1 frame\(s\); at least 2"),
        ("time,p_x,p_y,p_z,p_x,p_y,p_z\n0,1,2,3,4,5,6\n1,1,2,3,4,5,6\n", "duplicate marker"),
    ],
)
def test_csv_errors(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path / "bad.csv", text)
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_recording(path)


def test_csv_unknown_units(tmp_path: Path) -> None:
    path = _write(tmp_path / "u.csv", "time,p_x,p_y,p_z\n0,1,2,3\n1,1,2,3\n")
    with pytest.raises(RecordingError, match=_match(path, "unknown units 'inch'")):
        read_recording(path, units="inch")


def test_csv_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin.csv"
    path.write_bytes(b"time,p\xe9_x,p\xe9_y,p\xe9_z\n0,1,2,3\n")
    with pytest.raises(RecordingError, match=_match(path, "not UTF-8")):
        read_recording(path)


def test_csv_writer_rejects_comma_in_marker(tmp_path: Path) -> None:
    rec = Recording(np.zeros((2, 1, 3)), np.array([0.0, 1.0]), ("a,b",), 1.0)
    path = tmp_path / "x.csv"
    with pytest.raises(RecordingError, match=_match(path, "cannot be written")):
        write_recording(path, rec)


# --- npz ------------------------------------------------------------------------------------


def test_npz_round_trip_is_exact(tmp_path: Path, recording: Recording) -> None:
    path = tmp_path / "take.NPZ"
    write_recording(path, recording)
    assert path.exists() and not (tmp_path / "take.NPZ.npz").exists()
    back = read_recording(path)
    _assert_same(recording, back)
    assert (back.fps, back.units, back.name) == (100.0, "mm", "take")


def test_npz_empty_markers_round_trip(tmp_path: Path) -> None:
    rec = Recording(np.zeros((3, 0, 3)), np.array([0.0, 0.1, 0.2]), (), 10.0)
    path = tmp_path / "e.npz"
    write_recording(path, rec)
    assert read_recording(path).markers == ()


def _native(recording: Recording) -> dict[str, np.ndarray]:
    return {
        "format": np.array(FORMAT_TAG),
        "version": np.array(1),
        "positions": recording.positions,
        "times": recording.times,
        "markers": np.array(recording.markers),
        "fps": np.array(recording.fps),
        "units": np.array(recording.units),
        "name": np.array(recording.name),
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format": None}, "not a streamrec recording: no 'format' key"),
        ({"format": np.array("something-else")}, "foreign npz: format tag"),
        ({"version": np.array(2)}, "format version 2 was written by a newer streamrec"),
        ({"version": np.array(0)}, "invalid format version 0"),
        ({"version": np.array("1")}, "wrong shape: 'version' must be a scalar"),
        ({"times": None}, r"missing keys \['times'\]"),
        ({"positions": np.zeros((40, 9))}, "wrong shape: positions must be float"),
        ({"times": np.zeros(3)}, r"wrong shape: times must be \(40,\)"),
        ({"markers": np.array(["a", "b"])}, r"wrong shape: markers must be \(3,\) unicode"),
        ({"units": np.array("furlong")}, "unknown units 'furlong'"),
        ({"times": np.zeros(40)}, "frame times must increase"),
    ],
)
def test_npz_foreign_or_bad(
    tmp_path: Path, recording: Recording, change: dict[str, np.ndarray | None], message: str
) -> None:
    arrays = _native(recording)
    for key, value in change.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    path = tmp_path / "f.npz"
    with path.open("wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_recording(path)


def test_npz_object_array_is_not_unpickled(tmp_path: Path, recording: Recording) -> None:
    arrays = _native(recording)
    arrays["markers"] = np.array(list(recording.markers), dtype=object)
    path = tmp_path / "o.npz"
    with path.open("wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    with pytest.raises(RecordingError, match=_match(path, "corrupt npz archive.*pickle")):
        read_recording(path)


def test_npz_corrupt(tmp_path: Path, recording: Recording) -> None:
    good = tmp_path / "good.npz"
    write_recording(good, recording)
    raw = good.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(RecordingError, match=_match(truncated, "corrupt npz archive")):
        read_recording(truncated)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(os.urandom(2000))
    with pytest.raises(RecordingError, match=_match(garbage, "corrupt npz archive")):
        read_recording(garbage)
    # Damage a member's bytes: the zip's CRC check catches it on read.
    damaged = tmp_path / "damaged.npz"
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("positions.npy")
    body = bytearray(raw)
    body[info.header_offset + 200] ^= 0xFF
    damaged.write_bytes(bytes(body))
    with pytest.raises(RecordingError, match=_match(damaged, "corrupt npz archive")):
        read_recording(damaged)


def test_npz_bare_npy(tmp_path: Path) -> None:
    path = tmp_path / "a.npz"
    with path.open("wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(RecordingError, match=_match(path, "not an npz archive")):
        read_recording(path)


def test_npz_refuses_units_option(tmp_path: Path, recording: Recording) -> None:
    path = tmp_path / "r.npz"
    write_recording(path, recording)
    with pytest.raises(RecordingError, match=_match(path, "npz recordings are in metres")):
        read_recording(path, units="mm")


# --- dispatch and files ---------------------------------------------------------------------


def test_suffix_is_case_insensitive(tmp_path: Path, recording: Recording) -> None:
    path = tmp_path / "TAKE.CSV"
    write_recording(path, recording)
    assert read_recording(path).markers == recording.markers


def test_unknown_suffix(tmp_path: Path, recording: Recording) -> None:
    path = _write(tmp_path / "take.xyz", "x")
    with pytest.raises(RecordingError, match=_match(path, r"'\.xyz'.*\.c3d, \.csv, \.npz")):
        read_recording(path)
    with pytest.raises(RecordingError, match=_match(path, r"'\.xyz'.*\.csv, \.npz")):
        write_recording(path, recording)
    with pytest.raises(RecordingError, match=_match(tmp_path / "t.c3d", r"cannot write")):
        write_recording(tmp_path / "t.c3d", recording)


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".c3d", ".bvh", ".trc"])
def test_missing_empty_and_directory(tmp_path: Path, suffix: str) -> None:
    missing = tmp_path / f"nope{suffix}"
    with pytest.raises(RecordingError, match=_match(missing, "no such file")):
        read_recording(missing)
    empty = tmp_path / f"empty{suffix}"
    empty.touch()
    with pytest.raises(RecordingError, match=_match(empty, "empty file")):
        read_recording(empty)
    folder = tmp_path / f"dir{suffix}"
    folder.mkdir()
    with pytest.raises(RecordingError, match=_match(folder, "is a directory")):
        read_recording(folder)


def test_write_to_missing_folder(tmp_path: Path, recording: Recording) -> None:
    for name in ("a.csv", "a.npz"):
        path = tmp_path / "no" / name
        with pytest.raises(RecordingError, match=_match(path, "cannot write")):
            write_recording(path, recording)


# --- C3D ------------------------------------------------------------------------------------


def _write_c3d(path: Path, invalid: tuple[int, int] | None = None, units: str = "mm  ") -> None:
    import c3d

    writer = c3d.Writer(point_rate=50.0, point_units=units)
    writer.set_point_labels(["LFHD", "R_HAND"])
    frames = []
    for i in range(5):
        points = np.zeros((2, 5), np.float32)
        points[:, :3] = [[1000 + i, 2000, 1500], [10, 20, 30]]
        if invalid is not None and i == invalid[0]:
            points[invalid[1], 3] = -1
        frames.append((points, np.empty((0, 0))))
    writer.add_frames(frames)
    with warnings.catch_warnings(), path.open("wb") as fh:
        warnings.simplefilter("ignore")
        writer.write(fh)


def test_c3d_real_file(shared_data: Path) -> None:
    rec = read_recording(shared_data / HDM05)
    assert (rec.n_frames, rec.n_markers, rec.fps, rec.units) == (202, 44, 120.0, "mm")
    assert rec.name == "HDM_dg_06-03_03_120"
    assert rec.times[0] == 0.0
    np.testing.assert_allclose(np.diff(rec.times), 1 / 120)
    assert rec.markers[:4] == ("*0", "*1", "*2", "Daniel:LFHD")
    assert rec.markers[-1] == "Daniel:RMT5"
    assert all(m == m.strip() for m in rec.markers)
    # Metres, z up: markers from the toes (~2 cm) to the head (~1.8 m).
    heights = rec.positions[:, :, 2]
    assert np.nanmin(heights) > 0.0 and np.nanmax(heights) < 2.5
    head = rec.positions[:, rec.marker_index("Daniel:LFHD"), 2]
    toe = rec.positions[:, rec.marker_index("Daniel:LTOE"), 2]
    assert 1.4 < np.median(head) < 2.0 and np.median(toe) < 0.2
    # Every residual in this take is >= 0 (Vicon-modelled data): no point is invalid.
    assert not np.isnan(rec.positions).any()


def test_c3d_units_override(shared_data: Path) -> None:
    rec = read_recording(shared_data / HDM05, units="cm")
    assert rec.units == "cm" and not rec.units_note
    assert np.nanmax(rec.positions[:, :, 2]) > 10
    with pytest.raises(RecordingError, match=r"no person is .*pass --units mm"):
        read_recording(shared_data / HDM05, units="m")  # a body 1,700 m across


def test_c3d_invalid_points_are_nan(tmp_path: Path) -> None:
    path = tmp_path / "s.c3d"
    _write_c3d(path, invalid=(2, 1))
    rec = read_recording(path)
    assert rec.markers == ("LFHD", "R_HAND")
    assert (rec.fps, rec.units) == (50.0, "mm")
    np.testing.assert_allclose(rec.times, np.arange(5) / 50)
    np.testing.assert_allclose(rec.positions[4, 0], [1.004, 2.0, 1.5], atol=1e-6)
    assert np.isnan(rec.positions[2, 1]).all()
    assert np.isnan(rec.positions).sum() == 3


def test_c3d_unknown_units(tmp_path: Path) -> None:
    path = tmp_path / "in.c3d"
    _write_c3d(path, units="in")
    with pytest.raises(RecordingError, match=_match(path, "unknown units 'in'.*pass units=")):
        read_recording(path)
    assert read_recording(path, units="cm").units == "cm"


def test_c3d_truncated_header(tmp_path: Path, shared_data: Path) -> None:
    path = tmp_path / "head.c3d"
    path.write_bytes((shared_data / HDM05).read_bytes()[:600])
    with pytest.raises(RecordingError, match=_match(path, "corrupt C3D file")):
        read_recording(path)


def test_c3d_truncated_data(tmp_path: Path, shared_data: Path) -> None:
    path = tmp_path / "cut.c3d"
    path.write_bytes((shared_data / HDM05).read_bytes()[:100_000])
    with pytest.raises(
        RecordingError, match=_match(path, "truncated C3D file: header declares 202")
    ):
        read_recording(path)


def test_c3d_garbage(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "noise.c3d"
    for size in (1, 700, 5000):
        raw = bytearray(rng.integers(0, 256, size=size, dtype=np.uint8).tobytes())
        path.write_bytes(bytes(raw))
        with pytest.raises(RecordingError, match=_match(path, "(not a C3D file|corrupt C3D)")):
            read_recording(path)
        if size > 1:
            raw[1] = 0x50  # right magic byte, garbage otherwise
            path.write_bytes(bytes(raw))
            with pytest.raises(RecordingError, match=_match(path, "C3D")):
                read_recording(path)


def test_c3d_damaged_bytes_never_leak_raw_errors(tmp_path: Path, shared_data: Path) -> None:
    raw = (shared_data / HDM05).read_bytes()
    rng = np.random.default_rng(11)
    path = tmp_path / "damaged.c3d"
    for _ in range(30):
        damaged = bytearray(raw[:6000])
        for pos in rng.integers(2, 6000, size=20):
            damaged[pos] = int(rng.integers(0, 256))
        path.write_bytes(bytes(damaged))
        with pytest.raises(RecordingError, match=f"^{re.escape(str(path))}: "):
            read_recording(path)


# --- labels ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["take1.csv", "take1.c3d", "take1.npz", "take1.CSV"])
def test_sidecar_path(tmp_path: Path, name: str) -> None:
    assert sidecar_path(tmp_path / name) == tmp_path / "take1.labels.csv"


def test_labels_round_trip_sorted_and_quoted(tmp_path: Path) -> None:
    labels = [
        Label("wave, right hand", 2.5, 3.75),
        Label('say "hi"', 0.1, 0.30000000000000004),
        Label("squat", 1.0, 1.0),
    ]
    path = tmp_path / "take1.labels.csv"
    write_labels(path, labels)
    assert path.read_text().splitlines()[0] == "label,start,end"
    assert '"wave, right hand"' in path.read_text()
    back = read_labels(path)
    assert back == sorted(labels, key=lambda label: label.start)


def test_read_labels_sorts_by_start(tmp_path: Path) -> None:
    path = _write(tmp_path / "l.labels.csv", "label,start,end\nb,2,3\na,0.5,1\n\n")
    assert [label.label for label in read_labels(path)] == ["a", "b"]


def test_header_only_label_file_is_empty(tmp_path: Path) -> None:
    path = _write(tmp_path / "l.labels.csv", "label,start,end\n")
    assert read_labels(path) == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("name,start,end\nx,0,1\n", r"bad header \['name', 'start', 'end'\]"),
        ("label,start,end\nx,0\n", "row 2 has 2 cells, expected 3"),
        ("label,start,end\nx,0,1\ny,zero,1\n", "non-numeric start 'zero' at line 3"),
        ("label,start,end\nx,0,nan\n", "end 'nan' at line 2 is not finite"),
        ("label,start,end\nx,2,1\n", "line 2: label 'x': end 1.0 must not precede start 2.0"),
        ("label,start,end\n,0,1\n", "line 2: label with an empty name"),
    ],
)
def test_label_errors(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path / "bad.labels.csv", text)
    with pytest.raises(RecordingError, match=_match(path, message)):
        read_labels(path)


def test_read_sidecar_labels(tmp_path: Path) -> None:
    recording_path = tmp_path / "take1.c3d"
    expected = tmp_path / "take1.labels.csv"
    with pytest.raises(RecordingError, match=_match(expected, "no label sidecar for")):
        read_sidecar_labels(recording_path)
    write_labels(expected, [Label("jump", 0.5, 1.5)])
    assert read_sidecar_labels(recording_path) == [Label("jump", 0.5, 1.5)]
