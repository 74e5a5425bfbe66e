"""Frames from a recording, paced like the live capture it came from.

:class:`ReplaySource` is a source like the network ones (async context manager, async
iterator of :class:`~streamrec.events.Frame`, ``stats``, ``close()``) that reads a
:class:`~streamrec.recording.Recording`. It is pulled rather than queued: each frame is
produced when the consumer asks for it, no earlier than its due time, so a slow consumer
delays the replay but never loses a frame.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from collections.abc import Sequence
from typing import Self

from streamrec.errors import ConfigError, SourceError, StreamrecError
from streamrec.events import Frame
from streamrec.formats import read_recording
from streamrec.live.codecs.osc import DEFAULT_SESSION
from streamrec.live.lifecycle import Lifecycle
from streamrec.live.sources.stats import SourceStats
from streamrec.recording import Label, Recording

__all__ = ["ReplaySource"]

log = logging.getLogger(__name__)


class ReplaySource(Lifecycle):
    """Replay ``recording`` (a :class:`Recording` or a path :func:`read_recording` reads).

    Frames carry the recording's own times and frame indices, session ``session``; frame
    ``i`` is due ``(times[i] - times[0]) / rate`` seconds after the first one is taken
    (``rate=None``: as fast as the consumer takes them). With ``loop=True`` the recording
    starts over forever, its times shifted by the duration plus one frame period
    (``1 / fps``) each pass so they keep increasing, frame numbers continuing. ``markers``
    selects and orders the markers (the model's marker order); default: all of them.
    """

    def __init__(
        self,
        recording: Recording | str | os.PathLike[str],
        rate: float | None = 1.0,
        session: str = DEFAULT_SESSION,
        loop: bool = False,
        *,
        markers: Sequence[str] | None = None,
        labels: Sequence[Label] | None = None,
    ) -> None:
        if rate is not None and not (isinstance(rate, int | float) and math.isfinite(rate)):
            raise ConfigError(f"rate must be a positive number or None, got {rate!r}")
        if rate is not None and rate <= 0:
            raise ConfigError(f"rate must be positive (None = as fast as possible), got {rate!r}")
        if not isinstance(session, str) or not session:
            raise ConfigError(f"session must be a non-empty string, got {session!r}")
        rec = recording if isinstance(recording, Recording) else read_recording(recording)
        if markers is not None:
            rec = rec.select(markers)
        self.recording = rec
        #: the file's labels (its sidecar), where it has them: the live view shows them
        self.labels: list[Label] = (
            list(labels) if labels is not None
            else [] if isinstance(recording, Recording) else sidecar_labels(recording)
        )  # fmt: skip
        self.rate = rate
        self.session = session
        self.loop = loop
        self._stats = SourceStats()
        self._index = 0
        self._start: float | None = None
        self._closed = False
        self._waiter: asyncio.Future[None] | None = None
        self._period = rec.duration + 1.0 / rec.fps

    @property
    def markers(self) -> tuple[str, ...]:
        return self.recording.markers

    @property
    def period(self) -> float:
        """Seconds one pass shifts the times by, with ``loop`` (duration plus a frame)."""
        return self._period

    @property
    def stats(self) -> SourceStats:
        return self._stats

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def position(self) -> tuple[int, int]:
        """``(pass, frame index within the recording)`` of the next frame."""
        n = max(self.recording.n_frames, 1)
        return divmod(self._index, n)

    def __repr__(self) -> str:
        return (
            f"ReplaySource({self.recording.name or 'recording'!r}, rate={self.rate}, "
            f"session={self.session!r}, loop={self.loop})"
        )

    async def start(self) -> None:
        if self._closed:
            raise SourceError("ReplaySource: closed; a source can be started only once")

    async def close(self) -> None:
        """End the stream: the iteration stops (a frame being waited for is not yielded)."""
        self._closed = True
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def __aiter__(self) -> Self:
        return self

    async def __anext__(self) -> Frame:
        rec = self.recording
        n = rec.n_frames
        if self._closed or n == 0 or (self._index >= n and not self.loop):
            raise StopAsyncIteration
        cycle, i = divmod(self._index, n)
        t = float(rec.times[i]) + cycle * self._period
        loop = asyncio.get_running_loop()
        if self._start is None:
            self._start = loop.time()
        if self.rate is not None:
            delay = self._start + (t - float(rec.times[0])) / self.rate - loop.time()
            if delay > 0:
                await self._sleep(loop, delay)
            else:
                await asyncio.sleep(0)
        else:
            await asyncio.sleep(0)  # let the rest of the program run between frames
        if self._closed:
            raise StopAsyncIteration
        self._index += 1
        self._stats.received += 1
        self._stats.accepted += 1
        pos = rec.positions[i].copy()  # the recording's arrays are read-only
        return Frame(self.session, t, pos, self._index - 1, time.perf_counter())

    async def _sleep(self, loop: asyncio.AbstractEventLoop, delay: float) -> None:
        waiter: asyncio.Future[None] = loop.create_future()
        handle = loop.call_later(delay, _wake, waiter)
        self._waiter = waiter
        try:
            await waiter
        finally:
            handle.cancel()
            self._waiter = None


def _wake(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)


def sidecar_labels(path: str | os.PathLike[str]) -> list[Label]:
    """The labels beside the recording at ``path``, or none."""
    from streamrec.formats import read_sidecar_labels

    try:
        return read_sidecar_labels(path)
    except StreamrecError:  # (none, or one that does not read: the replay goes on)
        return []
