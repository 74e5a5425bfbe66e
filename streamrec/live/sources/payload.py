"""The base of the sources whose messages carry the JSON or binary frame payloads of
:mod:`streamrec.live.codecs.frames` (MQTT, NATS)."""

from __future__ import annotations

from streamrec.live.codecs.frames import DecodedPayload, FrameDecodeError, decode_payload
from streamrec.live.sources.base import QueueSource
from streamrec.marker_names import MarkerIndex

__all__ = ["PayloadSource"]


class PayloadSource(QueueSource):
    """A queue source whose messages carry :mod:`streamrec.live.codecs.frames` payloads (MQTT,
    NATS): subclasses set ``markers``, ``payload`` (``auto``, ``binary``, ``json``) and
    ``_index`` (marker name -> column)."""

    markers: tuple[str, ...]
    payload: str
    _index: MarkerIndex

    def _decode(
        self, data: bytes | bytearray, where: object, session: str, received: float
    ) -> DecodedPayload | None:
        """``data`` as a frame of ``session``; None where it is oversize or malformed
        (counted and logged, naming ``where`` it came from). Unknown markers are counted."""
        if self._oversize(len(data), where):
            return None
        try:
            decoded = decode_payload(
                bytes(data), self.payload, self.markers, session=session, received=received,
                index=self._index,
            )  # fmt: skip
        except FrameDecodeError as exc:
            self._malformed(str(exc), where, len(data))
            return None
        if decoded.unknown:
            self._unknown_markers(decoded.unknown, session)
        return decoded
