"""One picture of what the recognizer saw and decided on a recording.

:func:`plot_recording` writes one PNG of three panels sharing the time axis:

1. the speed of one body part (in the model's body frame) with its breakpoints;
2. the symbol string of every body part: each segment a block coloured by its symbol
   (primitive motion), marked with its number where the block is wide enough to read,
   still segments pale;
3. the detected motions (fused, ``part == "body"``) against the true labels, as two rows
   of bars coloured by motion (a legend names them): a detection that matches no true
   motion (IoU >= 0.5, one to one) is a *false alarm* (red outline, ``x``), a true motion
   that no detection matches a *miss* (hatched); the title gives the event F1.

``t_from`` / ``t_to`` draw a time window only (seconds, as the recording's times); what
falls outside it is left out, so a long take stays readable.

matplotlib is an optional dependency (``pip install 'streamrec[plot]'``); it is imported
only when a plot is drawn, with the Agg canvas and no pyplot state, so plotting works
without a display and does not change the caller's matplotlib backend.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.errors import ConfigError
from streamrec.evaluation.metrics import event_scores, match_events
from streamrec.evaluation.report import run_recognizer
from streamrec.events import Detection, Symbol
from streamrec.kernels import breakpoints as kb
from streamrec.model import Model
from streamrec.recording import Label, Recording
from streamrec.stages.body_frame import BodyFrame
from streamrec.stages.segmenter import Segmenter

MISSING_MATPLOTLIB = "streamrec plot needs matplotlib: pip install 'streamrec[plot]'"


def _matplotlib() -> tuple[Any, Any]:
    """``(Figure, FigureCanvasAgg)``, or the :class:`ConfigError` that says how to get them."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ConfigError(MISSING_MATPLOTLIB) from exc
    return Figure, FigureCanvasAgg


def _patch(**kwargs: Any) -> Any:
    """A legend entry (matplotlib's ``Patch``, imported when drawing)."""
    from matplotlib.patches import Patch

    return Patch(**kwargs)


def default_part(model: Model) -> str:
    """The part with the most reference patterns (the first such in ``model.parts``)."""
    counts = {p: 0 for p in model.parts}
    for r in model.per_part.references:
        if r.part in counts:
            counts[r.part] += 1
    return max(model.parts, key=lambda p: counts[p])


def plot_recording(
    model: Model,
    recording: Recording,
    labels: Sequence[Label],
    out_path: str | os.PathLike[str],
    *,
    part: str | None = None,
    mode: str | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
) -> Path:
    """Draw ``recording`` as the model sees it (module docstring) into the PNG ``out_path``.

    ``part`` is the body part of the speed panel (default :func:`default_part`); it must be
    one of ``model.parts``. ``mode`` overrides the model's spotting mode. Returns the path.
    """
    fig = draw(model, recording, labels, part=part, mode=mode, t_from=t_from, t_to=t_to)
    out = Path(out_path)
    fig.savefig(out, format="png")
    return out


def draw(
    model: Model,
    recording: Recording,
    labels: Sequence[Label],
    *,
    part: str | None = None,
    mode: str | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
) -> Any:
    """The matplotlib ``Figure`` that :func:`plot_recording` writes."""
    figure_cls, canvas_cls = _matplotlib()
    if part is None:
        part = default_part(model)
    if part not in model.parts:
        raise ConfigError(f"part {part!r} is not one of the model's parts {list(model.parts)}")
    rec = recording
    lo = float(rec.times[0]) if rec.n_frames else 0.0
    hi = float(rec.times[-1]) if rec.n_frames else 1.0
    lo = lo if t_from is None else float(t_from)
    hi = hi if t_to is None else float(t_to)
    if not hi > lo:
        raise ConfigError(f"the time window is empty: from {lo:g} s to {hi:g} s")
    if rec.markers != model.markers:
        if rec.missing(model.markers):
            raise ConfigError(
                f"recording {rec.name!r} lacks the model's markers {rec.why_missing(model.markers)}"
            )
        rec = rec.select(model.markers)

    # the part's trajectory in the body frame, and the breakpoints the segmenter confirms
    sk = model.skeleton_map()
    if sk is not None and not sk.identity:
        rec = Recording(sk.apply(rec.positions), rec.times, sk.outputs, rec.fps, "m", rec.name)
    bf = BodyFrame(model.canonical, model.parts, model.fps, model.body_frame)
    feats = bf.update_block(rec.positions, rec.times)
    seg = Segmenter(model.parts, model.fps, model.segmenter, keep_breakpoints=True)
    seg.update_block(feats, rec.times)
    seg.flush()
    k = model.parts.index(part)
    speed = _speed(feats[:, k, :], rec.times, model.segmenter.frames(model.fps)["h"])
    bps = [b for b in seg.breakpoints if b.part == part]

    events = run_recognizer(model, rec, mode=mode)
    symbols = [e for e in events if isinstance(e, Symbol)]
    body = [e for e in events if isinstance(e, Detection) and e.part == "body"]
    scores = event_scores(body, labels) if labels else None
    matched = match_events(body, labels)
    found = {id(m.detection) for m in matched}
    hit = {id(m.label) for m in matched}

    def inside(t0: float, t1: float) -> bool:
        return t1 >= lo and t0 <= hi

    px_per_s = 14 * 100 * 0.86 / (hi - lo)  # (the axes' width in pixels, per second)

    names = sorted({lab.label for lab in labels} | {d.label for d in body})
    n_parts = len(model.parts)
    shown = sorted(
        {lab.label for lab in labels if inside(lab.start, lab.end)}
        | {d.label for d in body if inside(d.start, d.end)}
    )
    legend_cols = LEGEND_COLUMNS
    legend_rows = -(-(len(shown) + 2) // legend_cols)  # (the motions, false alarm, missed)
    legend_h = 0.2 * legend_rows + 0.15  # inches under the time axis
    height = 4.0 + 0.32 * n_parts + 1.6 + legend_h
    fig = figure_cls(figsize=(14, height), dpi=100)
    canvas_cls(fig)
    grid = fig.add_gridspec(3, 1, height_ratios=[3.0, 0.4 * n_parts + 0.4, 1.4], hspace=0.12)
    ax_v = fig.add_subplot(grid[0])
    ax_s = fig.add_subplot(grid[1], sharex=ax_v)
    ax_d = fig.add_subplot(grid[2], sharex=ax_v)

    # 1. speed and breakpoints
    ax_v.plot(rec.times, speed, color="0.2", lw=0.8, label=f"{part} speed")
    v_min = model.segmenter.v_min
    ax_v.axhline(v_min, color="tab:orange", lw=0.8, ls="--", label=f"v_min {v_min:g} m/s")
    soft = [b for b in bps if b.kind & kb.SOFT]
    hard = [b for b in bps if not b.kind & kb.SOFT]
    for group, colour, what in ((soft, "tab:blue", "speed change"), (hard, "tab:red", "run/rest")):
        if group:
            t = np.array([b.time for b in group])
            ax_v.vlines(
                t,
                0,
                1,
                transform=ax_v.get_xaxis_transform(),
                colors=colour,
                lw=0.6,
                alpha=0.6,
                label=f"breakpoint ({what}): {len(group)}",
            )
    ax_v.set_ylabel("speed (m/s)")
    title = f"{rec.name or 'recording'}: {part} in the body frame, {len(bps)} breakpoints"
    if scores is not None:
        title += (
            f"; motions: event F1 {scores['event_f1']:.2f} (P {scores['event_precision']:.2f}, "
            f"R {scores['event_recall']:.2f}; {scores['n_matched']} of {scores['n_labels']} "
            f"found, {len(body) - len(matched)} false alarms)"
        )
    ax_v.set_title(title, fontsize=9)
    ax_v.legend(loc="upper right", fontsize=7, ncol=2)
    ax_v.tick_params(labelbottom=False)

    # 2. symbol strings per part
    cmap = _colours(20)
    for row, p in enumerate(model.parts):
        y = n_parts - 1 - row
        mine = [s for s in symbols if s.part == p and inside(s.start, s.end)]
        for s in mine:
            colour = cmap[s.symbol % len(cmap)]
            width = max(s.end - s.start, 1.0 / model.fps)
            ax_s.broken_barh(
                [(s.start, width)],
                (y + 0.1, 0.8),
                facecolors=colour,
                edgecolors="0.3",
                linewidth=0.3,
                alpha=0.35 if s.rest else 0.9,
            )
            if width * px_per_s >= 7 * len(str(s.symbol)) + 4:  # legible: the number fits
                ax_s.text(
                    s.start + width / 2,
                    y + 0.5,
                    str(s.symbol),
                    ha="center",
                    va="center",
                    fontsize=6,
                    clip_on=True,
                )
    ax_s.set_yticks([n_parts - 1 - i + 0.5 for i in range(n_parts)])
    ax_s.set_yticklabels(list(model.parts), fontsize=7)
    ax_s.set_ylim(0, n_parts)
    ax_s.set_ylabel("symbols")
    ax_s.tick_params(labelbottom=False)

    # 3. detected motions against the truth: false alarms outlined red, misses hatched
    label_colour = dict(zip(names, label_colours(len(names)), strict=True))
    rows = (
        (1, [(d.label, d.start, d.end, id(d) not in found and bool(labels)) for d in body]),
        (0, [(lab.label, lab.start, lab.end, id(lab) not in hit) for lab in labels]),
    )
    for y, spans in rows:
        for name, t0, t1, wrong in spans:
            if not inside(t0, t1):
                continue
            width = max(t1 - t0, 1.0 / model.fps)
            ax_d.broken_barh(
                [(t0, width)],
                (y + 0.1, 0.8),
                facecolors=label_colour[name],
                edgecolors="red" if wrong and y == 1 else "0.2",
                linewidth=1.6 if wrong and y == 1 else 0.4,
                hatch="////" if wrong and y == 0 else None,
                alpha=0.5 if wrong and y == 0 else 1.0,
            )
            text = ("x " if wrong and y == 1 else "") + name
            if width * px_per_s >= 6 * len(text):  # legible; else the legend names it
                ax_d.text(t0 + width / 2, y + 0.5, text, ha="center", va="center",
                          fontsize=6, clip_on=True)  # fmt: skip
    n_fa = len(body) - len(matched) if labels else 0
    ax_d.set_yticks([1.5, 0.5])
    ax_d.set_yticklabels(
        [
            f"detected ({len(body)}, {n_fa} false)",
            f"true ({len(labels)}, {len(labels) - len(matched)} missed)",
        ],
        fontsize=7,
    )
    ax_d.set_ylim(0, 2)
    ax_d.set_xlabel("time (s)")
    ax_d.set_xlim(lo, hi)
    handles = [_patch(facecolor=label_colour[n], edgecolor="0.2", label=n) for n in shown]
    handles += [
        _patch(facecolor="white", edgecolor="red", linewidth=1.6, label="false alarm"),
        _patch(facecolor="white", edgecolor="0.2", hatch="////", label="missed"),
    ]
    # every motion shown, in rows under the time axis (a column beside it was cut off)
    ax_d.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0),
                bbox_transform=fig.transFigure, ncol=legend_cols, fontsize=7, frameon=False,
                borderaxespad=0.3)  # fmt: skip
    bottom = (legend_h + 0.45) / height
    fig.subplots_adjust(left=0.11, right=0.97, top=1 - 0.2 / height, bottom=bottom)
    return fig


def _speed(positions: np.ndarray, times: np.ndarray, h: int) -> np.ndarray:
    """Speed (m/s) of an ``(n, 3)`` trajectory as the segmenter sees it: a centred moving
    average of half width ``h`` frames, then central differences (one-sided at the ends).
    NaN where a sample in the window is missing."""
    n = positions.shape[0]
    if n < 2:
        return np.zeros(n)
    if h > 0:
        kernel = np.ones(2 * h + 1)
        pad = np.pad(positions, ((h, h), (0, 0)), mode="edge")
        smooth = np.stack(
            [np.convolve(pad[:, k], kernel, mode="valid") / kernel.size for k in range(3)], 1
        )
    else:
        smooth = positions
    vel = np.gradient(smooth, times, axis=0)
    return np.asarray(np.linalg.norm(vel, axis=1))


#: Columns of the motions' legend.
LEGEND_COLUMNS = 8


def label_colours(n: int) -> list[Any]:
    """``n`` colours, all different: tab20's (dark shades first), then tab20b's and
    tab20c's, then evenly spaced hues for more than 60 labels."""
    from matplotlib import colormaps

    out: list[Any] = []
    for name in ("tab20", "tab20b", "tab20c"):
        cmap = colormaps[name]
        out += [cmap(i) for i in (*range(0, cmap.N, 2), *range(1, cmap.N, 2))]
    out = list(dict.fromkeys(out))  # (should the maps share a colour)
    if n > len(out):
        hsv = colormaps["hsv"]
        out += [hsv(i / (n - len(out) + 1)) for i in range(n - len(out))]
    return out[:n]


def _colours(n: int) -> list[Any]:
    """``n`` colours from matplotlib's tab20 map, dark shades first so that neighbouring
    symbols (0, 1, 2, ...) do not get the two shades of one hue."""
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    order = [*range(0, cmap.N, 2), *range(1, cmap.N, 2)]
    return [cmap(order[i % len(order)]) for i in range(n)]


__all__ = ["MISSING_MATPLOTLIB", "default_part", "plot_recording"]
