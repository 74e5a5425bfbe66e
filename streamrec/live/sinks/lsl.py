"""Events out as a Lab Streaming Layer marker stream (``lsl:NAME``; needs ``pip install
pylsl``), the way a lab records them beside EEG and eye tracking (LabRecorder keeps
every stream of the network in one XDF file on one clock).

The outlet is an irregular-rate stream of one string channel, type ``Markers`` (as
LabRecorder and the LSL apps expect of event markers), named ``NAME``: each event is one
sample, its JSON object with ``"session"`` (the sink's other outputs carry the same
objects), stamped with the LSL clock when it is sent, that is when the motion was
decided. The event's own ``start`` / ``end`` are on the stream's clock, which for an
``lsl://`` source is the LSL clock too.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Collection
from typing import Any

from streamrec.errors import SinkError
from streamrec.live.sinks.base import Event, Sink, event_json

__all__ = ["LslSink"]


class LslSink(Sink):
    """Events as samples of the LSL marker stream ``name`` (``stream_type``, default
    ``Markers``); ``source_id`` lets a recorder pick the stream up again after a
    restart (default: a new one per sink)."""

    def __init__(
        self,
        name: str,
        *,
        stream_type: str = "Markers",
        source_id: str | None = None,
        symbol_names: dict[int, str] | None = None,
        events: Collection[str] | None = None,
    ) -> None:
        super().__init__(events)
        if not name:
            raise SinkError("an LSL sink needs a stream name (lsl:NAME)")
        self.name = name
        self.stream_type = stream_type
        self.source_id = source_id or f"streamrec-{uuid.uuid4().hex[:12]}"
        self.symbol_names = symbol_names
        self._outlet: Any = None
        self._clock: Any = None

    def __repr__(self) -> str:
        return f"LslSink({self.name!r})"

    async def _open(self) -> None:
        try:
            import pylsl
        except ImportError as exc:
            raise SinkError("an lsl: sink needs pylsl: pip install 'streamrec[lsl]'") from exc
        info = pylsl.StreamInfo(
            self.name, self.stream_type, 1, pylsl.IRREGULAR_RATE, "string", self.source_id
        )
        info.desc().append_child_value("manufacturer", "streamrec")
        self._outlet = pylsl.StreamOutlet(info)
        self._clock = pylsl.local_clock

    async def _send(self, event: Event, session: str) -> None:
        obj = event_json(event, self.symbol_names) | {"session": session}
        self._outlet.push_sample([json.dumps(obj)], self._clock())

    async def _close(self) -> None:
        self._outlet = None  # (pylsl closes the outlet when it is collected)
