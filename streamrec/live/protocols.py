"""What :func:`~streamrec.live.pipeline.run_pipeline` needs of a source and of a sink
(:class:`FrameSource`, :class:`EventSink`)."""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable
from typing import Any, Protocol

from streamrec.events import Frame
from streamrec.live.sources.stats import SourceStats

__all__ = ["EventSink", "FrameSource"]


class FrameSource(Protocol):
    """What :func:`run_pipeline` needs of a source (each of :mod:`streamrec.live.sources`)."""

    @property
    def stats(self) -> SourceStats: ...

    def __aiter__(self) -> AsyncIterator[Frame]: ...

    async def close(self) -> None: ...


class EventSink(Protocol):
    """What :func:`run_pipeline` needs of a sink: ``send(event, session)`` and ``aclose()``
    (every sink of :mod:`streamrec.live.sinks`). A sink of your own whose ``send`` takes
    the event alone is given the event alone."""

    def send(self, event: Any, session: str, /) -> Awaitable[None]: ...

    async def aclose(self) -> None: ...
