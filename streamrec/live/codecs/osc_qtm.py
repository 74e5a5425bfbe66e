"""Qualisys Track Manager's OSC stream: the ``qtm`` layout (:class:`QtmCodec`) and the QTM
control messages and events that end a take (:data:`QTM_TAKE_EVENTS`)."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from streamrec.errors import InputError
from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
from streamrec.live.codecs.osc_bundles import BundleCodec, LayoutCache, rows_reader
from streamrec.live.codecs.osc_wire import (
    BUNDLE,
    DecodedFrame,
    NotAFrame,
    OscDecodeError,
    check_markers,
    check_positions,
    checked_params,
    encode_bundle,
    encode_message,
    float_params,
    osc_string,
    parse_bundle,
    parse_message,
    session_prefix,
    split_session,
    type_letter,
)
from streamrec.marker_names import MarkerIndex

__all__ = ["QTM_TAKE_EVENTS", "QtmCodec", "qtm_take_end"]

_QTM_MISSING = b"\xff\xff\xff\xff"  # QTM's missing coordinate: all 32 bits set (a NaN)

#: QTM's RT protocol events (``QRTEvent`` numbering) that end a take: a new measurement or
#: playback starts, or the one streaming stopped, or the stream itself ends.
QTM_TAKE_EVENTS = {
    2: "Connection Closed",
    3: "Capture Started",
    4: "Capture Stopped",
    6: "Calibration Started",
    8: "RT From File Started",
    9: "RT From File Stopped",
    12: "QTM Shutting Down",
}
_TAKE_EVENT_KEYS = {v.lower().replace(" ", ""): v for v in QTM_TAKE_EVENTS.values()}


def qtm_take_end(rest: str, params: Sequence[object]) -> str:
    """Why a QTM control message ends the take (``""``: it does not): ``/qtm/no_data``
    (no measurement running) or a ``/qtm/event`` of :data:`QTM_TAKE_EVENTS`, given as its
    number or its name (any case, spaces optional)."""
    if rest == "/qtm/no_data":
        return "QTM has no data (no measurement running)"
    if rest != "/qtm/event" or not params:
        return ""
    p = params[0]
    if type(p) is int:
        name = QTM_TAKE_EVENTS.get(p)
    elif isinstance(p, str):
        key = p.lower().replace(" ", "").replace("_", "")
        key = key.removeprefix("qtmevent:").removeprefix("event")
        name = _TAKE_EVENT_KEYS.get(key)
    else:
        name = None
    return f"QTM event {name}" if name else ""


class QtmCodec(BundleCodec):
    """Qualisys Track Manager's real-time stream over OSC (3D component), metres out.

    What QTM sends, from the QTM RT protocol documentation (github.com/qualisys/
    Real-Time-Protocol-Documentation, ``client/index.md`` as of commit 0698761, section
    "Open Sound Control (OSC)" > "Data packet (OSC)"; published as
    docs.qualisys.com/qtm-rt-protocol, protocol versions 1.17-1.20):

    * a data frame is one OSC bundle; its first message is the header ``/qtm/data`` with
      Int32 arguments TimeStamp Hi, TimeStamp Lo (the 64-bit timestamp, "number of
      microseconds from start"), SMPTETimeCode, FrameNumber, 2DDropRate, 2DOutOfSyncRate,
      ComponentCount;
    * the 3D component sends each marker as its own message ``/qtm/3d/NAME`` with Float32
      X, Y, Z (the "3D with residuals" component adds a fourth Float32, residual; the
      document gives its address as ``/qtm/3d/NAME`` too, which may be a copy-paste slip
      for ``/qtm/3d_res/NAME``: both are accepted);
    * coordinates are millimetres (QTM's unit); other messages are ``/qtm/cmd_res``,
      ``/qtm/xml``, ``/qtm/error``, ``/qtm/event``, ``/qtm/no_data`` (not frames;
      ``no_data`` and the events of :data:`QTM_TAKE_EVENTS` end the sender's take).

    Not stated for OSC, so handled both ways: a missing marker's coordinates. The binary
    protocol's 3D component sends every labelled marker each frame, a missing one with all
    32 bits set (a NaN); a marker message absent from the bundle is read as missing too.
    The Int32 timestamp halves are taken as unsigned 32-bit words. Other components
    (``/qtm/6d/...``, ``/qtm/analog``, ...) in the bundle are ignored. Not verified against
    a running QTM: whether QTM may split one frame over several datagrams (its binary UDP
    stream "tries to fit as many components into one UDP datagram as possible"); a bundle
    without ``/qtm/data`` is rejected as malformed.

    QTM streams only to a client that asked: an OSC ``/qtm`` message ``Connect PORT`` to
    QTM's OSC port (base port + 3, 22225 by default), then ``StreamFrames AllFrames 3D``.
    Listening is all a source does; send those commands with any OSC tool, e.g.
    ``oscsend QTMHOST 22225 /qtm s "Connect 9000"``.
    """

    layout = "qtm"
    _CONTROL = ("/qtm/cmd_res", "/qtm/xml", "/qtm/error", "/qtm/event", "/qtm/no_data")

    def __init__(self, markers: Sequence[str]) -> None:
        self.markers = check_markers(markers)
        self._index = MarkerIndex(self.markers)
        self._cache = LayoutCache()
        #: (nesting depth, elements) a bundle may have (OscSource's max_bundle_*)
        self.bundle_limits = (MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS)

    def encode(
        self,
        time: float,
        positions: np.ndarray,
        *,
        frame: int = 0,
        session: str | None = None,
    ) -> bytes:
        """A QTM-style bundle: ``/qtm/data`` (µs timestamp) and every marker in mm."""
        pos = check_positions(positions, len(self.markers))
        micros = round(time * 1e6)
        if not 0 <= micros < 2**64:
            raise InputError(f"QTM timestamps are microseconds from start >= 0, got {time} s")
        if not 0 <= frame < 2**31:
            raise InputError(f"QTM frame numbers are 0..2**31-1, got {frame}")
        prefix = session_prefix(session)
        hi, lo = struct.unpack(">ii", struct.pack(">Q", micros))
        header = encode_message(prefix + "/qtm/data", "iiiiiii", [hi, lo, 0, frame, 0, 0, 1])
        mm = (pos * 1000.0).astype(">f4")
        elements = [header]
        root = prefix + "/qtm/3d/"
        tag = osc_string(",fff")
        for name, row, raw in zip(self.markers, pos, mm, strict=True):
            coords = _QTM_MISSING * 3 if np.any(np.isnan(row)) else raw.tobytes()
            elements.append(osc_string(root + name) + tag + coords)
        return encode_bundle(elements, None)

    def _plan(self, messages: list[tuple[int, int, str, str, int]], d: DecodedFrame) -> Any:
        rows: list[tuple[int, int]] = []
        header: int | None = None
        for _, _, address, tags, at in messages:
            _, rest = split_session(address, ("/qtm/",))
            if rest == "/qtm/data":
                if not tags.startswith("iiii"):
                    return None
                header = at
            elif rest.startswith(("/qtm/3d/", "/qtm/3d_res/")):
                if tags not in ("fff", "ffff"):  # doubles: left to python-osc
                    return None
                i = self._index.get(rest.split("/", 3)[3])
                if i is not None:
                    rows.append((i, at // 4))
        if header is None:
            return None
        at = header

        def time_frame(data: bytes) -> tuple[float, int]:
            hi, lo, _, frame = struct.unpack_from(">iiii", data, at)
            return (((hi & 0xFFFFFFFF) << 32) | (lo & 0xFFFFFFFF)) * 1e-6, frame

        return rows_reader(len(self.markers), rows, 0.001, d.session, d.unknown, time_frame)

    def _decode_checked(self, data: bytes) -> DecodedFrame:
        if not data.startswith(BUNDLE):
            if not data.startswith(b"/"):
                raise OscDecodeError("not an OSC packet")
            msg = parse_message(data)
            sender, rest = split_session(msg.address, ("/qtm",))
            if rest in self._CONTROL:
                raise NotAFrame(
                    f"{msg.address} {' '.join(map(str, msg.params))[:200]}",
                    sender,
                    qtm_take_end(rest, msg.params),
                )
            raise OscDecodeError(f"unexpected message {msg.address!r}: QTM sends frames as bundles")
        _, messages = parse_bundle(data, self.bundle_limits)
        session: str | None = None
        header: list[int] | None = None
        pos = np.full((len(self.markers), 3), np.nan)
        seen = np.zeros(len(self.markers), dtype=bool)
        unknown: list[str] = []
        for msg in messages:
            s, rest = split_session(msg.address, ("/qtm/",))
            if session is None:
                session = s
            elif s != session:
                raise OscDecodeError(f"bundle mixes sessions {session!r} and {s!r}")
            if rest == "/qtm/data":
                if header is not None:
                    raise OscDecodeError("two /qtm/data headers in one bundle")
                params = checked_params(msg)
                if len(params) < 4 or any(type(p) is not int for p in params[:4]):
                    types = "".join(type_letter(p) for p in params) or "none"
                    raise OscDecodeError(
                        "/qtm/data needs Int32 TimeStamp Hi, TimeStamp Lo, SMPTE, "
                        f"FrameNumber, ...; got {types}"
                    )
                header = cast(list[int], params)
            elif rest.startswith(("/qtm/3d/", "/qtm/3d_res/")):
                name = rest.split("/", 3)[3]
                i = self._index.get(name)
                if i is None:
                    unknown.append(name)
                    continue
                if seen[i]:
                    raise OscDecodeError(f"marker {name!r} twice in one bundle")
                counts = (3, 4) if rest.startswith("/qtm/3d/") else (4,)
                pos[i] = float_params(msg, counts, "a 3D marker")[:3]
                seen[i] = True
            # any other /qtm/... message is another component: not ours to read
        if header is None:
            raise OscDecodeError("bundle has no /qtm/data header")
        assert session is not None
        micros = ((header[0] & 0xFFFFFFFF) << 32) | (header[1] & 0xFFFFFFFF)
        pos *= 0.001
        return DecodedFrame(session, micros * 1e-6, header[3], pos, tuple(unknown))
