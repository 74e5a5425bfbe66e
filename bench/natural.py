"""Natural streams built from real clips: no rest between motions, untaught movement in
between, and a large vocabulary of free-form motions by other people (issue 27).

* :func:`moving_part`: a clip cut to the frames where the body moves: from the first to
  the last frame at which the fastest joint, relative to the first joint (the hip
  centre of Kinect skeletons), moves at :data:`CUT_SPEED` or faster, positions averaged
  over :data:`CUT_SMOOTH_S` first (Kinect jitter alone stays under it).
* :func:`chain`: clips cut so, joined by :data:`BLEND_S` blends (every joint interpolated
  linearly from one clip's last frame to the next one's first), nobody ever standing
  still; each clip's truth is its cut span.
* Kinder-Gator (``kindergator_adults``): :func:`load_kindergator`, one trial per file,
  intense forms ("... as fast as you can") labelled as their base motion (51 labels).
* :func:`on_spot`: a Kinect clip of one capture (its joints in another's order, at another
  rate) put where a clip of another starts, so that clips of two datasets chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from robustness import resampled

from streamrec.formats.datasets import kindergator_info, read_kindergator
from streamrec.recording import Label, Recording

CUT_SPEED = 0.4  # m/s
CUT_SMOOTH_S = 0.2
BLEND_S = 0.1

#: (label, person, order, recording)
Trial = tuple[str, int, int, Recording]


def fastest_speed(rec: Recording, smooth_s: float = CUT_SMOOTH_S) -> np.ndarray:
    """Per frame, the speed (m/s) of the fastest joint relative to the first joint, its
    positions averaged over ``smooth_s`` (NaN joints held at their last position)."""
    p = rec.positions - rec.positions[:, :1]
    flat = p.reshape(len(p), -1).copy()
    for j in range(flat.shape[1]):  # missing: the last known value (else the first)
        col = flat[:, j]
        bad = np.isnan(col)
        if bad.all():
            col[:] = 0.0
        elif bad.any():
            idx = np.where(~bad, np.arange(len(col)), 0)
            np.maximum.accumulate(idx, out=idx)
            col[:] = col[idx]
            first = np.flatnonzero(~bad)[0]
            col[:first] = col[first]
    n = max(1, round(smooth_s * rec.fps))
    pad = np.pad(flat, ((n // 2, n - 1 - n // 2), (0, 0)), mode="edge")
    kernel = np.ones(n) / n
    smooth = np.stack([np.convolve(pad[:, j], kernel, mode="valid")
                       for j in range(flat.shape[1])], axis=1)  # fmt: skip
    if len(rec.times) < 2:
        return np.zeros(len(rec.times))
    v = np.gradient(smooth.reshape(p.shape), rec.times, axis=0)
    return np.linalg.norm(v, axis=2).max(axis=1)


def moving_part(rec: Recording, speed: float = CUT_SPEED) -> tuple[int, int]:
    """The first and last frame of ``rec`` at which the body moves (module docstring);
    the whole clip where it never does."""
    idx = np.flatnonzero(fastest_speed(rec) >= speed)
    if idx.size < 2:
        return 0, len(rec.times) - 1
    return int(idx[0]), int(idx[-1])


def chain(
    clips: Sequence[tuple[str, Recording]],
    name: str,
    blend_s: float = BLEND_S,
    cut: bool = True,
) -> tuple[Recording, list[Label]]:
    """One stream of the ``(label, clip)`` pairs in the order given, each cut to its
    moving part (``cut``) and joined to the next by a ``blend_s`` blend; times at the
    first clip's rate from 0; missing joints filled from the clip's nearest frame."""
    fps = clips[0][1].fps
    n_blend = round(blend_s * fps)
    pieces: list[np.ndarray] = []
    labels: list[Label] = []
    t = 0
    for label, rec in clips:
        a, b = moving_part(rec) if cut else (0, len(rec.times) - 1)
        pos = _filled(rec.positions[a : b + 1])
        if pieces:
            last = pieces[-1][-1]
            w = np.linspace(0, 1, n_blend + 2)[1:-1, None, None]
            pieces.append((1 - w) * last[None] + w * pos[0][None])
            t += n_blend
        pieces.append(pos)
        labels.append(Label(label, t / fps, (t + len(pos) - 1) / fps))
        t += len(pos)
    positions = np.concatenate(pieces)
    times = np.arange(len(positions)) / fps
    return Recording(positions, times, clips[0][1].markers, fps, "m", name), labels


def _filled(pos: np.ndarray) -> np.ndarray:
    """``pos`` with each missing joint taken from the nearest frame that has it (0 where
    none does): a joined stream has no gaps to confuse the blends."""
    out = pos.copy()
    for j in range(out.shape[1]):
        bad = np.isnan(out[:, j, 0])
        if not bad.any():
            continue
        good = np.flatnonzero(~bad)
        if good.size == 0:
            out[:, j] = 0.0
            continue
        nearest = good[np.clip(np.searchsorted(good, np.arange(len(out))), 0, good.size - 1)]
        out[bad, j] = out[nearest[bad], j]
    return out


def load_kindergator(data: Path) -> list[Trial]:
    """Every trial of ``data / "kindergator_adults"``: ``(label, person, order, recording)``."""
    folder = data / "kindergator_adults"
    out = []
    for f in sorted(folder.glob("POSE-*.csv")):
        label, person, order = kindergator_info(f)
        out.append((label, person, order, read_kindergator(f)))
    return out


Take = tuple[Recording, list[Label]]


def person_streams(trials: Sequence[Trial], cut: bool = True) -> list[Take]:
    """Per person, their trials joined in the order performed (:func:`chain`)."""
    out = []
    for person in sorted({t[1] for t in trials}):
        mine = sorted((t for t in trials if t[1] == person), key=lambda t: t[2])
        out.append(chain([(t[0], t[3]) for t in mine], f"kindergator_p{person}", cut=cut))
    return out


def trial_take(trial: Trial, cut: bool = True) -> tuple[Recording, list[Label]]:
    """A trial as a training take: its label over its moving part (``cut``) or all of it."""
    label, _, _, rec = trial
    a, b = moving_part(rec) if cut else (0, len(rec.times) - 1)
    return rec, [Label(label, float(rec.times[a]), float(rec.times[b]))]


#: Where :func:`on_spot` puts a clip's root (hip centre) at its first frame, metres.
SPOT = (0.0, 0.0, 3.0)


def on_spot(rec: Recording, markers: Sequence[str], fps: float) -> Recording:
    """``rec`` with its joints in ``markers``' order (:meth:`Recording.select`), resampled to
    ``fps`` (:func:`robustness.resampled`), moved so that its root (``HipCenter``) starts at
    :data:`SPOT`: a clip of one capture, ready to chain with another's (the body frame
    removes the place; the blends then do not jump across a room)."""
    out = resampled(rec.select(markers), 1.0, fps / rec.fps)
    root = out.positions[:, list(markers).index("HipCenter")]
    start = root[0] if np.all(np.isfinite(root[0])) else np.nanmean(root, axis=0)
    pos = out.positions - (start - np.array(SPOT))
    return Recording(pos, out.times, out.markers, out.fps, out.units, out.name)
