"""Events as JSON lines: one ``to_json()`` object per line, flushed line by line."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Collection
from pathlib import Path
from typing import Any, TextIO

from streamrec.errors import StreamrecError
from streamrec.live.sinks.base import Event, Sink, event_json

__all__ = ["JsonlSink", "SessionJsonlSink"]


class JsonlSink(Sink):
    """Write each event's JSON object on its own line to ``path`` (``"-"``: stdout).

    Each line is flushed as it is written, so a reader (``tail -f``, a pipe) sees events
    as they are decided. The file is truncated on open unless ``append``; stdout is
    flushed but not closed. ``symbol_names`` names the symbols of Symbol events;
    ``events`` the kinds to write (default: every kind).
    """

    def __init__(
        self,
        path: str | os.PathLike[str] = "-",
        *,
        append: bool = False,
        symbol_names: dict[int, str] | None = None,
        events: Collection[str] | None = None,
    ) -> None:
        super().__init__(events)
        self.path = path
        self.append = append
        self.symbol_names = symbol_names
        self._fh: TextIO | None = None

    def __repr__(self) -> str:
        return f"JsonlSink({str(self.path)!r})"

    async def _open(self) -> None:
        if str(self.path) == "-":
            self._fh = sys.stdout
            return
        try:
            # kept open across sends, closed by aclose()
            self._fh = Path(self.path).open("a" if self.append else "w", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise StreamrecError(f"{self.path}: cannot write: {exc.strerror or exc}") from exc

    async def _send(self, event: Event, session: str) -> None:
        assert self._fh is not None
        self._fh.write(json.dumps(self._line(event, session)) + "\n")
        self._fh.flush()

    def _line(self, event: Event, session: str) -> dict[str, Any]:
        return event_json(event, self.symbol_names)

    async def _close(self) -> None:
        fh, self._fh = self._fh, None
        if fh is None:
            return
        if fh is sys.stdout or str(self.path) == "-":
            fh.flush()
        else:
            fh.close()


class SessionJsonlSink(JsonlSink):
    """:class:`~streamrec.live.sinks.JsonlSink` whose lines carry the event's ``"session"``."""

    def _line(self, event: Event, session: str) -> dict[str, Any]:
        obj = event_json(event, self.symbol_names)
        obj["session"] = session
        return obj
