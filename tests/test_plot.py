"""plot_recording: one PNG of speed + breakpoints, symbols and detections; a clear error
when matplotlib is missing."""

from __future__ import annotations

import builtins
from typing import Any

import pytest

from streamrec import ConfigError, Label
from streamrec.evaluation.plot import MISSING_MATPLOTLIB, default_part, plot_recording
from streamrec.model import Model
from streamrec.recording import Recording
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

EXERCISES = ["squat", "left_punch"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def model() -> Model:
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in (0, 1)]
    return train(takes)


@pytest.fixture(scope="module")
def take() -> tuple[Recording, list[Label]]:
    return synthesize_session(3, exercises=EXERCISES, reps=(2, 2))


def test_writes_one_png(tmp_path, model: Model, take) -> None:
    pytest.importorskip("matplotlib")
    rec, labels = take
    out = plot_recording(model, rec, labels, tmp_path / "take.png")
    assert out == tmp_path / "take.png"
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 20_000  # three panels of drawn content, not an empty canvas
    assert list(tmp_path.iterdir()) == [out]


def test_part_is_chosen_and_checked(tmp_path, model: Model, take) -> None:
    pytest.importorskip("matplotlib")
    rec, labels = take
    assert default_part(model) in model.parts
    part = model.parts[-1]
    out = plot_recording(model, rec, labels, tmp_path / "knee.png", part=part)
    assert out.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(ConfigError, match="not one of the model's parts"):
        plot_recording(model, rec, labels, tmp_path / "x.png", part="nose")
    assert not (tmp_path / "x.png").exists()


def test_clear_error_without_matplotlib(tmp_path, monkeypatch, model: Model, take) -> None:
    real_import = builtins.__import__

    def no_matplotlib(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    rec, labels = take
    with pytest.raises(ConfigError) as info:
        plot_recording(model, rec, labels, tmp_path / "none.png")
    assert str(info.value) == MISSING_MATPLOTLIB
    assert "pip install 'streamrec[plot]'" in str(info.value)
    assert not (tmp_path / "none.png").exists()


def test_a_window_a_legend_misses_false_alarms_and_the_f1(model: Model, take) -> None:
    """``--from/--to`` draws that window only; the legend names the motions shown and the
    two kinds of error; a true motion nothing found is counted missed, a detection with
    no true motion a false alarm; the title gives the event F1."""
    pytest.importorskip("matplotlib")
    from streamrec.evaluation.plot import draw

    rec, labels = take
    t0, t1 = float(rec.times[0]), float(rec.times[-1])
    ghost = Label("left_punch", t1 - 3.0, t1 - 2.0)  # a true motion where none happened
    labels = [lab for lab in labels if lab.end < t1 - 4.0] + [ghost]
    fig = draw(model, rec, labels, t_from=t0 + 2.0, t_to=t1 - 1.0)
    speed, _, motions = fig.axes
    assert motions.get_xlim() == (t0 + 2.0, t1 - 1.0)
    title = speed.get_title()
    assert "event F1" in title and "found" in title, title
    ticks = [t.get_text() for t in motions.get_yticklabels()]
    assert "1 missed" in ticks[1] or "missed)" in ticks[1], ticks
    assert int(ticks[1].split(", ")[1].split()[0]) >= 1  # the ghost at least
    legend = [t.get_text() for t in motions.get_legend().get_texts()]
    assert legend[-2:] == ["false alarm", "missed"] and "left_punch" in legend
    with pytest.raises(ConfigError, match="time window is empty"):
        draw(model, rec, labels, t_from=5.0, t_to=5.0)


def test_every_motion_is_in_the_legend_each_in_its_own_colour() -> None:
    """17 motions (and the two kinds of error) all in the legend, inside the figure,
    no two motions of one colour (13 were shown, with 10 colours, before)."""
    pytest.importorskip("matplotlib")
    from streamrec.evaluation.plot import draw, label_colours

    colours = label_colours(70)
    assert len(set(colours)) == 70
    take, labels = synthesize_session(0)
    model = train([(take, labels)])
    fig = draw(model, take, labels)
    motions = fig.axes[-1]
    legend = motions.get_legend()
    names = [t.get_text() for t in legend.get_texts()]
    assert set(names[:-2]) == {lab.label for lab in labels} and len(names[:-2]) == 17
    faces = [h.get_facecolor() for h in legend.legend_handles[:-2]]
    assert len(set(faces)) == len(faces)
    renderer = fig.canvas.get_renderer()
    box, page = legend.get_window_extent(renderer), fig.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1
    axes = motions.get_window_extent(renderer)
    assert box.y1 <= axes.y0  # under the time axis, not over the bars
