"""DTW between 3-D segments: options, invariances, and a nearest-neighbour index.

With every option off, :func:`dtw` is the paper's DTW (formulas 1-4, ALGORITHM.md §2)::

    d(i, j) = ||a_i - b_j||_2,   δ(i, j) = d(i, j) + min(δ(i-1, j), δ(i-1, j-1), δ(i, j-1))

and the distance is ``δ(M, N)``. The kernels are in :mod:`streamrec.kernels.dtw`; this module
checks and converts inputs and applies the switchable extensions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from streamrec.errors import ConfigError, InputError
from streamrec.kernels import dtw as _k

__all__ = ["DtwOptions", "SegmentIndex", "dtw", "lower_bound", "prepare"]


@dataclass(frozen=True)
class DtwOptions:
    """How two segments are compared. All off (the default) is the paper's DTW.

    ``translate``: re-base each segment to start at the origin (translation invariance).
    ``band``: Sakoe-Chiba half-width in frames, measured along the longer segment around
    the corner-to-corner diagonal (``None``: no band; see :mod:`streamrec.kernels.dtw`).
    ``normalize``: divide ``δ(M, N)`` by ``M + N`` so one threshold fits short and long
    segments.
    """

    translate: bool = False
    band: int | None = None
    normalize: bool = False

    def __post_init__(self) -> None:
        for name in ("translate", "normalize"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ConfigError(
                    f"DtwOptions.{name} must be a bool, got {value!r} ({type(value).__name__})"
                )
        band = self.band
        if band is not None:
            if isinstance(band, bool | np.bool_) or not isinstance(band, int | np.integer):
                raise ConfigError(
                    f"DtwOptions.band must be None or an int >= 0 (frames), got {band!r} "
                    f"({type(band).__name__})"
                )
            if band < 0:
                raise ConfigError(
                    f"DtwOptions.band must be None (no band) or >= 0 frames, got {band}"
                )

    @property
    def kernel_band(self) -> int:
        """The band as the kernels take it (``-1`` for none)."""
        return -1 if self.band is None else int(self.band)


def _as_segment(segment: object, what: str) -> np.ndarray:
    """``segment`` as a C-contiguous float64 ``(n, 3)`` array, or a clear error."""
    try:
        arr = np.asarray(segment, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be an (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{what} must have shape (n, 3) (frames, xyz), got shape {arr.shape}")
    if arr.shape[0] < 1:
        raise InputError(f"{what} must have at least 1 frame, got 0")
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise InputError(
            f"{what} must be finite: {bad} of {arr.shape[0]} frames hold NaN or inf "
            "(fill or drop occluded frames first)"
        )
    return np.ascontiguousarray(arr)


def _check_options(options: object) -> DtwOptions:
    if not isinstance(options, DtwOptions):
        raise ConfigError(f"options must be a DtwOptions, got {type(options).__name__}")
    return options


def prepare(
    segment: np.ndarray,
    options: DtwOptions = DtwOptions(),
    *,
    origin: np.ndarray | None = None,
    scale: float = 1.0,
) -> np.ndarray:
    """Apply the invariances to a segment; returns a new C-contiguous ``(n, 3)`` float64 array.

    Body-size invariance: ``(x - origin) / scale`` with ``origin`` a root marker position
    (``(3,)``, or ``(n, 3)`` one per frame) and ``scale`` a measured limb length. Translation
    invariance (``options.translate``): then subtract the first frame, so the segment starts
    at the origin.
    """
    options = _check_options(options)
    out = np.array(_as_segment(segment, "segment"), dtype=np.float64, order="C", copy=True)
    if origin is not None:
        org = np.asarray(origin, dtype=np.float64)
        if org.shape not in ((3,), out.shape):
            raise InputError(
                f"origin must have shape (3,) or {out.shape} (one root position per frame), "
                f"got shape {org.shape}"
            )
        if not np.isfinite(org).all():
            raise InputError("origin must be finite, got NaN or inf")
        out -= org
    scale_f = float(scale)
    if not (np.isfinite(scale_f) and scale_f > 0.0):
        raise ConfigError(f"scale must be a finite length > 0 (metres), got {scale!r}")
    if scale_f != 1.0:
        out /= scale_f
    if options.translate:
        out -= out[0].copy()
    return out


def dtw(a: np.ndarray, b: np.ndarray, options: DtwOptions = DtwOptions()) -> float:
    """DTW distance between two ``(n, 3)`` segments (formulas 1-4 with ``options``)."""
    options = _check_options(options)
    pa = prepare(a, options) if options.translate else _as_segment(a, "a")
    pb = prepare(b, options) if options.translate else _as_segment(b, "b")
    d = float(_k.dtw_distance(pa, pb, options.kernel_band, np.inf))
    if options.normalize:
        d /= pa.shape[0] + pb.shape[0]
    return d


def lower_bound(a: np.ndarray, b: np.ndarray, options: DtwOptions = DtwOptions()) -> float:
    """A lower bound of :func:`dtw` with the same options (LB_Keogh with LB_Kim endpoints,
    both directions, per-row band envelope); O(M + N) without band."""
    options = _check_options(options)
    pa = prepare(a, options) if options.translate else _as_segment(a, "a")
    pb = prepare(b, options) if options.translate else _as_segment(b, "b")
    lb = float(_k.lb_dtw(pa, pb, options.kernel_band))
    if options.normalize:
        lb /= pa.shape[0] + pb.shape[0]
    return lb


class SegmentIndex:
    """Prepared candidate segments packed in one array, searched by 1-NN DTW.

    ``add`` prepares a segment with the index's options (plus an optional ``origin`` /
    ``scale`` for body-size invariance) and returns its index, counting from 0. ``nearest``
    prepares the query the same way and returns ``(index, distance)`` of the nearest
    candidate; ties go to the lowest index. ``exact_search="pruned"`` (lower bounds and early
    abandoning) and ``"brute"`` always give the same answer.
    """

    def __init__(self, options: DtwOptions = DtwOptions()) -> None:
        self._options = _check_options(options)
        self._data = np.empty((256, 3), dtype=np.float64)
        self._offsets = np.zeros(17, dtype=np.int64)
        self._box_lo = np.empty((16, 3), dtype=np.float64)
        self._box_hi = np.empty((16, 3), dtype=np.float64)
        self._count = 0
        self._stats = np.zeros(3, dtype=np.int64)
        self._longest = 1
        self._views: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        # scratch for the search, grown in nearest() with the candidates and the query
        self._keys, self._order, self._row, self._tail, self._groups = _k.nn_workspace(
            self._offsets[:1], 1
        )

    @property
    def options(self) -> DtwOptions:
        return self._options

    @property
    def last_search_stats(self) -> dict[str, int]:
        """Work done by the last pruned search: DTWs started, abandoned, skipped."""
        started, abandoned, skipped = (int(x) for x in self._stats)
        return {"started": started, "abandoned": abandoned, "skipped": skipped}

    def __len__(self) -> int:
        return self._count

    def __repr__(self) -> str:
        return f"SegmentIndex({self._options!r}, segments={self._count})"

    def add(
        self, segment: np.ndarray, *, origin: np.ndarray | None = None, scale: float = 1.0
    ) -> int:
        """Prepare and store ``segment``; returns its index."""
        seg = prepare(segment, self._options, origin=origin, scale=scale)
        k = self._count
        start = int(self._offsets[k])
        end = start + seg.shape[0]
        if end > self._data.shape[0]:
            grown = np.empty((max(end, 2 * self._data.shape[0]), 3), dtype=np.float64)
            grown[:start] = self._data[:start]
            self._data = grown
        if k + 1 >= self._box_lo.shape[0]:
            cap = 2 * self._box_lo.shape[0]
            self._box_lo = np.resize(self._box_lo, (cap, 3))
            self._box_hi = np.resize(self._box_hi, (cap, 3))
            self._offsets = np.resize(self._offsets, cap + 1)
        self._data[start:end] = seg
        self._offsets[k + 1] = end
        _k.bounding_box(seg, self._box_lo[k], self._box_hi[k])
        self._count = k + 1
        self._longest = max(self._longest, seg.shape[0])
        self._views = None
        return k

    def segment(self, index: int) -> np.ndarray:
        """The stored (prepared) segment ``index``, as a read-only view."""
        if not 0 <= index < self._count:
            raise IndexError(f"segment index {index} out of range for {self._count} segments")
        view = self._data[self._offsets[index] : self._offsets[index + 1]]
        view.flags.writeable = False
        return view

    def nearest(
        self,
        query: np.ndarray,
        *,
        origin: np.ndarray | None = None,
        scale: float = 1.0,
        exact_search: Literal["pruned", "brute"] = "pruned",
    ) -> tuple[int, float]:
        """Index and distance of the candidate nearest to ``query`` (ties: lowest index)."""
        if exact_search not in ("pruned", "brute"):
            raise ConfigError(f"exact_search must be 'pruned' or 'brute', got {exact_search!r}")
        if self._count == 0:
            raise InputError("SegmentIndex is empty: add() at least one segment before nearest()")
        if origin is None and scale == 1.0 and not self._options.translate:
            q = _as_segment(query, "query")  # nothing to apply: searched as it is, not copied
        else:
            q = prepare(query, self._options, origin=origin, scale=scale)
        k = self._count
        if self._views is None:  # the packed candidates, sliced once per change
            self._views = (
                self._data[: self._offsets[k]],
                self._offsets[: k + 1],
                self._box_lo[:k],
                self._box_hi[:k],
            )
        data, offsets, box_lo, box_hi = self._views
        band = self._options.kernel_band
        normalize = self._options.normalize
        if self._keys.shape[0] < k:  # scratch for the search, grown with headroom
            self._keys = np.empty(2 * k)
            self._order = np.empty(2 * k, dtype=np.int64)
        if self._row.shape[0] < self._longest:
            self._row = np.empty(self._longest)
        if self._tail.shape[0] < q.shape[0]:
            self._tail = np.empty(q.shape[0])
        if exact_search == "brute":
            idx, dist = _k.nn_brute(q, data, offsets, band, normalize, self._row)
        else:
            idx, dist = _k.nn_pruned(
                q,
                data,
                offsets,
                box_lo,
                box_hi,
                band,
                normalize,
                self._keys,
                self._order,
                self._row,
                self._tail,
                self._groups,
                self._stats,
            )
        return int(idx), float(dist)
