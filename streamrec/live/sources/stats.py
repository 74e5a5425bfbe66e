"""What a source counts: every packet received, and where each went."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

__all__ = ["SourceStats", "accounted"]

#: The counters whose sum, less ``replayed``, is every packet received.
_FATES = ("accepted", "malformed", "oversize", "dropped", "duplicate", "out_of_order",
          "outlier", "ignored", "foreign", "standby", "parts")  # fmt: skip


def accounted(stats: object) -> int:
    """The packets whose fate ``stats`` counts (a :class:`SourceStats`, or a source's own
    counters: those it lacks count 0), to hold against its ``received``."""
    return sum(int(getattr(stats, n, 0)) for n in _FATES) - int(getattr(stats, "replayed", 0))


@dataclass
class SourceStats:
    """Counters of a source; ``received`` = every packet, the others say where it went.

    ``accepted``: frames put on the queue. ``malformed``: packets that are not a frame of
    the expected layout (wrong address, argument count or types, NaN time, garbage, a
    session name that breaks :mod:`streamrec.live.sessions`' rule). ``oversize``: payloads
    longer than the source's ``max_payload``, refused before parsing. ``outlier``: a
    lone frame whose time jumped beyond ``max_gap`` while the session's next frame went on
    from the old clock (a corrupt time, not a new take).
    ``dropped``: frames lost because the queue was full (the consumer is too slow).
    ``duplicate`` / ``out_of_order``: frames whose time equals / precedes the last
    accepted frame of their session. ``ignored``: well-formed packets that carry no frame
    (QTM command responses and events). ``unknown_marker``: marker entries with a name
    the model does not have (counted per entry, the frame itself is kept).
    ``foreign``: frames of sessions another worker of ``streamrec run --workers`` reads
    (skipped before decoding; no loss).
    In a fleet (:mod:`streamrec.live.fleet`): ``standby``: frames of sessions another worker
    reads, kept a while in case this one takes them over; ``replayed``: kept frames put on
    the queue at a takeover (counted in ``accepted`` too); ``taken_over`` / ``released``:
    sessions this worker took from a worker that went / handed to one that came.
    ``takes_ended``: takes the sender said it ended (QTM's ``no_data`` and start / stop
    events; the packets are counted as ``ignored`` too): each is queued as a
    :meth:`~streamrec.events.Frame.take_end` marker.

    ``parts``: packets that are a piece of a frame sent in several (a Kinect bridge's joint
    messages), held until the frame is whole; the packet that completes it is the frame's.

    ``received == accepted + malformed + oversize + dropped + duplicate + out_of_order +
    outlier + ignored + foreign + standby + parts - replayed`` (+1 while a jumped frame
    waits for the next).
    """

    received: int = 0
    accepted: int = 0
    malformed: int = 0
    dropped: int = 0
    unknown_marker: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    ignored: int = 0
    oversize: int = 0
    outlier: int = 0
    takes_ended: int = 0
    foreign: int = 0
    standby: int = 0
    replayed: int = 0
    taken_over: int = 0
    released: int = 0
    parts: int = 0

    @property
    def accounted(self) -> int:
        """The packets whose fate is counted: ``received`` once the source has settled
        (the identity in the class docstring; :func:`accounted`)."""
        return accounted(self)

    @property
    def lost(self) -> int:
        """Frames that arrived but will not be delivered."""
        return (
            self.malformed + self.oversize + self.dropped + self.duplicate + self.out_of_order
            + self.outlier
        )  # fmt: skip

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def copy(self) -> SourceStats:
        return replace(self)
