"""What every sink shares: ``send(event)``, ``aclose()``, async context manager, stats.

Events are :class:`~streamrec.events.Detection`, :class:`~streamrec.events.Symbol`, any
other object with a ``to_json()`` method (``Segment``), or a plain ``dict`` that is
already the JSON object (it must have a ``"type"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from streamrec.errors import InputError, StreamrecError
from streamrec.events import Detection, Symbol
from streamrec.live.lifecycle import Lifecycle

__all__ = ["Event", "Sink", "SinkStats", "event_json"]

Event = Detection | Symbol | Mapping[str, Any]


@dataclass
class SinkStats:
    """What a sink did with the events it was given.

    ``sent``: events written, or handed to the network (MQTT: acknowledged by the
    broker); ``failed``: sends that errored; ``dropped``: refused because the sink's own
    queue was full; ``unsent``: accepted but never acknowledged (still queued when the
    sink closed); ``network_errors``: errors the network reported for datagrams already
    sent (UDP: ICMP "port unreachable", nobody listening). :attr:`undelivered` sums them.
    ``skipped``: events of a kind the sink was told not to send (not a loss).
    """

    sent: int = 0
    failed: int = 0
    dropped: int = 0
    unsent: int = 0
    network_errors: int = 0
    skipped: int = 0

    @property
    def undelivered(self) -> int:
        """Events given to the sink that did not (or may not) reach their receiver."""
        return self.failed + self.dropped + self.unsent + self.network_errors

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def event_json(event: object, names: dict[int, str] | None = None) -> dict[str, Any]:
    """The JSON object of ``event`` (``names`` maps symbol indices to names for Symbols)."""
    if isinstance(event, Symbol):
        return event.to_json(names)
    if isinstance(event, Mapping):
        if not isinstance(event.get("type"), str):
            raise InputError(f"a dict event needs a string 'type', got {dict(event)!r}")
        return dict(event)
    to_json = getattr(event, "to_json", None)
    if callable(to_json):
        obj = to_json()
        if isinstance(obj, dict):
            return obj
    raise InputError(
        f"cannot send {type(event).__name__}: expected Detection, Symbol, an event with "
        "to_json() or a dict"
    )


class Sink(Lifecycle):
    """Base class: subclasses implement :meth:`_open`, :meth:`_send` and :meth:`_close`.

    ``send`` opens the sink on first use if ``async with`` / :meth:`open` was not used;
    sending after :meth:`aclose` raises :class:`~streamrec.errors.StreamrecError`.
    """

    def __init__(self) -> None:
        self._stats = SinkStats()
        self._opened = False
        self._closed = False

    @property
    def stats(self) -> SinkStats:
        return self._stats

    @property
    def closed(self) -> bool:
        return self._closed

    async def open(self) -> None:
        if self._closed:
            raise StreamrecError(f"{type(self).__name__}: closed")
        if not self._opened:
            await self._open()
            self._opened = True

    async def send(self, event: Event, session: str = "default") -> None:
        """Write / send one event of ``session`` (the one interface of every sink; a sink
        that has no use for the session ignores it)."""
        if self._closed:
            raise StreamrecError(f"{type(self).__name__}: closed; send() after aclose()")
        if not self._opened:
            await self.open()
        try:
            await self._send(event, session)
        except Exception:
            self._stats.failed += 1
            raise
        self._stats.sent += 1

    async def aclose(self) -> None:
        """Flush and release; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._opened:
            await self._close()

    async def start(self) -> None:
        """:meth:`open` (the name every source and sink shares: :class:`Lifecycle`)."""
        await self.open()

    async def close(self) -> None:
        """:meth:`aclose`."""
        await self.aclose()

    async def _open(self) -> None:
        """Acquire the file / socket."""

    async def _send(self, event: Event, session: str) -> None:
        raise NotImplementedError

    async def _close(self) -> None:
        """Release it."""
