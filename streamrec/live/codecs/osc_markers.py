"""The ``markers`` OSC layout (:class:`MarkersCodec`): one bundle per frame, a
``/streamrec/marker/NAME fff`` message per marker seen."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
from streamrec.live.codecs.osc_bundles import BundleCodec, LayoutCache, rows_reader
from streamrec.live.codecs.osc_wire import (
    BUNDLE,
    DecodedFrame,
    OscDecodeError,
    check_address,
    check_markers,
    check_positions,
    check_time,
    checked_params,
    encode_bundle,
    encode_message,
    float_params,
    parse_bundle,
    parse_message,
    session_prefix,
    split_session,
    type_letter,
)
from streamrec.marker_names import MarkerIndex

__all__ = ["MarkersCodec"]


class MarkersCodec(BundleCodec):
    """The ``markers`` layout: a bundle of ``/streamrec/marker/NAME fff`` per frame.

    The optional ``/streamrec/frame i:frame f|d:time`` message gives frame number and
    time; without it the bundle's timetag (Unix seconds) is the time. Markers the model does
    not have are reported in ``DecodedFrame.unknown`` and ignored; markers absent from the
    bundle are NaN.
    """

    layout = "markers"

    def __init__(
        self,
        markers: Sequence[str],
        address: str = "/streamrec/frame",
        marker_address: str = "/streamrec/marker",
    ) -> None:
        self.markers = check_markers(markers)
        self.address = check_address(address)
        self.marker_address = check_address(marker_address, "marker_address")
        self._marker_root = self.marker_address + "/"
        self._roots = (self.address, self._marker_root)
        self._index = MarkerIndex(self.markers)
        self._cache = LayoutCache()
        #: (nesting depth, elements) a bundle may have (OscSource's max_bundle_*)
        self.bundle_limits = (MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS)

    def encode(
        self,
        time: float,
        positions: np.ndarray,
        *,
        frame: int = -1,
        session: str | None = None,
        timetag: float | None = None,
        frame_message: bool = True,
    ) -> bytes:
        """A bundle: the frame message (time as ``d``) and one message per seen marker.

        A marker whose three coordinates are NaN is left out (the receiver reads it as
        missing). With ``frame_message=False`` the time goes in the bundle's timetag.
        """
        pos = check_positions(positions, len(self.markers))
        prefix = session_prefix(session)
        elements = []
        if frame_message:
            elements.append(encode_message(prefix + self.address, "id", [frame, time]))
        root = prefix + self._marker_root
        for name, row in zip(self.markers, pos, strict=True):
            if not np.all(np.isnan(row)):
                elements.append(encode_message(root + name, "fff", row.tolist()))
        if frame_message:
            return encode_bundle(elements, timetag)
        return encode_bundle(elements, time if timetag is None else timetag)

    def _plan(self, messages: list[tuple[int, int, str, str, int]], d: DecodedFrame) -> Any:
        """The fast reader of this layout, or None (time from the timetag: not cached)."""
        rows: list[tuple[int, int]] = []
        timing: tuple[int, str] | None = None
        for _, _, address, tags, at in messages:
            _, rest = split_session(address, self._roots)
            if rest.startswith(self._marker_root):
                if tags != "fff":  # doubles: their words are not float32 (left to python-osc)
                    return None
                i = self._index.get(rest[len(self._marker_root) :])
                if i is not None:
                    rows.append((i, at // 4))
            elif rest == self.address:
                timing = (at, tags)
        if timing is None:
            return None
        at, tags = timing
        fmt = ">i" + ("d" if tags[1] == "d" else "f")

        def time_frame(data: bytes) -> tuple[float, int]:
            frame, time = struct.unpack_from(fmt, data, at)
            return check_time(time, "bundle"), frame

        return rows_reader(len(self.markers), rows, 1.0, d.session, d.unknown, time_frame)

    def _decode_checked(self, data: bytes) -> DecodedFrame:
        if not data.startswith(BUNDLE):
            if data.startswith(b"/"):
                addr = parse_message(data).address
                raise OscDecodeError(
                    f"got a single message to {addr!r}; the markers layout takes one "
                    "bundle per frame"
                )
            raise OscDecodeError("not an OSC bundle")
        timetag, messages = parse_bundle(data, self.bundle_limits)
        if not messages:
            raise OscDecodeError("empty bundle")
        session: str | None = None
        time: float | None = None
        frame = -1
        pos = np.full((len(self.markers), 3), np.nan)
        seen = np.zeros(len(self.markers), dtype=bool)
        unknown: list[str] = []
        for msg in messages:
            s, rest = split_session(msg.address, self._roots)
            if session is None:
                session = s
            elif s != session:
                raise OscDecodeError(f"bundle mixes sessions {session!r} and {s!r}")
            if rest.startswith(self._marker_root):
                name = rest[len(self._marker_root) :]
                i = self._index.get(name)
                if i is None:
                    unknown.append(name)
                    continue
                if seen[i]:
                    raise OscDecodeError(f"marker {name!r} twice in one bundle")
                pos[i] = float_params(msg, (3,), "a marker")
                seen[i] = True
            elif rest == self.address:
                if time is not None:
                    raise OscDecodeError(f"two {self.address} messages in one bundle")
                params = checked_params(msg)
                if len(params) != 2 or type(params[0]) is not int or type(params[1]) is not float:
                    types = "".join(type_letter(p) for p in params) or "none"
                    raise OscDecodeError(
                        f"{msg.address} needs arguments i:frame f:time, got {types}"
                    )
                frame, time = params[0], params[1]
            else:
                raise OscDecodeError(f"unexpected address {msg.address!r} in a markers bundle")
        if time is None:
            if timetag is None:
                raise OscDecodeError(
                    f"no {self.address} message and the bundle's timetag is 'immediately': "
                    "the frame has no time"
                )
            time = timetag
        assert session is not None
        check_time(time, "bundle")
        return DecodedFrame(session, time, frame, pos, tuple(unknown))
