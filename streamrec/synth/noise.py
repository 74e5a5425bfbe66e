"""What an optical capture system adds to true marker positions: jitter, tremor, gaps, drops."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from streamrec.errors import ConfigError
from streamrec.synth.body import MARKER_INDEX, MARKERS

#: How often each marker is occluded relative to the average (hands vanish behind the body,
#: feet behind each other; the head top is seen by every camera).
OCCLUSION_PRONENESS: dict[str, float] = {
    **dict.fromkeys(MARKERS, 0.6),
    **dict.fromkeys(("l_hand", "r_hand", "l_wrist", "r_wrist"), 2.0),
    **dict.fromkeys(("l_heel", "r_heel", "l_toe", "r_toe", "chest"), 1.5),
    **dict.fromkeys(("l_elbow", "r_elbow", "l_hip", "r_hip"), 1.0),
    "head_top": 0.3,
}


@dataclass(frozen=True)
class NoiseOptions:
    """Sensor effects; every one is off at zero.

    ``noise_mm``: gaussian jitter per coordinate. ``tremor_mm``: typical amplitude of the
    physiological hand tremor (``tremor_hz``) on hand (full) and wrist (60 %) markers.
    ``gaps_per_minute``: occlusions per marker and minute on average; a fraction
    ``long_gap_fraction`` of them last ``long_gap_s``, the rest ``short_gap_s`` (NaN runs).
    ``drop_rate``: fraction of frames the tracker skips (their times are simply missing).
    """

    noise_mm: float = 1.5
    tremor_mm: float = 2.0
    tremor_hz: tuple[float, float] = (8.0, 12.0)
    gaps_per_minute: float = 1.0
    long_gap_fraction: float = 0.08
    short_gap_s: tuple[float, float] = (0.02, 0.2)
    long_gap_s: tuple[float, float] = (0.5, 1.5)
    drop_rate: float = 0.001

    def __post_init__(self) -> None:
        for name in ("noise_mm", "tremor_mm", "gaps_per_minute", "drop_rate"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"NoiseOptions.{name} must be >= 0, got {value}")
        if not 0 <= self.long_gap_fraction <= 1:
            raise ConfigError(f"NoiseOptions.long_gap_fraction must be in [0, 1]: {self}")
        if self.drop_rate >= 0.5:
            raise ConfigError(f"NoiseOptions.drop_rate must be < 0.5, got {self.drop_rate}")
        for name in ("tremor_hz", "short_gap_s", "long_gap_s"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"NoiseOptions.{name} must be (low, high) with 0 < low <= high")

    @classmethod
    def off(cls) -> NoiseOptions:
        """Clean data: no sensor effect at all."""
        return cls(noise_mm=0.0, tremor_mm=0.0, gaps_per_minute=0.0, drop_rate=0.0)

    def scaled(self, factor: float) -> NoiseOptions:
        """Every effect's strength (jitter, tremor, gap and drop rates) times ``factor``."""
        return replace(
            self,
            noise_mm=self.noise_mm * factor,
            tremor_mm=self.tremor_mm * factor,
            gaps_per_minute=self.gaps_per_minute * factor,
            drop_rate=min(self.drop_rate * factor, 0.49),
        )


def _tremor(rng: np.random.Generator, times: np.ndarray, opts: NoiseOptions) -> np.ndarray:
    """Tremor displacement ``(T, 3)`` of one hand, metres: a wandering 8-12 Hz ellipse."""
    f0 = rng.uniform(*opts.tremor_hz)
    drift_hz, drift = rng.uniform(0.03, 0.1), rng.uniform(0.2, 0.6)
    phase = (
        2
        * np.pi
        * (f0 * times + drift / (2 * np.pi * drift_hz) * np.sin(2 * np.pi * drift_hz * times))
    )
    env_hz = rng.uniform(0.1, 0.4)
    envelope = 0.65 + 0.35 * np.sin(2 * np.pi * env_hz * times + rng.uniform(0, 2 * np.pi))
    amp = opts.tremor_mm * 1e-3 * rng.uniform(0.5, 1.5)
    u, v = np.linalg.qr(rng.normal(size=(3, 2)))[0].T
    ellipse = np.cos(phase)[:, None] * u + 0.5 * np.sin(phase)[:, None] * v
    return amp * envelope[:, None] * ellipse


def _gaps(rng: np.random.Generator, n: int, fps: float, opts: NoiseOptions) -> np.ndarray:
    """Boolean ``(T, 24)``: True where a marker is occluded."""
    hidden = np.zeros((n, len(MARKERS)), dtype=bool)
    minutes = n / fps / 60.0
    for k, name in enumerate(MARKERS):
        count = rng.poisson(opts.gaps_per_minute * OCCLUSION_PRONENESS[name] * minutes)
        starts = rng.integers(0, n, size=count)
        long = rng.random(count) < opts.long_gap_fraction
        lo, hi = np.log(opts.short_gap_s[0]), np.log(opts.short_gap_s[1])
        seconds = np.where(long, rng.uniform(*opts.long_gap_s, size=count),
                           np.exp(rng.uniform(lo, hi, size=count)))  # fmt: skip
        for s, d in zip(starts, np.maximum(1, np.round(seconds * fps).astype(int)), strict=True):
            hidden[s : s + d, k] = True
    return hidden


def apply_noise(
    positions: np.ndarray,
    times: np.ndarray,
    fps: float,
    opts: NoiseOptions,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Clean ``(T, 24, 3)`` positions -> what the tracker reports: ``(positions, times)``.

    Each effect draws from its own child generator, so switching one off leaves the others
    unchanged. Dropped frames are removed (first and last frames are always kept).
    """
    seeds = rng.spawn(4)
    pos = np.array(positions, dtype=np.float64, copy=True)
    n = pos.shape[0]
    if opts.tremor_mm > 0:
        for side, gen in zip("lr", seeds[0].spawn(2), strict=True):
            shake = _tremor(gen, times, opts)
            pos[:, MARKER_INDEX[f"{side}_hand"]] += shake
            pos[:, MARKER_INDEX[f"{side}_wrist"]] += 0.6 * shake
    if opts.noise_mm > 0:
        sigma = opts.noise_mm * 1e-3 * seeds[1].uniform(0.7, 1.3, size=(1, len(MARKERS), 1))
        pos += sigma * seeds[1].normal(size=pos.shape)
    if opts.gaps_per_minute > 0:
        pos[_gaps(seeds[2], n, fps, opts)] = np.nan
    keep = np.ones(n, dtype=bool)
    if opts.drop_rate > 0 and n > 2:
        # Drops come in short bursts of 1-3 frames.
        burst = 1 + (3.0 * np.asarray(seeds[3].random(n))).astype(np.int64)
        starts = np.flatnonzero(seeds[3].random(n) < opts.drop_rate / 2.0)
        for s in starts.tolist():
            keep[s : s + int(burst[s])] = False
        keep[0] = keep[-1] = True
    return pos[keep], np.asarray(times)[keep]
