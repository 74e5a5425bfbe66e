"""What every sink shares: ``send(event)``, ``aclose()``, async context manager, stats.

Events are :class:`~streamrec.events.Detection`, :class:`~streamrec.events.Symbol`, any
other object with a ``to_json()`` method (``Segment``), or a plain ``dict`` that is
already the JSON object (it must have a ``"type"``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import asdict, dataclass
from typing import Any

from streamrec.errors import ConfigError, InputError, StreamrecError
from streamrec.events import Cancel, Candidate, Detection, Symbol
from streamrec.live.lifecycle import Lifecycle

__all__ = ["EVENT_KINDS", "Event", "Sink", "SinkStats", "check_events", "event_json", "kind_of"]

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


#: The kinds of event a recognizer emits, as ``events=`` names them.
EVENT_KINDS = ("motion", "segment", "candidate", "cancel")


def check_events(events: object, what: str = "sink") -> frozenset[str] | None:
    """The event kinds a sink is told to send (``None``: every kind), checked."""
    if events is None:
        return None
    kinds = frozenset(events) if isinstance(events, Collection) and not isinstance(
        events, str) else None  # fmt: skip
    if not kinds or not kinds <= set(EVENT_KINDS):
        raise ConfigError(f"{what} events must be some of {EVENT_KINDS}, got {events!r}")
    return kinds


def kind_of(event: object) -> str:
    """``"motion"``, ``"segment"``, ``"candidate"``, ``"cancel"`` or a dict event's type."""
    if isinstance(event, Detection):
        return "motion"
    if isinstance(event, Symbol):
        return "segment"
    if isinstance(event, Candidate):
        return "candidate"
    if isinstance(event, Cancel):
        return "cancel"
    return str(event_json(event)["type"])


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
    ``events``: the kinds of event to send (:data:`EVENT_KINDS`; ``None``: every kind);
    an event of another kind is left out and counted in ``stats.skipped`` (a dict event
    of a kind not among them always goes).
    """

    def __init__(self, events: Collection[str] | None = None) -> None:
        self._stats = SinkStats()
        self._opened = False
        self._closed = False
        self.events = check_events(events, type(self).__name__)

    def wants(self, kind: str) -> bool:
        """Whether events of ``kind`` are sent (the pipeline makes no segments that no
        sink wants)."""
        return self.events is None or kind in self.events

    def _left_out(self, event: object) -> bool:
        """Whether ``event`` is of a kind this sink is not to send (then counted)."""
        if self.events is None:
            return False
        try:
            kind = kind_of(event)
        except InputError:  # (not an event: sending it fails, and is counted there)
            return False
        if kind in self.events or kind not in EVENT_KINDS:
            return False
        self._stats.skipped += 1
        return True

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
        if self._left_out(event):
            return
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
