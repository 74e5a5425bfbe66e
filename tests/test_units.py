"""Units: detected from the body's size where the file does not say them, stated, and a
body of impossible size an error that names --units."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from streamrec.cli import main
from streamrec.errors import RecordingError
from streamrec.formats import read_recording, write_recording
from streamrec.formats.units import body_extent
from streamrec.recording import Recording
from streamrec.synth import synthesize_session


def scaled_csv(path: Path, rec: Recording, factor: float, drop: str | None = None) -> Path:
    """``rec`` written as CSV with its numbers times ``factor`` (mm: 1000), marker
    ``drop`` missing in every frame."""
    pos = rec.positions * factor
    if drop is not None:
        pos = pos.copy()
        pos[:, rec.markers.index(drop)] = np.nan
    write_recording(path, Recording(pos, rec.times, rec.markers, rec.fps, name=rec.name))
    return path


@pytest.fixture(scope="module")
def take() -> tuple[Recording, list]:
    return synthesize_session(0)


def test_a_body_extent_is_its_bounding_box(take: tuple[Recording, list]) -> None:
    rec, _ = take
    extent = body_extent(rec.positions)
    assert extent is not None and 0.5 < extent < 2.5
    assert body_extent(rec.positions * 1000) == pytest.approx(extent * 1000)
    assert body_extent(np.full((4, 5, 3), np.nan)) is None
    assert body_extent(np.zeros((4, 2, 3))) is None  # fewer than 3 markers a frame


@pytest.mark.parametrize(("units", "factor"), [("mm", 1000.0), ("cm", 100.0), ("m", 1.0)])
def test_csv_units_are_detected_and_stated(
    tmp_path: Path, take: tuple[Recording, list], units: str, factor: float
) -> None:
    rec, _ = take
    knee = next(m for m in rec.markers if "knee" in m.lower() or "KNE" in m)
    path = scaled_csv(tmp_path / "take.csv", rec, factor, drop=knee)
    back = read_recording(path)
    assert back.units == units
    assert bool(back.units_note) == (units != "m")
    if units != "m":
        assert f"read as {units}" in back.units_note and "--units" in back.units_note
    want = rec.positions.copy()
    want[:, rec.markers.index(knee)] = np.nan
    np.testing.assert_allclose(back.positions, want, atol=1e-6, equal_nan=True)


def test_units_given_are_kept_and_checked(tmp_path: Path, take: tuple[Recording, list]) -> None:
    rec, _ = take
    path = scaled_csv(tmp_path / "take.csv", rec, 1000.0)
    assert read_recording(path, units="mm").units_note == ""
    with pytest.raises(RecordingError, match=r"take\.csv: read as m, .*pass --units mm"):
        read_recording(path, units="m")
    with pytest.raises(RecordingError, match="no person is"):
        read_recording(scaled_csv(tmp_path / "tiny.csv", rec, 1e-3), units="m")


def test_train_and_evaluate_state_the_units_they_detected(
    tmp_path: Path, take: tuple[Recording, list], capsys: pytest.CaptureFixture[str]
) -> None:
    """A millimetre CSV without --units: train and evaluate say it is read as mm and
    recognize its motions (F1 0 and exit 0 before)."""
    from streamrec.formats import write_labels

    rec, labels = take
    path = scaled_csv(tmp_path / "take.csv", rec, 1000.0)
    write_labels(tmp_path / "take.labels.csv", labels)
    model = tmp_path / "m.npz"
    assert main(["train", str(path), "-o", str(model)]) == 0
    assert "read as mm" in capsys.readouterr().err
    out = tmp_path / "scores.json"
    assert main(["evaluate", str(model), str(path), "--json", str(out)]) == 0
    assert "read as mm" in capsys.readouterr().err
    import json

    scores = json.loads(out.read_text())
    assert scores["event_f1"] > 0.8, scores
