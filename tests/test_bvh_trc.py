"""BVH (forward kinematics to joint positions) and TRC readers, on files the tests write
with their own writers: positions checked against hand-computed ones, errors named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from streamrec.errors import RecordingError
from streamrec.formats import read_recording
from streamrec.recognizer import recognize
from streamrec.skeleton import detect_skeleton
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0.0 5.0 0.0
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10.0 0.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0.0 -40.0 0.0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0   0 0 0   0 0 0   0 0 0
1 90 0   90 0 0  0 0 0   0 0 0
0 90 0   0 0 0   90 0 0  0 90 0
"""


def test_bvh_forward_kinematics(tmp_path: Path) -> None:
    path = tmp_path / "t.bvh"
    path.write_text(BVH)
    rec = read_recording(path)
    assert rec.markers == ("Hips", "Spine", "LeftUpLeg", "Spine_end", "LeftUpLeg_end")
    assert rec.fps == pytest.approx(30.0, rel=1e-4) and rec.units == "cm"
    p = rec.positions * 100  # back to the file's centimetres
    # frame 0: no rotation; hips at (0, 90, 0)
    np.testing.assert_allclose(p[0], [[0, 90, 0], [0, 100, 0], [10, 90, 0], [0, 105, 0],
                                      [10, 50, 0]], atol=1e-9)  # fmt: skip
    # frame 1: the root turned 90 degrees about z: y goes to -x, x to y
    np.testing.assert_allclose(p[1], [[1, 90, 0], [-9, 90, 0], [1, 100, 0], [-14, 90, 0],
                                      [41, 100, 0]], atol=1e-9)  # fmt: skip
    # frame 2: the spine turned about z, the leg about x (Zrotation Xrotation Yrotation)
    np.testing.assert_allclose(p[2][3], [-5, 100, 0], atol=1e-9)
    np.testing.assert_allclose(p[2][4], [10, 90, -40], atol=1e-9)
    np.testing.assert_allclose(read_recording(path, units="mm").positions[0, 0], [0, 0.09, 0])
    with pytest.raises(RecordingError, match="pass --units cm"):
        read_recording(path, units="m")  # a body 55 m across


@pytest.mark.parametrize(
    "text, match",
    [
        ("MOTION\nFrames: 1\n", "not a BVH file"),
        (BVH.replace("Frames: 3", "Frames: 4"), "says 4 frames, has 3"),
        (
            BVH.replace(
                "Zrotation Xrotation Yrotation\n  JOINT", "Qrotation Xrotation Yrotation\n  JOINT"
            ),
            "bad channels",
        ),
        (BVH.replace("0 90 0   0 0 0   0 0 0   0 0 0\n", "0 90 0 0\n", 1), "need 12 values"),
        (BVH.replace("}\nMOTION", "MOTION"), "braces do not match"),
        (BVH.replace("Frame Time: 0.0333333", "Frame Time: x"), "Frame Time"),
    ],
)
def test_bvh_errors_name_the_problem(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(RecordingError, match=match):
        read_recording(path)


def write_trc(path: Path, names: tuple[str, ...], times: np.ndarray, mm: np.ndarray) -> None:
    """A TRC file as OpenSim writes it (tabs, the two header rows, a blank line)."""
    n, m = mm.shape[:2]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"120\t120\t{n}\t{m}\tmm\t120\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in names),
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(m)),
        "",
    ]
    for k in range(n):
        cells = ["" if np.isnan(v) else f"{v:.5f}" for v in mm[k].ravel()]
        lines.append(f"{k + 1}\t{times[k]:.6f}\t" + "\t".join(cells))
    path.write_text("\n".join(lines) + "\n")


def test_trc_round_trip_with_gaps(tmp_path: Path) -> None:
    names = ("LASI", "RASI", "C7")
    times = np.arange(5) / 120
    mm = np.arange(45, dtype=float).reshape(5, 3, 3) * 10
    mm[2, 1] = np.nan
    path = tmp_path / "walk.trc"
    write_trc(path, names, times, mm)
    rec = read_recording(path)
    assert rec.markers == names and rec.fps == 120 and rec.units == "mm"
    np.testing.assert_allclose(rec.positions, mm / 1000, equal_nan=True)
    np.testing.assert_allclose(rec.times, times, atol=1e-6)
    bad = tmp_path / "bad.trc"
    bad.write_text("PathFileType\t4\n" + "x\n" * 5)
    with pytest.raises(RecordingError, match="DataRate and NumMarkers"):
        read_recording(bad)


def test_a_synthetic_performer_as_bvh_joints_and_as_trc_markers_is_recognized(
    tmp_path: Path,
) -> None:
    """Written as a TRC file with Plug-in Gait names (mm), read back, trained and
    recognized: the readers feed the skeleton presets."""
    from test_skeleton import as_marker_set, with_hip_pelvis

    from streamrec.skeleton import load_skeleton

    ex = ["squat", "jumping_jack"]
    takes = [synthesize_session(s, exercises=ex, reps=(2, 2)) for s in range(2)]
    sk = load_skeleton("vicon-plug-in-gait")
    recs = []
    for i, (rec, labels) in enumerate(takes):
        named = as_marker_set(with_hip_pelvis(rec), sk)
        path = tmp_path / f"t{i}.trc"
        write_trc(path, named.markers, named.times, named.positions * 1000)
        recs.append((read_recording(path), labels))
    assert detect_skeleton(recs[0][0].markers)[0].name == "vicon-plug-in-gait"  # type: ignore[union-attr]
    model = train(recs[:1])
    test = recs[1][0].select(model.markers)
    found = {e.label for e in recognize(model, test.positions, test.times) if hasattr(e, "label")}
    assert found == set(ex)


def random_bvh(rng: np.random.Generator, n_frames: int = 20) -> str:
    """A random hierarchy (every rotation order, position channels on some joints) and
    random motion, as a BVH file's text."""
    orders = ["Zrotation Xrotation Yrotation", "Xrotation Yrotation Zrotation",
              "Yrotation Zrotation Xrotation", "Zrotation Yrotation Xrotation",
              "Xrotation Zrotation Yrotation", "Yrotation Xrotation Zrotation"]  # fmt: skip
    lines, counts = ["HIERARCHY"], []

    def joint(name: str, depth: int, root: bool = False) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {name}")
        lines.append(pad + "{")
        off = rng.uniform(-20, 20, 3) if not root else np.zeros(3)
        lines.append(f"{pad}  OFFSET {off[0]:.4f} {off[1]:.4f} {off[2]:.4f}")
        order = orders[int(rng.integers(len(orders)))]
        if root or rng.random() < 0.2:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {order}")
            counts.append(6)
        else:
            lines.append(f"{pad}  CHANNELS 3 {order}")
            counts.append(3)
        if depth < 3:
            for k in range(int(rng.integers(1, 3))):
                joint(f"{name}_{k}", depth + 1)
        else:
            lines.append(f"{pad}  End Site")
            lines.append(pad + "  {")
            lines.append(f"{pad}    OFFSET 0.0 5.0 0.0")
            lines.append(pad + "  }")
        lines.append(pad + "}")

    joint("Hips", 0, root=True)
    lines += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0083333"]
    for _ in range(n_frames):
        values = []
        for c in counts:
            if c == 6:
                values += [*rng.uniform(-50, 50, 3).round(4)]
            values += [*rng.uniform(-180, 180, 3).round(4)]
        lines.append(" ".join(f"{v:.4f}" for v in values))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(4))
def test_bvh_joint_positions_equal_bvhios(tmp_path: Path, seed: int) -> None:
    """Our reader's forward kinematics against bvhio's (a maintained BVH library, in
    float32) on random hierarchies and motion: every joint within 2e-5 cm of a cm."""
    bvhio = pytest.importorskip("bvhio", reason="bvhio is not installed (the test extra)")
    path = tmp_path / "r.bvh"
    path.write_text(random_bvh(np.random.default_rng(seed)))
    rec = read_recording(path, units="cm")
    root = bvhio.readAsHierarchy(str(path))
    for f in range(rec.n_frames):
        root.loadPose(f)
        for j, *_ in root.layout():
            got = rec.positions[f, rec.markers.index(j.Name)] * 100
            scale = max(1.0, float(np.abs(got).max()))
            np.testing.assert_allclose(got, tuple(j.PositionWorld), rtol=0, atol=2e-5 * scale)
