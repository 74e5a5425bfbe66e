"""Skeleton presets: one synthetic performer renamed to each marker set (and turned into
its axes) gives the events of the original, with no flag; maps, files and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from streamrec.cli import main as cli_main
from streamrec.errors import ConfigError
from streamrec.events import Detection
from streamrec.formats import write_recording
from streamrec.model import Model
from streamrec.recognizer import recognize
from streamrec.recording import Recording
from streamrec.skeleton import (
    CANONICAL,
    REQUIRED,
    Skeleton,
    SkeletonMap,
    detect_skeleton,
    load_skeleton,
    preset_names,
)
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

EXERCISES = ["jumping_jack", "squat", "left_punch"]


def with_hip_pelvis(rec: Recording) -> Recording:
    """The take with its pelvis at the hips' midpoint and no gap at the hips (so that
    marker sets that make the pelvis from pelvis markers give exactly the same point)."""
    pos = rec.positions.copy()
    i = rec.markers.index
    for hip in ("l_hip", "r_hip"):  # no gaps there: the mean of the present is then exact
        for c in range(3):
            x = pos[:, i(hip), c]
            ok = np.isfinite(x)
            pos[:, i(hip), c] = np.interp(rec.times, rec.times[ok], x[ok])
    pos[:, i("pelvis")] = 0.5 * (pos[:, i("l_hip")] + pos[:, i("r_hip")])
    return Recording(pos, rec.times, rec.markers, rec.fps, "m", rec.name)


def as_marker_set(rec: Recording, sk: Skeleton) -> Recording:
    """``rec`` as ``sk``'s capture system would send it: every marker a point is made of
    carries that point (a marker two points share, like LASI, carries the hip, which
    the hip midpoint pelvis averages back), in the sensor's axes and a Subject: prefix."""
    names: dict[str, int] = {}
    for point in CANONICAL:
        for m in sk.points.get(point, ()):
            if point in ("l_hip", "r_hip") or m not in names:
                names[m] = rec.markers.index(point)
    turn = sensor_rotation(sk.up)
    pos = np.stack([rec.positions[:, j] for j in names.values()], axis=1) @ turn.T
    return Recording(pos, rec.times, tuple(f"Subject:{m}" for m in names), rec.fps, "m",
                     rec.name)  # fmt: skip


def sensor_rotation(up: str) -> np.ndarray:
    """A proper rotation taking the synthetic (z-up) world to a sensor whose up is ``up``:
    the inverse of what the skeleton map does to that sensor's frames (then z-up again
    up to a rotation about the vertical, which the body frame removes)."""
    axis = "xyz".index(up[-1])
    r = np.zeros((3, 3))
    # world z -> sensor `axis` (sign: up), world x -> the next axis, y completes
    r[axis, 2] = -1.0 if up.startswith("-") else 1.0
    r[(axis + 1) % 3, 0] = 1.0
    r[(axis + 2) % 3, 1] = 1.0
    if np.linalg.det(r) < 0:
        r[(axis + 2) % 3, 1] = -1.0
    return r


@pytest.fixture(scope="module")
def original() -> tuple[list, Recording, list[Detection]]:
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in range(2)]
    takes = [(with_hip_pelvis(r), labels) for r, labels in takes]
    held = with_hip_pelvis(synthesize_session(30, exercises=EXERCISES, reps=(2, 2))[0])
    model = train(takes)
    assert model.training["skeleton"] == "streamrec-synthetic"
    events = [e for e in recognize(model, held.positions, held.times) if isinstance(e, Detection)]
    assert len(events) >= 4
    return takes, held, events


@pytest.mark.parametrize("preset", preset_names())
def test_a_renamed_performer_gives_the_original_events_without_a_flag(
    original: tuple[list, Recording, list[Detection]], preset: str
) -> None:
    """The performer as each capture system sends it (its names, a Subject: prefix, its
    axes) against the same performer with the points that marker set has, as is."""
    takes, held, _ = original
    sk = load_skeleton(preset)
    renamed = [(as_marker_set(r, sk), labels) for r, labels in takes]
    found, why = detect_skeleton(renamed[0][0].markers)
    assert found is not None and found.name == preset, why
    model = train(renamed)
    assert model.training["skeleton"] == preset
    test = as_marker_set(held, sk).select(model.markers)
    got = [e for e in recognize(model, test.positions, test.times) if isinstance(e, Detection)]
    points = model.canonical
    plain = train([(r.select(points), labels) for r, labels in takes])
    same = held.select(points)
    expected = [e for e in recognize(plain, same.positions, same.times)
                if isinstance(e, Detection)]  # fmt: skip
    assert len(expected) >= 4
    assert [(e.label, e.start, e.end) for e in got] == [(e.label, e.start, e.end) for e in expected]
    np.testing.assert_allclose([e.score for e in got], [e.score for e in expected], rtol=1e-6)


def test_a_partial_marker_set_matches_where_the_required_points_are_there() -> None:
    sk = load_skeleton("vicon-plug-in-gait")
    full = [m for names in sk.points.values() for m in names]
    few = [m for m in dict.fromkeys(full) if m not in ("LASI", "RASI", "LPSI", "LFHD", "T10")]
    found, _ = detect_skeleton(few)  # pelvis from RPSI / SACR / waist markers alone
    assert found is not None and found.name == "vicon-plug-in-gait"
    m = found.bind(few)
    assert "pelvis" in m.outputs and "LASI" not in m.inputs
    no_elbows = [x for x in few if x not in ("LELB", "RELB")]
    found, why = detect_skeleton(no_elbows)
    assert found is None and "vicon-plug-in-gait, which lacks l_elbow, r_elbow" in why
    with pytest.raises(ConfigError, match="give no l_elbow, r_elbow"):
        sk.bind(no_elbows)


def test_the_map_averages_the_markers_present_and_turns_a_downward_axis() -> None:
    m = SkeletonMap("t", "-y", {"pelvis": ("A", "B"), "neck": ("C",)}, ("C", "A", "B"))
    assert m.outputs == ("neck", "pelvis") and m.inputs == ("C", "A", "B")
    frames = np.array([[[0, 1, 2], [1, 1, 1], [3, 3, 3]], [[0, 1, 2], [np.nan] * 3, [3, 3, 3]]])
    out = m.apply(frames.astype(float))
    flip = np.array([1.0, -1.0, -1.0])
    np.testing.assert_allclose(out[0], [[0, 1, 2] * flip, [2, 2, 2] * flip])
    np.testing.assert_allclose(out[1], [[0, 1, 2] * flip, [3, 3, 3] * flip])  # B alone
    all_gone = m.apply(np.full((1, 3, 3), np.nan))
    assert np.isnan(all_gone).all()
    assert SkeletonMap.from_dict(m.to_dict()).to_dict() == m.to_dict()


def test_skeleton_files_and_their_errors(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nup = "y"\n[points]\n' + "".join(
        f'{p} = ["M_{p}"]\n' for p in REQUIRED))  # fmt: skip
    sk = load_skeleton(path)
    assert sk.name == "mine" and sk.up == "y" and set(sk.points) == set(REQUIRED)
    for text, match in [
        ("[points\n", "not valid TOML"),
        ('up = "q"\n[points]\npelvis = ["a"]\n', "up must be one of"),
        ('[points]\nbelly = ["a"]\n', "unknown points"),
        ("[points]\npelvis = []\n", "names no marker"),
        ('name = "x"\n', "no \\[points\\] table"),
        ('units = "furlong"\n[points]\npelvis = ["a"]\n', "units must be"),
    ]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_skeleton(path)
    with pytest.raises(ConfigError, match="unknown skeleton 'nope'"):
        load_skeleton("nope")


def test_cli_lists_presets_and_trains_with_a_named_skeleton(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["skeletons"]) == 0
    out = capsys.readouterr().out
    for name in preset_names():
        assert name in out
    rec, labels = synthesize_session(3, exercises=["squat"], reps=(2, 2))
    sk = load_skeleton("kinect-v1")
    renamed = as_marker_set(with_hip_pelvis(rec), sk)
    path = tmp_path / "take.npz"
    write_recording(path, renamed)
    from streamrec.formats import sidecar_path, write_labels

    write_labels(sidecar_path(path), labels)
    model_path = tmp_path / "m.npz"
    assert cli_main(["train", str(path), "-o", str(model_path)]) == 0
    assert "skeleton kinect-v1" in capsys.readouterr().err
    model = Model.load(model_path)
    assert model.markers == renamed.markers and "pelvis" in model.canonical
    # the same take under other names is a clear error at recognition
    names = tuple(m.replace("Subject:", "X") for m in renamed.markers)
    other = Recording(renamed.positions, renamed.times, names, renamed.fps)
    bad = tmp_path / "other.npz"
    write_recording(bad, other)
    assert cli_main(["recognize", str(model_path), str(bad)]) == 2
    assert "lacks the model's markers" in capsys.readouterr().err
    # naming a preset the markers do not fit says which points are missing
    assert cli_main(["train", str(path), "-o", str(model_path), "--skeleton",
                     "vicon-plug-in-gait"]) == 2  # fmt: skip
    assert "give no" in capsys.readouterr().err


def test_the_hdm05_sample_is_plug_in_gait_with_a_subject_prefix(shared_data: Path) -> None:
    """A real optical take (HDM05, Vicon names with 'Daniel:' in front, waist markers
    instead of the ASIS / PSIS ones) gives every point of the preset."""
    from streamrec.formats import read_recording

    path = shared_data / "hdm05_sample" / "HDM_dg_06-03_03_120.c3d"
    if not path.exists():
        pytest.skip(f"{path} is not in the shared data")
    rec = read_recording(path)
    found, why = detect_skeleton(rec.markers)
    assert found is not None and found.name == "vicon-plug-in-gait", why
    m = found.bind(rec.markers)
    assert set(REQUIRED) <= set(m.outputs) and "Daniel:LFWT" in m.sources["pelvis"]
    points = m.apply(rec.select(m.inputs).positions)
    i = m.outputs.index
    height = points[:, i("head"), 2] - points[:, i("l_ankle"), 2]
    assert 1.2 < np.nanmedian(height) < 2.0  # a standing person, in metres, z up
