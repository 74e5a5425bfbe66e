"""Primitive motions: DTW nearest-neighbour clusters of segments, and symbols for new ones.

ALGORITHM.md section 3 (paper section 4). Per body part, a :class:`Codebook` takes
training segments in order and puts each in the cluster of its nearest clustered segment
if that is within ``theta``, else opens a new cluster; every cluster is a primitive
motion with a symbol (its number). A new segment gets the symbol of the cluster holding
its nearest member (1-NN over members, not over centres).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from streamrec.errors import ConfigError, InputError, ModelError
from streamrec.events import Segment, Symbol
from streamrec.kernels.segment_ops import max_extent, resample_into
from streamrec.stages.distance import DtwOptions, SegmentIndex


@dataclass(frozen=True)
class SymbolizerOptions:
    """``theta``: cluster radius, in the units of the DTW distance (with ``normalize``,
    about half the mean distance in metres between aligned points); ``dtw``: how segments
    are compared; ``max_members``: members kept per cluster for nearest-neighbour search
    (the first ones; ``0`` keeps all, as the paper does); ``still_m``: a segment that
    moves less than this (largest extent on any axis, metres) or lies inside a rest is
    *still* (``Symbol.rest``), which the spotter may leave out (``0``: only rests);
    ``points``: every segment is resampled to this many points, evenly in time, before
    DTW (segments are smooth, and 16 points make a DTW ~20x cheaper than 70 frames;
    ``0`` keeps every frame, as the paper does)."""

    theta: float = 0.03
    dtw: DtwOptions = field(default_factory=lambda: DtwOptions(normalize=True))
    max_members: int = 0
    still_m: float = 0.03
    points: int = 16

    def __post_init__(self) -> None:
        if not (
            isinstance(self.theta, int | float) and np.isfinite(self.theta) and self.theta >= 0
        ):
            raise ConfigError(f"symbolizer theta must be a number >= 0, got {self.theta!r}")
        if not isinstance(self.dtw, DtwOptions):
            raise ConfigError(f"symbolizer dtw must be DtwOptions, got {type(self.dtw).__name__}")
        if not (isinstance(self.max_members, int) and self.max_members >= 0):
            raise ConfigError(f"max_members must be an int >= 0, got {self.max_members!r}")
        if not (isinstance(self.still_m, int | float) and self.still_m >= 0):
            raise ConfigError(f"symbolizer still_m must be a number >= 0, got {self.still_m!r}")
        if not (isinstance(self.points, int) and (self.points == 0 or self.points >= 2)):
            raise ConfigError(f"symbolizer points must be 0 or an int >= 2, got {self.points!r}")


def resample(positions: np.ndarray, points: int) -> np.ndarray:
    """``positions`` ``(n, 3)`` at ``points`` instants evenly spaced over the segment
    (linear interpolation between frames); ``points == 0`` returns them unchanged."""
    n = positions.shape[0]
    if points == 0 or n == points:
        return positions
    out = np.empty((points, 3))
    resample_into(np.ascontiguousarray(positions, dtype=np.float64), out)
    return out


def is_still(segment: Segment, still_m: float) -> bool:
    """Whether ``segment`` is inside a rest or moves less than ``still_m`` on every axis."""
    if segment.rest:
        return True
    return bool(max_extent(np.ascontiguousarray(segment.positions, dtype=np.float64)) < still_m)


class Codebook:
    """The primitive motions of one body part."""

    def __init__(self, part: str, options: SymbolizerOptions | None = None) -> None:
        self.part = part
        self.options = options if options is not None else SymbolizerOptions()
        self._index = SegmentIndex(self.options.dtw)
        self._cluster: list[int] = []
        self._sizes: list[int] = []

    @property
    def n_clusters(self) -> int:
        return len(self._sizes)

    @property
    def n_members(self) -> int:
        return len(self._cluster)

    @property
    def cluster_sizes(self) -> list[int]:
        return list(self._sizes)

    def learn(self, positions: np.ndarray) -> int:
        """Cluster one training segment; returns its symbol."""
        positions = resample(positions, self.options.points)
        if self._cluster:
            idx, dist = self._index.nearest(positions)
            if dist <= self.options.theta:
                symbol = self._cluster[idx]
                self._sizes[symbol] += 1
                cap = self.options.max_members
                if not cap or self._sizes[symbol] <= cap:
                    self._add(positions, symbol)
                return symbol
        symbol = len(self._sizes)
        self._sizes.append(1)
        self._add(positions, symbol)
        return symbol

    def _add(self, positions: np.ndarray, symbol: int) -> None:
        self._index.add(positions)
        self._cluster.append(symbol)

    def symbolize(self, positions: np.ndarray, exact_search: str = "pruned") -> tuple[int, float]:
        """Symbol of the cluster holding the member nearest to ``positions``, and the distance."""
        if not self._cluster:
            raise ConfigError(f"codebook of {self.part!r} is empty: train it first")
        positions = resample(positions, self.options.points)
        idx, dist = self._index.nearest(positions, exact_search=exact_search)  # type: ignore[arg-type]
        return self._cluster[idx], dist

    # --- plain arrays for the model file -------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        n = self.n_members
        segs = [np.asarray(self._index.segment(i)) for i in range(n)]
        offsets = np.zeros(n + 1, np.int64)
        offsets[1:] = np.cumsum([s.shape[0] for s in segs])
        data = np.concatenate(segs) if segs else np.zeros((0, 3))
        return {
            "data": data,
            "offsets": offsets,
            "cluster": np.array(self._cluster, np.int64),
            "sizes": np.array(self._sizes, np.int64),
        }

    @classmethod
    def from_arrays(
        cls, part: str, arrays: Mapping[str, np.ndarray], options: SymbolizerOptions
    ) -> Codebook:
        book = cls(part, options)
        data, offsets = arrays["data"], arrays["offsets"]
        cluster, sizes = arrays["cluster"], arrays["sizes"]
        if cluster.ndim != 1 or sizes.ndim != 1 or offsets.shape != (len(cluster) + 1,):
            raise ModelError(
                f"codebook {part!r}: {len(cluster)} members but {offsets.shape[0]} offsets"
            )
        if data.ndim != 2 or data.shape[1] != 3 or not np.all(np.isfinite(data)):
            raise ModelError(f"codebook {part!r}: member data of shape {data.shape}, want (N, 3)")
        if len(offsets) and (offsets[0] != 0 or offsets[-1] != len(data)):
            raise ModelError(f"codebook {part!r}: offsets do not span its {len(data)} points")
        if np.any(np.diff(offsets) < 1):
            raise ModelError(f"codebook {part!r}: a member with no points (offsets not increasing)")
        if len(cluster) and (cluster.min() < 0 or cluster.max() >= len(sizes)):
            raise ModelError(f"codebook {part!r}: member symbols outside 0..{len(sizes) - 1}")
        if np.any(sizes < 0):
            raise ModelError(f"codebook {part!r}: negative cluster sizes")
        for i, symbol in enumerate(arrays["cluster"].tolist()):
            book._index.add(np.ascontiguousarray(data[offsets[i] : offsets[i + 1]]))
            book._cluster.append(int(symbol))
        book._sizes = [int(x) for x in arrays["sizes"]]
        return book


class Symbolizer:
    """Stage: segments in, symbols out (one per segment), by the part's codebook.

    With ``spread``, a live frame makes at most one nearest-neighbour search (a frame that
    closes the segments of several parts would otherwise search for each): the segments
    wait in order, and each symbol is decided at the first frame from its segment's on
    that has no search yet (its ``decided_frame``), in one block as frame by frame.
    Without, it keeps no state between segments."""

    def __init__(
        self, codebooks: Mapping[str, Codebook], still_m: float = 0.0, *, spread: bool = False
    ) -> None:
        self.codebooks = dict(codebooks)
        self.still_m = still_m
        self.spread = spread
        self.reset()

    def reset(self) -> None:
        self._waiting: deque[Segment] = deque()
        self._searched = -1  # the frame of the latest search

    def update(self, segment: Segment) -> list[Symbol]:
        """The symbol of ``segment`` (a list of one: the stage contract)."""
        return [self.symbol(segment)]

    def update_block(self, segments: Sequence[Segment], last_frame: int) -> list[Symbol]:
        """The symbols of ``segments`` (in the order decided) and of those waiting, decided
        by stream frame ``last_frame`` (all of them, unless ``spread``)."""
        if not self.spread:
            return [self.symbol(s) for s in segments]
        waiting = self._waiting
        waiting.extend(segments)
        out: list[Symbol] = []
        while waiting:
            at = max(waiting[0].decided_frame, self._searched + 1)
            if at > last_frame:
                break
            out.append(replace(self.symbol(waiting.popleft()), decided_frame=at))
            self._searched = at
        return out

    def flush(self, segments: Sequence[Segment] = (), last_frame: int = -1) -> list[Symbol]:
        """End of stream (its last frame ``last_frame``): the symbols of ``segments`` and
        of those waiting, each decided at its frame, ``last_frame`` at the latest."""
        out = self.update_block(segments, last_frame)
        while self._waiting:
            s = self._waiting.popleft()
            at = max(s.decided_frame, min(self._searched + 1, last_frame))
            out.append(replace(self.symbol(s), decided_frame=at))
            self._searched = at
        return out

    def symbol(self, segment: Segment) -> Symbol:
        """The symbol of ``segment``, by its part's codebook."""
        book = self.codebooks.get(segment.part)
        if book is None:
            raise InputError(
                f"segment of part {segment.part!r}, which has no codebook "
                f"(parts: {sorted(self.codebooks)})"
            )
        symbol, dist = book.symbolize(segment.positions)
        return Symbol(
            segment.part,
            symbol,
            segment.start_frame,
            segment.end_frame,
            segment.start,
            segment.end,
            dist,
            is_still(segment, self.still_m),
            segment.decided_frame,
            segment.end_kind,
        )
