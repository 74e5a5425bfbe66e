"""Encode and decode streamrec's three OSC frame layouts, straight from datagram bytes.

The wire format is OSC 1.0: strings NUL-terminated and padded with NULs to a multiple of
four bytes (always at least one NUL), big-endian 32-bit ints and floats, 64-bit doubles,
bundles ``#bundle\\0`` + 64-bit NTP timetag + ``int32 size, element`` pairs. That is what
python-osc's ``OscMessageBuilder`` and liblo's ``oscsend`` produce.

Layouts (``Codec.decode`` returns a :class:`DecodedFrame`, raises :class:`OscDecodeError`
naming what was wrong, or :class:`NotAFrame` for a well-formed packet that carries no
frame, such as QTM's ``/qtm/event``):

``flat`` (:class:`FlatCodec`)
    One message per frame, ``/streamrec/frame`` (configurable) with ``time`` then x, y, z
    of every marker in the model's order; floats ``f`` or ``d``; NaN = missing. The fixed
    shapes ``,f fff...`` and ``,d fff...`` are decoded with one ``np.frombuffer``; any other
    mix of ``f``/``d`` goes through python-osc's ``OscMessage``.
``markers`` (:class:`MarkersCodec`)
    One bundle per frame: ``/streamrec/marker/NAME fff`` per marker seen, optionally
    ``/streamrec/frame i:frame f|d:time`` (else the bundle's timetag is the time).
``qtm`` (:class:`QtmCodec`)
    Qualisys Track Manager's real-time OSC stream, see :class:`QtmCodec`.

Every layout takes an optional session prefix: ``/SESSION/streamrec/frame`` gives session
``SESSION``; without one the session is ``"default"``. Bundles are parsed with python-osc
(``OscBundle`` / ``OscMessage``); only ``flat`` has the hand-written fast path, which gives
values identical to python-osc's (both widen the big-endian float32 exactly).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple, NoReturn, cast

import numpy as np
from pythonosc import osc_bundle, osc_message
from pythonosc.parsing import osc_types

from streamrec.errors import ConfigError, InputError
from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
from streamrec.live.sessions import DEFAULT_SESSION, check_session, session_problem

__all__ = [
    "DEFAULT_SESSION",
    "LAYOUTS",
    "Codec",
    "DecodedFrame",
    "FlatCodec",
    "MarkersCodec",
    "NotAFrame",
    "OscDecodeError",
    "QtmCodec",
    "check_address",
    "check_session",
    "encode_bundle",
    "encode_message",
    "make_codec",
    "osc_string",
]

LAYOUTS = ("flat", "markers", "qtm")

_BUNDLE = b"#bundle\x00"
_IMMEDIATELY = b"\x00\x00\x00\x00\x00\x00\x00\x01"
_NTP_DELTA = 2208988800  # seconds from 1900-01-01 (NTP epoch) to 1970-01-01
_QTM_MISSING = b"\xff\xff\xff\xff"  # QTM's missing coordinate: all 32 bits set (a NaN)
_MAX_CACHED_SESSIONS = 1024
_ADDRESS_BAD_CHARS = set(" #*,?[]{}\x00")


class OscDecodeError(InputError):
    """A datagram that is not a frame of the expected layout; the message says why."""


class NotAFrame(Exception):
    """A well-formed OSC packet that carries no frame (QTM command responses, events).
    ``ends_take`` says why, where the packet ends the sender's take (QTM's ``no_data``, a
    capture or file playback started or stopped); ``session`` is whose take."""

    def __init__(self, what: str, session: str = DEFAULT_SESSION, ends_take: str = "") -> None:
        super().__init__(what)
        self.session = session
        self.ends_take = ends_take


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


class DecodedFrame(NamedTuple):
    """One decoded frame: positions ``(n_markers, 3)`` float64 in metres, NaN = missing.

    ``frame`` is the sender's frame number (-1 if it sent none); ``unknown`` the names of
    markers in the packet that the model does not have (ignored).
    """

    session: str
    time: float
    frame: int
    positions: np.ndarray
    unknown: tuple[str, ...] = ()


# -- helpers ----------------------------------------------------------------------------


def osc_string(value: str | bytes) -> bytes:
    """``value`` as an OSC string: UTF-8, a NUL, padded with NULs to a multiple of 4."""
    raw = value.encode("utf-8") if isinstance(value, str) else value
    return raw + b"\x00" * (4 - len(raw) % 4)


def check_address(address: str, what: str = "address") -> str:
    """``address`` if it is a literal OSC address (``/a/b``), else :class:`ConfigError`."""
    if (
        not isinstance(address, str)
        or not address.startswith("/")
        or address.endswith("/")
        or "//" in address
        or _ADDRESS_BAD_CHARS.intersection(address)
    ):
        raise ConfigError(
            f"{what} must be a literal OSC address like '/streamrec/frame' (no spaces, "
            f"wildcards or trailing '/'), got {address!r}"
        )
    return address


def _prefix(session: str | None) -> str:
    if session is None or session == DEFAULT_SESSION:
        return ""
    return "/" + check_session(session)


def encode_message(address: str, types: str, values: Sequence[object]) -> bytes:
    """One OSC message with type tags ``types`` (``i``, ``f``, ``d``, ``s`` only)."""
    if len(types) != len(values):
        raise InputError(f"{len(types)} type tags for {len(values)} values")
    out = [osc_string(address), osc_string("," + types)]
    for t, v in zip(types, values, strict=True):
        if t == "i":
            out.append(struct.pack(">i", v))
        elif t == "f":
            out.append(struct.pack(">f", v))
        elif t == "d":
            out.append(struct.pack(">d", v))
        elif t == "s":
            out.append(osc_string(str(v)))
        else:
            raise InputError(f"unsupported OSC type tag {t!r}")
    return b"".join(out)


def _timetag(seconds: float | None) -> bytes:
    """NTP timetag of Unix time ``seconds``; None is OSC's "immediately"."""
    if seconds is None:
        return _IMMEDIATELY
    ntp = seconds + _NTP_DELTA
    whole = math.floor(ntp)
    frac = min(round((ntp - whole) * 2**32), 2**32 - 1)
    return struct.pack(">II", whole, frac)


def encode_bundle(elements: Sequence[bytes], timetag: float | None = None) -> bytes:
    """An OSC bundle of encoded messages; ``timetag`` is Unix seconds, None = immediately."""
    parts = [_BUNDLE, _timetag(timetag)]
    for e in elements:
        parts.append(struct.pack(">i", len(e)))
        parts.append(e)
    return b"".join(parts)


def _split_session(address: str, roots: tuple[str, ...]) -> tuple[str, str]:
    """``(session, address without the /SESSION prefix)``; OscDecodeError if no root fits."""
    if address.startswith(roots):
        return DEFAULT_SESSION, address
    k = address.find("/", 1)
    if address.startswith("/") and k > 1 and address[k:].startswith(roots):
        problem = session_problem(address[1:k])
        if problem is not None:
            raise OscDecodeError(problem)
        return address[1:k], address[k:]
    expected = " or ".join(f"[/SESSION]{r}..." for r in roots)
    raise OscDecodeError(f"unexpected address {address!r}, expected {expected}")


def _walk(contents: Iterator[object]) -> Iterator[osc_message.OscMessage]:
    for item in contents:
        if isinstance(item, osc_bundle.OscBundle):
            yield from _walk(iter(item))
        elif isinstance(item, osc_message.OscMessage):
            yield item


def _check_bundle_sizes(
    data: bytes,
    start: int,
    stop: int,
    depth: int = 1,
    max_depth: int = MAX_BUNDLE_DEPTH,
    max_elements: int = MAX_BUNDLE_ELEMENTS,
) -> int:
    """Element sizes must tile the bundle exactly (python-osc pads a short final float);
    at most ``MAX_BUNDLE_DEPTH`` nested bundles and ``MAX_BUNDLE_ELEMENTS`` elements in
    all, checked before python-osc parses anything. Returns the number of elements."""
    if depth > max_depth:
        raise OscDecodeError(f"bundles nested deeper than {max_depth} levels (max_bundle_depth)")
    i = start + 16  # "#bundle\0" and the timetag
    if stop < i:
        raise OscDecodeError(f"truncated bundle: {stop - start} bytes, shorter than its header")
    count = 0
    while i < stop:
        if i + 4 > stop:
            raise OscDecodeError("truncated bundle: element size cut off")
        (size,) = struct.unpack_from(">i", data, i)
        i += 4
        if size <= 0 or size % 4 or i + size > stop:
            raise OscDecodeError(
                f"bad bundle element size {size} at byte {i - 4} ({stop - i} bytes left)"
            )
        count += 1
        if data.startswith(_BUNDLE, i):
            count += _check_bundle_sizes(data, i, i + size, depth + 1, max_depth, max_elements)
        if count > max_elements:
            raise OscDecodeError(
                f"bundle holds more than {max_elements} elements (max_bundle_elements)"
            )
        i += size
    return count


def _parse_bundle(
    data: bytes, limits: tuple[int, int] = (MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS)
) -> tuple[float | None, list[osc_message.OscMessage]]:
    """python-osc's parse of a bundle: (Unix-time timetag or None = immediately, messages)."""
    _check_bundle_sizes(data, 0, len(data), 1, *limits)
    try:
        bundle = osc_bundle.OscBundle(data)
    except (osc_bundle.ParseError, osc_message.ParseError, osc_types.ParseError) as exc:
        raise OscDecodeError(f"bad OSC bundle: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise OscDecodeError("bad OSC bundle: an address or string is not UTF-8") from exc
    messages = list(_walk(iter(bundle)))
    if bundle.num_contents and not messages:
        raise OscDecodeError("bundle holds no OSC message")
    immediate = data[len(_BUNDLE) : len(_BUNDLE) + 8] == _IMMEDIATELY
    return (None if immediate else bundle.timestamp), messages


def _parse_message(data: bytes) -> osc_message.OscMessage:
    try:
        return osc_message.OscMessage(data)
    except (osc_message.ParseError, osc_types.ParseError) as exc:
        raise OscDecodeError(f"bad OSC message: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise OscDecodeError("bad OSC message: the address or a string is not UTF-8") from exc


_FIXED_SIZES = {ord("i"): 4, ord("f"): 4, ord("d"): 8, ord("h"): 8, ord("t"): 8}


def _params(msg: osc_message.OscMessage) -> list[object]:
    """The arguments, after checking that fixed-size ones fill the message exactly
    (python-osc reads a cut-off final float as if padded with zeros)."""
    d = msg.dgram
    at = (d.find(b"\x00") + 4) & ~3
    if at < len(d) and d[at] == 0x2C:  # a type tag string
        end = d.find(b"\x00", at)
        tags = d[at + 1 : end]
        if all(t in _FIXED_SIZES for t in tags):
            size = ((end + 4) & ~3) + sum(_FIXED_SIZES[t] for t in tags)
            if len(d) != size:
                raise OscDecodeError(
                    f"{msg.address}: {len(d)} bytes, but its type tags ,{tags.decode()} need {size}"
                )
    return msg.params


def _floats(msg: osc_message.OscMessage, counts: tuple[int, ...], what: str) -> list[float]:
    """The message's arguments if they are ``counts`` floats (``f`` or ``d``)."""
    params = _params(msg)
    if len(params) not in counts or any(type(p) is not float for p in params):
        types = "".join(_type_letter(p) for p in params) or "none"
        want = " or ".join(str(c) for c in counts)
        raise OscDecodeError(
            f"{msg.address}: {what} needs {want} float arguments ('f' or 'd'), got {types}"
        )
    return cast(list[float], params)


def _type_letter(value: object) -> str:
    if isinstance(value, bool):
        return "T" if value else "F"
    if isinstance(value, int):
        return "i"
    if isinstance(value, float):
        return "f"
    if isinstance(value, str):
        return "s"
    if value is None:
        return "N"
    return "?"


def _check_time(time: float, where: str) -> float:
    if not math.isfinite(time):
        raise OscDecodeError(f"{where}: time is {time} (must be a finite number of seconds)")
    return time


def _check_positions(positions: np.ndarray, n_markers: int) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (n_markers, 3):
        raise InputError(f"positions must be ({n_markers}, 3), got shape {pos.shape}")
    return pos


# -- the layouts --------------------------------------------------------------------------


class FlatCodec:
    """The ``flat`` layout for ``n_markers`` markers: one message per frame.

    ``encode`` writes ``time`` as a double (``d``) unless ``time_type="f"``: float32
    seconds coarsen as the clock runs (1 ms steps after 2.3 hours, 120 Hz frames collide
    after 1.5 days) and cannot hold a Unix time at all. Coordinates are float32.
    ``decode`` accepts ``f`` or ``d`` for every argument.
    """

    layout = "flat"

    def __init__(self, n_markers: int, address: str = "/streamrec/frame") -> None:
        if not isinstance(n_markers, int) or n_markers < 1:
            raise ConfigError(f"n_markers must be a positive integer, got {n_markers!r}")
        self.n_markers = n_markers
        self.address = check_address(address)
        n = 3 * n_markers
        self._addr = address.encode("utf-8")
        self._tag_f = osc_string("," + "f" * (n + 1))
        self._tag_d = osc_string(",d" + "f" * n)
        self._tag_len = len(self._tag_f)
        self._coords = n
        self._sessions: dict[bytes, str] = {self._addr: DEFAULT_SESSION}
        self._headers: dict[tuple[str | None, str], bytes] = {}

    def encode(
        self,
        time: float,
        positions: np.ndarray,
        *,
        session: str | None = None,
        time_type: str = "d",
    ) -> bytes:
        """The datagram of one frame (``positions`` ``(n_markers, 3)``, NaN = missing)."""
        header = self._headers.get((session, time_type))
        if header is None:
            if time_type not in ("f", "d"):
                raise ConfigError(f"time_type must be 'f' or 'd', got {time_type!r}")
            tag = self._tag_f if time_type == "f" else self._tag_d
            header = osc_string(_prefix(session) + self.address) + tag
            self._headers[(session, time_type)] = header
        pos = _check_positions(positions, self.n_markers)
        stamp = struct.pack(">f" if time_type == "f" else ">d", time)
        return header + stamp + pos.astype(">f4").tobytes()

    def decode(self, data: bytes) -> DecodedFrame:
        """One frame from a datagram; :class:`OscDecodeError` says what is wrong."""
        if not data.startswith(b"/"):
            if data.startswith(_BUNDLE):
                raise OscDecodeError(
                    "got an OSC bundle; the flat layout takes one message per frame"
                )
            raise OscDecodeError("not an OSC message (does not start with '/')")
        end = data.find(b"\x00")
        if end < 0:
            raise OscDecodeError("not an OSC message (address is not NUL-terminated)")
        addr = data[:end]
        session = self._sessions.get(addr)
        if session is None:
            session = self._session_of(addr)
        tag_at = (end + 4) & ~3
        args_at = tag_at + self._tag_len
        tag = data[tag_at:args_at]
        if tag == self._tag_d:
            width, fmt = 8, ">d"
        elif tag == self._tag_f:
            width, fmt = 4, ">f"
        else:
            return self._decode_slow(data, session, tag_at)
        size = args_at + width + 4 * self._coords
        if len(data) != size:
            self._bad_size(len(data), size, args_at)
        time = _check_time(struct.unpack_from(fmt, data, args_at)[0], self.address)
        pos = np.frombuffer(data, ">f4", self._coords, args_at + width)
        with np.errstate(invalid="ignore"):  # a signalling NaN (a corrupt datagram) is NaN
            return DecodedFrame(session, time, -1, pos.astype(np.float64).reshape(-1, 3))

    def _bad_size(self, got: int, want: int, args_at: int) -> NoReturn:
        if got < want:
            raise OscDecodeError(
                f"truncated: {got - args_at} bytes of arguments, expected {want - args_at}"
            )
        raise OscDecodeError(f"{got - want} unexpected bytes after the arguments")

    def _session_of(self, addr: bytes) -> str:
        a = self._addr
        if addr.endswith(a) and len(addr) > len(a) + 1 and addr.startswith(b"/"):
            name = addr[1 : len(addr) - len(a)]
            if b"/" not in name:
                try:
                    session = name.decode("utf-8")
                except UnicodeDecodeError:
                    raise OscDecodeError(f"session prefix {name!r} is not UTF-8") from None
                problem = session_problem(session)
                if problem is not None:
                    raise OscDecodeError(problem)
                if len(self._sessions) < _MAX_CACHED_SESSIONS:
                    self._sessions[addr] = session
                return session
        shown = addr.decode("utf-8", "replace")
        raise OscDecodeError(
            f"unexpected address {shown!r}, expected {self.address} or /SESSION{self.address}"
        )

    def _decode_slow(self, data: bytes, session: str, tag_at: int) -> DecodedFrame:
        """Mixed ``f``/``d`` arguments (or an error): check the type tags, then python-osc."""
        expected = 1 + self._coords
        need = f"expected {expected} (time + x, y, z of {self.n_markers} markers)"
        if tag_at >= len(data):
            raise OscDecodeError(f"message has no arguments, {need}")
        end = data.find(b"\x00", tag_at)
        if end < 0 or data[tag_at] != 0x2C:  # ','
            raise OscDecodeError("bad type tag string (must start with ',' and end in NUL)")
        types = data[tag_at + 1 : end].decode("ascii", "replace")
        if len(types) != expected:
            raise OscDecodeError(f"{len(types)} arguments, {need}")
        for i, t in enumerate(types):
            if t not in "fd":
                what = "time" if i == 0 else f"argument {i + 1}"
                raise OscDecodeError(f"{what} has OSC type {t!r}, expected 'f' or 'd'")
        args_at = (end + 4) & ~3
        size = args_at + 4 * types.count("f") + 8 * types.count("d")
        if len(data) != size:
            self._bad_size(len(data), size, args_at)
        params = _parse_message(data).params
        time = _check_time(params[0], self.address)
        pos = np.array(params[1:], dtype=np.float64).reshape(-1, 3)
        return DecodedFrame(session, time, -1, pos)


# -- a decoded bundle's layout, kept: the next bundle of the same layout is read fast ----


def _message_offsets(
    data: bytes,
    start: int,
    stop: int,
    out: list[tuple[int, int, str, str, int]],
    bundles: list[int],
) -> bool:
    """Append ``(element start, structure end, address, type tags, arguments offset)`` of
    every message in the bundle ``data[start:stop]`` to ``out`` (and the element start of
    every nested bundle to ``bundles``); False if a message has other than i / f / d
    arguments (its layout then depends on its values)."""
    i = start + 16
    while i < stop:
        (size,) = struct.unpack_from(">i", data, i)
        body = i + 4
        if data.startswith(_BUNDLE, body):
            bundles.append(i)
            if not _message_offsets(data, body, body + size, out, bundles):
                return False
        else:
            a_end = data.index(b"\x00", body)
            address = data[body:a_end].decode("utf-8")
            t_start = (a_end // 4 + 1) * 4
            t_end = data.index(b"\x00", t_start)
            tags = data[t_start + 1 : t_end].decode("ascii")
            if any(c not in "ifd" for c in tags):
                return False
            out.append((i, (t_end // 4 + 1) * 4, address, tags, (t_end // 4 + 1) * 4))
        i = body + size
    return True


class _LayoutCache:
    """What the slow, checking decoder found in a bundle, kept by the bundle's layout (its
    header, element sizes, addresses and type tags: every byte but the arguments').

    A later datagram with the same layout is read with two numpy operations: a masked
    compare of its layout bytes, and a gather of its float words. The layout is only kept
    once the fast read of the datagram it came from gave exactly what the slow one did.
    """

    MAX = 32  # layouts kept (a stream has one or two per session)

    def __init__(self) -> None:
        self._layouts: dict[int, list[tuple[np.ndarray, np.ndarray, Any]]] = {}
        self._count = 0

    def get(self, data: bytes) -> DecodedFrame | None:
        found = self._layouts.get(len(data))
        if not found:
            return None
        buf = np.frombuffer(data, np.uint8)
        for mask, ref, read in found:  # (sessions of one size: one layout each)
            if not np.bitwise_and(np.bitwise_xor(buf, ref), mask).any():
                return read(data)
        return None

    def learn(self, data: bytes, slow: DecodedFrame, plan: Any) -> None:
        """Keep the layout of ``data``; ``plan(messages)`` gives its reader or None."""
        if len(data) % 4 or self._count >= self.MAX:
            return
        messages: list[tuple[int, int, str, str, int]] = []
        bundles: list[int] = []
        try:
            if not _message_offsets(data, 0, len(data), messages, bundles):
                return
        except (ValueError, struct.error, UnicodeDecodeError):
            return
        read = plan(messages)
        if read is None:
            return
        fast = read(data)
        same = (
            fast.session == slow.session and fast.time == slow.time
            and fast.frame == slow.frame and fast.unknown == slow.unknown
            and np.array_equal(fast.positions, slow.positions, equal_nan=True)
        )  # fmt: skip
        if not same:
            return
        mask = np.zeros(len(data), np.uint8)
        mask[:8] = 0xFF  # "#bundle\0"; the timetag is not layout
        for elem, struct_end, _, _, _ in messages:
            mask[elem:struct_end] = 0xFF
        for elem in bundles:  # a nested bundle's size and "#bundle\0"
            mask[elem : elem + 12] = 0xFF
        ref = np.frombuffer(data, np.uint8).copy()
        self._layouts.setdefault(len(data), []).append((mask, ref, read))
        self._count += 1


def _rows_reader(
    n_markers: int,
    rows: list[tuple[int, int]],
    scale: float,
    session: str,
    unknown: tuple[str, ...],
    time_frame: Any,
) -> Any:
    """A reader: marker ``rows[k] = (marker, word offset of its x)``, scaled; ``time_frame(
    data) -> (time, frame)``."""
    idx = np.array([w + j for _, w in rows for j in range(3)], np.int64)
    which = np.array([m for m, _ in rows], np.int64)

    def read(data: bytes) -> DecodedFrame:
        words = np.frombuffer(data, ">f4")
        pos = np.full((n_markers, 3), np.nan)
        with np.errstate(invalid="ignore"):
            pos[which] = words[idx].astype(np.float64).reshape(-1, 3)
        if scale != 1.0:
            pos *= scale
        time, frame = time_frame(data)
        return DecodedFrame(session, time, frame, pos, unknown)

    return read


class _BundleCodec:
    """What the bundle layouts share: ``decode`` reads a bundle of a layout seen before
    through the :class:`_LayoutCache`, else checks it (``_decode_checked``) and keeps its
    layout (``_plan`` gives the fast reader)."""

    _cache: _LayoutCache

    def decode(self, data: bytes) -> DecodedFrame:
        fast = self._cache.get(data)
        if fast is not None:
            return fast
        decoded = self._decode_checked(data)
        self._cache.learn(data, decoded, lambda msgs: self._plan(msgs, decoded))
        return decoded

    def _decode_checked(self, data: bytes) -> DecodedFrame:  # pragma: no cover
        raise NotImplementedError

    def _plan(self, messages: list[tuple[int, int, str, str, int]], d: DecodedFrame) -> Any:
        raise NotImplementedError  # pragma: no cover


class MarkersCodec(_BundleCodec):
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
        self.markers = _check_markers(markers)
        self.address = check_address(address)
        self.marker_address = check_address(marker_address, "marker_address")
        self._marker_root = self.marker_address + "/"
        self._roots = (self.address, self._marker_root)
        self._index = {m: i for i, m in enumerate(self.markers)}
        self._cache = _LayoutCache()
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
        pos = _check_positions(positions, len(self.markers))
        prefix = _prefix(session)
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
            _, rest = _split_session(address, self._roots)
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
            return _check_time(time, "bundle"), frame

        return _rows_reader(len(self.markers), rows, 1.0, d.session, d.unknown, time_frame)

    def _decode_checked(self, data: bytes) -> DecodedFrame:
        if not data.startswith(_BUNDLE):
            if data.startswith(b"/"):
                addr = _parse_message(data).address
                raise OscDecodeError(
                    f"got a single message to {addr!r}; the markers layout takes one "
                    "bundle per frame"
                )
            raise OscDecodeError("not an OSC bundle")
        timetag, messages = _parse_bundle(data, self.bundle_limits)
        if not messages:
            raise OscDecodeError("empty bundle")
        session: str | None = None
        time: float | None = None
        frame = -1
        pos = np.full((len(self.markers), 3), np.nan)
        seen = np.zeros(len(self.markers), dtype=bool)
        unknown: list[str] = []
        for msg in messages:
            s, rest = _split_session(msg.address, self._roots)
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
                pos[i] = _floats(msg, (3,), "a marker")
                seen[i] = True
            elif rest == self.address:
                if time is not None:
                    raise OscDecodeError(f"two {self.address} messages in one bundle")
                params = _params(msg)
                if len(params) != 2 or type(params[0]) is not int or type(params[1]) is not float:
                    types = "".join(_type_letter(p) for p in params) or "none"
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
        _check_time(time, "bundle")
        return DecodedFrame(session, time, frame, pos, tuple(unknown))


class QtmCodec(_BundleCodec):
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
        self.markers = _check_markers(markers)
        self._index = {m: i for i, m in enumerate(self.markers)}
        self._cache = _LayoutCache()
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
        pos = _check_positions(positions, len(self.markers))
        micros = round(time * 1e6)
        if not 0 <= micros < 2**64:
            raise InputError(f"QTM timestamps are microseconds from start >= 0, got {time} s")
        if not 0 <= frame < 2**31:
            raise InputError(f"QTM frame numbers are 0..2**31-1, got {frame}")
        prefix = _prefix(session)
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
            _, rest = _split_session(address, ("/qtm/",))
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

        return _rows_reader(len(self.markers), rows, 0.001, d.session, d.unknown, time_frame)

    def _decode_checked(self, data: bytes) -> DecodedFrame:
        if not data.startswith(_BUNDLE):
            if not data.startswith(b"/"):
                raise OscDecodeError("not an OSC packet")
            msg = _parse_message(data)
            sender, rest = _split_session(msg.address, ("/qtm",))
            if rest in self._CONTROL:
                raise NotAFrame(
                    f"{msg.address} {' '.join(map(str, msg.params))[:200]}",
                    sender,
                    qtm_take_end(rest, msg.params),
                )
            raise OscDecodeError(f"unexpected message {msg.address!r}: QTM sends frames as bundles")
        _, messages = _parse_bundle(data, self.bundle_limits)
        session: str | None = None
        header: list[int] | None = None
        pos = np.full((len(self.markers), 3), np.nan)
        seen = np.zeros(len(self.markers), dtype=bool)
        unknown: list[str] = []
        for msg in messages:
            s, rest = _split_session(msg.address, ("/qtm/",))
            if session is None:
                session = s
            elif s != session:
                raise OscDecodeError(f"bundle mixes sessions {session!r} and {s!r}")
            if rest == "/qtm/data":
                if header is not None:
                    raise OscDecodeError("two /qtm/data headers in one bundle")
                params = _params(msg)
                if len(params) < 4 or any(type(p) is not int for p in params[:4]):
                    types = "".join(_type_letter(p) for p in params) or "none"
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
                pos[i] = _floats(msg, counts, "a 3D marker")[:3]
                seen[i] = True
            # any other /qtm/... message is another component: not ours to read
        if header is None:
            raise OscDecodeError("bundle has no /qtm/data header")
        assert session is not None
        micros = ((header[0] & 0xFFFFFFFF) << 32) | (header[1] & 0xFFFFFFFF)
        pos *= 0.001
        return DecodedFrame(session, micros * 1e-6, header[3], pos, tuple(unknown))


Codec = FlatCodec | MarkersCodec | QtmCodec


def _check_markers(markers: Sequence[str]) -> tuple[str, ...]:
    names = tuple(markers)
    if not names or not all(isinstance(m, str) and m for m in names):
        raise ConfigError(f"markers must be a non-empty sequence of names, got {markers!r}")
    if len(set(names)) != len(names):
        dupes = sorted({m for m in names if names.count(m) > 1})
        raise ConfigError(f"duplicate marker names {dupes}")
    for m in names:
        if "\x00" in m or m.startswith("/"):
            raise ConfigError(f"marker name {m!r} cannot be part of an OSC address")
    return names


def make_codec(
    layout: str,
    markers: Sequence[str],
    address: str = "/streamrec/frame",
    marker_address: str = "/streamrec/marker",
) -> Codec:
    """The codec of ``layout`` (one of :data:`LAYOUTS`) for the model's ``markers``."""
    if layout == "flat":
        names = _check_markers(markers)
        return FlatCodec(len(names), address)
    if layout == "markers":
        return MarkersCodec(markers, address, marker_address)
    if layout == "qtm":
        return QtmCodec(markers)
    raise ConfigError(f"unknown OSC layout {layout!r}: expected one of {', '.join(LAYOUTS)}")
