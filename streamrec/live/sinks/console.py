"""A sink for a terminal: each whole-body motion as one line (``streamrec demo``)."""

from __future__ import annotations

from typing import TextIO

from streamrec.events import Detection
from streamrec.live.codecs.osc import DEFAULT_SESSION
from streamrec.live.sinks.base import Event

__all__ = ["PrintSink"]


class PrintSink:
    """Prints each whole-body motion as ``label  start-end s  score x`` and keeps it."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.detections: list[Detection] = []

    async def send(self, event: Event, session: str = DEFAULT_SESSION) -> None:
        if isinstance(event, Detection) and event.part == "body":
            self.detections.append(event)
            print(
                f"  {event.label:<16} {event.start:7.2f}-{event.end:7.2f} s  "
                f"score {event.score:.2f}",
                file=self.out,
                flush=True,
            )

    async def aclose(self) -> None:
        pass
