"""Helpers for tests and examples: seeded synthetic motion that needs no files, and a
sink that keeps what it is sent (:class:`ListSink`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamrec.recording import Recording


def random_motion(
    seed: int,
    n_frames: int = 1200,
    n_parts: int = 3,
    fps: float = 120.0,
    *,
    noise: float = 0.001,
    gaps: bool = True,
    jitter_times: bool = False,
) -> Recording:
    """Strokes between random targets with rests, marker noise, tremor and gaps.

    Not a body: a quick, varied signal for exercising the segmenter's corner cases
    (rests, reversals, vibration, short and long gaps, irregular frame times).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    times = np.arange(n_frames) * dt
    if jitter_times:
        steps = np.full(n_frames, dt)
        steps[rng.random(n_frames) < 0.05] *= 2.0  # skipped frames, as Kinect trackers do
        times = np.concatenate([[0.0], np.cumsum(steps[1:])])
    pos = np.zeros((n_frames, n_parts, 3))
    for p in range(n_parts):
        t = 0
        here = rng.uniform(-0.5, 0.5, 3)
        while t < n_frames:
            dur = int(rng.integers(int(0.2 * fps), int(1.2 * fps)))
            end = min(n_frames, t + dur)
            if rng.random() < 0.3:
                pos[t:end, p] = here  # rest
            else:
                target = here + rng.uniform(-0.4, 0.4, 3)
                u = np.linspace(0.0, 1.0, end - t)
                ease = 10 * u**3 - 15 * u**4 + 6 * u**5  # minimum-jerk profile
                pos[t:end, p] = here + ease[:, None] * (target - here)
                here = target
            t = end
        tremor = 0.002 * np.sin(2 * np.pi * 9.0 * times + rng.uniform(0, 6.3))
        pos[:, p, 0] += tremor
    pos += rng.normal(0.0, noise, pos.shape)
    if gaps:
        for p in range(n_parts):
            for _ in range(3):
                a = int(rng.integers(0, n_frames))
                length = int(rng.choice([2, 5, 15, int(0.6 * fps)]))
                pos[a : a + length, p] = np.nan
    markers = tuple(f"m{p}" for p in range(n_parts))
    return Recording(pos, times, markers, fps, name=f"random_motion_{seed}")


class ListSink:
    """A sink (``send(event, session)``, ``aclose()``) that keeps every ``(session,
    event)``: for tests and for embedding, where the events are wanted as a list."""

    def __init__(self) -> None:
        self.items: list[tuple[str, Any]] = []
        self.closed = False

    async def send(self, event: Any, session: str = "default") -> None:
        self.items.append((session, event))

    async def aclose(self) -> None:
        self.closed = True

    def events(self, session: str | None = None) -> list[Any]:
        return [e for s, e in self.items if session is None or s == session]
