"""Online breakpoint segmentation per body part: frames in, segments out.

The method is stated exactly in ``docs/SEGMENTATION.md``; the work is done by the numba
kernel :mod:`streamrec.kernels.breakpoints`. :class:`Segmenter` is a stage in the sense
of the style guide: ``update`` / ``update_block`` return the segments confirmed by the
frames given, ``flush`` ends the stream, ``reset`` starts again. Feeding a recording frame
by frame gives exactly what one ``update_block`` call on all of it gives.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from itertools import pairwise

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.events import Breakpoint, Segment
from streamrec.kernels import breakpoints as kb
from streamrec.kernels.segment_ops import any_infinite
from streamrec.limits import SMALL_BLOCK
from streamrec.recording import Recording


@dataclass(frozen=True)
class SegmenterOptions:
    """Thresholds of the breakpoint detector, in seconds and SI units (see the table in
    ``docs/SEGMENTATION.md``); they are turned into frames with the nominal frame rate."""

    smooth_s: float = 0.05
    v_min: float = 0.10
    var_min: float = 1e-5
    min_gap_s: float = 0.08
    rest_s: float = 0.25
    max_gap_s: float = 0.2
    max_segment_s: float = 5.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ConfigError(
                    f"segmenter option {name} must be a finite number >= 0, got {value!r}"
                )
        for name in ("v_min", "rest_s", "max_segment_s", "min_gap_s"):
            if getattr(self, name) <= 0:
                raise ConfigError(
                    f"segmenter option {name} must be > 0, got {getattr(self, name)!r}"
                )
        if self.max_segment_s <= self.rest_s:
            raise ConfigError(
                f"segmenter option max_segment_s ({self.max_segment_s}) must exceed rest_s "
                f"({self.rest_s})"
            )

    def frames(self, fps: float) -> dict[str, int]:
        """The frame counts these options mean at ``fps``."""
        if not (math.isfinite(fps) and fps > 0):
            raise ConfigError(f"frame rate must be a positive number, got {fps!r}")
        rest = max(2, round(self.rest_s * fps))
        return {
            "h": max(0, round(self.smooth_s * fps)),
            "rest_frames": rest,
            "min_gap": max(1, round(self.min_gap_s * fps)),
            "max_gap": max(0, round(self.max_gap_s * fps)),
            "max_segment": max(rest + 1, round(self.max_segment_s * fps)),
        }

    def kernel_params(self, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """Integer and float parameter arrays for the kernel."""
        fr = self.frames(fps)
        ip = np.zeros(kb.N_IPARAMS, np.int64)
        ip[kb.IP_H] = fr["h"]
        ip[kb.IP_REST] = fr["rest_frames"]
        ip[kb.IP_MINGAP] = fr["min_gap"]
        ip[kb.IP_MAXGAP] = fr["max_gap"]
        ip[kb.IP_MAXSEG] = fr["max_segment"]
        ip[kb.IP_RING] = kb.ring_size(fr["h"], fr["rest_frames"], fr["max_gap"])
        fp = np.zeros(kb.N_FPARAMS, np.float64)
        fp[kb.FP_VMIN] = self.v_min
        fp[kb.FP_VARMIN] = self.var_min
        # half a nominal frame of slack: a gap of exactly max_gap_s must not depend on rounding
        fp[kb.FP_MAXGAP_S] = self.max_gap_s + 0.5 / fps
        return ip, fp

    def min_latency_frames(self, fps: float) -> int:
        """Frames from a frame's arrival until the per-axis stage has judged it."""
        fr = self.frames(fps)
        return fr["h"] + 1 + fr["rest_frames"] - 1


class Segmenter:
    """Breakpoints and segments of the markers ``parts`` (default: all) of a stream.

    ``markers`` names the columns of the frames that will be fed; ``fps`` is the nominal
    frame rate the options are converted with. Set ``keep_breakpoints`` to collect every
    confirmed :class:`Breakpoint` in :attr:`breakpoints` (for evaluation and latency).
    """

    def __init__(
        self,
        markers: Sequence[str],
        fps: float,
        options: SegmenterOptions | None = None,
        parts: Sequence[str] | None = None,
        *,
        keep_breakpoints: bool = False,
    ) -> None:
        self.markers = tuple(markers)
        self.fps = float(fps)
        self.options = options if options is not None else SegmenterOptions()
        self.parts = tuple(parts) if parts is not None else self.markers
        self.keep_breakpoints = keep_breakpoints
        missing = [p for p in self.parts if p not in self.markers]
        if missing:
            raise ConfigError(
                f"body parts {missing} are not among the markers {list(self.markers)}"
            )
        if not self.parts:
            raise ConfigError("no body parts to segment")
        self._cols = np.array([self.markers.index(p) for p in self.parts], dtype=np.intp)
        self._all_cols = self._cols.tolist() == list(range(len(self.markers)))
        self._iparams, self._fparams = self.options.kernel_params(self.fps)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next frame starts a new stream."""
        n = len(self.parts)
        self._state = kb.new_state(n, self._iparams)
        self._out = np.empty((kb.out_rows_needed(n, self._iparams) + (1 << 15), 4), np.int64)
        self._hist_pos = np.empty((1024, n, 3), np.float64)
        self._hist_t = np.empty(1024, np.float64)
        self._hist0 = 0  # stream frame of history row 0
        self._n_frames = 0
        self._last_time = -math.inf
        self._last_bp: list[Breakpoint | None] = [None] * n
        self._in_rest = [False] * n
        self._flushed = False
        self.breakpoints: list[Breakpoint] = []

    @property
    def n_frames(self) -> int:
        """Frames fed since the last reset."""
        return self._n_frames

    def update(self, positions: np.ndarray, time: float) -> list[Segment]:
        """Feed one frame: ``positions`` ``(n_markers, 3)`` metres (NaN = missing)."""
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (len(self.markers), 3):
            raise InputError(
                f"frame has shape {pos.shape}, expected ({len(self.markers)}, 3) for markers "
                f"{list(self.markers)}"
            )
        return self.update_block(pos[None], np.array([time], dtype=np.float64))

    def update_block(
        self, positions: np.ndarray, times: np.ndarray, *, checked: bool = False
    ) -> list[Segment]:
        """Feed frames ``positions`` ``(n, n_markers, 3)`` at ``times`` ``(n,)`` seconds.
        ``checked=True``: the caller checked them (the recognizer's entry does, once for
        every stage): float64 positions, finite, at writable float64 times that increase
        from the last frame's."""
        if checked:
            return self._update(positions, times)
        pos = np.asarray(positions, dtype=np.float64)
        t = np.array(times, dtype=np.float64)  # a writable copy: one kernel signature
        self._check_block(pos, t)
        return self._update(pos, t)

    def _update(self, pos: np.ndarray, t: np.ndarray) -> list[Segment]:
        if t.size == 0:
            return []
        parts = np.ascontiguousarray(pos if self._all_cols else pos[:, self._cols, :])
        self._append_history(parts, t)
        self._n_frames += t.size
        segments: list[Segment] = []
        done = 0
        while done < t.size:
            used, rows = kb.segment_frames(
                parts[done:], t[done:], self._iparams, self._fparams, *self._state, self._out
            )
            self._collect(rows, segments)
            done += used
        self._last_time = float(t[-1])
        return segments

    def flush(self) -> list[Segment]:
        """End of stream: confirm what is pending. A second flush returns nothing."""
        if self._flushed:
            return []
        self._flushed = True
        rows = kb.segment_flush(self._iparams, self._fparams, *self._state, self._out)
        segments: list[Segment] = []
        self._collect(rows, segments)
        return segments

    def _check_block(self, pos: np.ndarray, t: np.ndarray) -> None:
        if self._flushed:
            raise InputError("segmenter was flushed; call reset() before feeding a new stream")
        if pos.ndim != 3 or pos.shape[1:] != (len(self.markers), 3):
            raise InputError(f"frames have shape {pos.shape}, expected (n, {len(self.markers)}, 3)")
        if t.shape != (pos.shape[0],):
            raise InputError(f"{pos.shape[0]} frames but times has shape {t.shape}")
        if t.size == 0:
            return
        first = float(t[0])
        if t.size <= SMALL_BLOCK:  # (live frames: Python floats cost less than numpy's calls)
            xs = t.tolist()
            finite = all(math.isfinite(x) for x in xs)
            rising = all(b > a for a, b in pairwise(xs))
        else:
            finite = bool(np.all(np.isfinite(t)))
            rising = not np.any(np.diff(t) <= 0)
        if not finite:
            raise InputError("frame times must be finite numbers")
        if first <= self._last_time or not rising:
            raise InputError(
                f"frame times must increase (last time {self._last_time:.6f} s, "
                f"got {first:.6f} s ...)"
            )
        if any_infinite(pos.reshape(-1)):
            raise InputError("frame positions contain infinity")

    def _append_history(self, parts: np.ndarray, t: np.ndarray) -> None:
        used = self._n_frames - self._hist0
        need = used + t.size
        if need > self._hist_t.size:
            keep_from = self._oldest_needed()
            drop = keep_from - self._hist0
            if drop > 0:
                self._hist_pos[: used - drop] = self._hist_pos[drop:used]
                self._hist_t[: used - drop] = self._hist_t[drop:used]
                self._hist0 = keep_from
                used -= drop
                need = used + t.size
            if need > self._hist_t.size:
                size = max(need, 2 * self._hist_t.size)
                grown_p = np.empty((size, *self._hist_pos.shape[1:]), np.float64)
                grown_t = np.empty(size, np.float64)
                grown_p[:used] = self._hist_pos[:used]
                grown_t[:used] = self._hist_t[:used]
                self._hist_pos, self._hist_t = grown_p, grown_t
        self._hist_pos[used:need] = parts
        self._hist_t[used:need] = t

    def _oldest_needed(self) -> int:
        """First stream frame a future segment can still start at."""
        istate = self._state[1]
        oldest = self._n_frames
        for p in range(len(self.parts)):
            if istate[p, kb.S_RUN] == 1:
                last = istate[p, kb.S_LASTKEPT]
                oldest = min(oldest, int(last if last >= 0 else istate[p, kb.S_R0]))
        # the valid samples before a gap that a segment start may sit in
        return max(self._hist0, oldest - int(self._iparams[kb.IP_MAXGAP]) - 1)

    def _collect(self, rows: int, segments: list[Segment]) -> None:
        for part, frame, kind, decided in self._out[:rows].tolist():
            bp = Breakpoint(
                self.parts[part], frame, float(self._hist_t[frame - self._hist0]), kind, decided
            )
            if self.keep_breakpoints:
                self.breakpoints.append(bp)
            prev = self._last_bp[part]
            if prev is not None and not prev.kind & kb.RUN_END:
                segments.append(self._segment(part, prev, bp))
            if kind & kb.REST_ON:
                self._in_rest[part] = True
            elif kind & (kb.REST_OFF | kb.RUN_END | kb.RUN_START):
                self._in_rest[part] = False
            self._last_bp[part] = bp

    def _segment(self, part: int, a: Breakpoint, b: Breakpoint) -> Segment:
        lo, hi = a.frame - self._hist0, b.frame - self._hist0 + 1
        times = self._hist_t[lo:hi].copy()
        positions = self._hist_pos[lo:hi, part]
        if not np.isfinite(positions).all():
            # A breakpoint may sit inside a short filled gap: fill with the valid samples
            # around the segment, which the history still holds.
            pad = int(self._iparams[kb.IP_MAXGAP]) + 1
            used = self._n_frames - self._hist0
            c0, c1 = max(0, lo - pad), min(used, hi + pad)
            wide = fill_gaps(self._hist_pos[c0:c1, part], self._hist_t[c0:c1])
            positions = wide[lo - c0 : hi - c0]
        else:
            positions = positions.copy()
        return Segment(
            self.parts[part],
            a.frame,
            b.frame,
            a.time,
            b.time,
            positions,
            times,
            self._in_rest[part],
            b.decided_frame,
            b.kind,
        )


def fill_gaps(positions: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Copy of ``positions`` ``(n, 3)`` with missing rows interpolated linearly in time.

    Segments only ever hold short gaps (long ones end a run), and both ends are valid.
    """
    out = np.array(positions, dtype=np.float64)
    missing = ~np.all(np.isfinite(out), axis=1)
    if missing.any():
        ok = ~missing
        for k in range(3):
            out[missing, k] = np.interp(times[missing], times[ok], out[ok, k])
    return out


def segment_recording(
    recording: Recording,
    options: SegmenterOptions | None = None,
    parts: Sequence[str] | None = None,
) -> list[Segment]:
    """All segments of ``recording`` in one call (same result as streaming it)."""
    seg = Segmenter(recording.markers, recording.fps, options, parts)
    out = seg.update_block(recording.positions, recording.times)
    out.extend(seg.flush())
    return out
