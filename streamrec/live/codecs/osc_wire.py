"""OSC 1.0 wire primitives shared by the layouts: errors, :class:`DecodedFrame`, message
and bundle encoding, python-osc parsing with size checks, and argument checks."""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Sequence
from typing import NamedTuple, cast

import numpy as np
from pythonosc import osc_bundle, osc_message
from pythonosc.parsing import osc_types

from streamrec.errors import ConfigError, InputError
from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
from streamrec.live.sessions import DEFAULT_SESSION, check_session, session_problem

__all__ = [
    "DecodedFrame",
    "NotAFrame",
    "OscDecodeError",
    "check_address",
    "encode_bundle",
    "encode_message",
    "osc_string",
]

BUNDLE = b"#bundle\x00"
_IMMEDIATELY = b"\x00\x00\x00\x00\x00\x00\x00\x01"
_NTP_DELTA = 2208988800  # seconds from 1900-01-01 (NTP epoch) to 1970-01-01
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


def session_prefix(session: str | None) -> str:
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
    parts = [BUNDLE, _timetag(timetag)]
    for e in elements:
        parts.append(struct.pack(">i", len(e)))
        parts.append(e)
    return b"".join(parts)


def split_session(address: str, roots: tuple[str, ...]) -> tuple[str, str]:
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
        if data.startswith(BUNDLE, i):
            count += _check_bundle_sizes(data, i, i + size, depth + 1, max_depth, max_elements)
        if count > max_elements:
            raise OscDecodeError(
                f"bundle holds more than {max_elements} elements (max_bundle_elements)"
            )
        i += size
    return count


def parse_bundle(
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
    immediate = data[len(BUNDLE) : len(BUNDLE) + 8] == _IMMEDIATELY
    return (None if immediate else bundle.timestamp), messages


def parse_message(data: bytes) -> osc_message.OscMessage:
    try:
        return osc_message.OscMessage(data)
    except (osc_message.ParseError, osc_types.ParseError) as exc:
        raise OscDecodeError(f"bad OSC message: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise OscDecodeError("bad OSC message: the address or a string is not UTF-8") from exc


_FIXED_SIZES = {ord("i"): 4, ord("f"): 4, ord("d"): 8, ord("h"): 8, ord("t"): 8}


def checked_params(msg: osc_message.OscMessage) -> list[object]:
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


def float_params(msg: osc_message.OscMessage, counts: tuple[int, ...], what: str) -> list[float]:
    """The message's arguments if they are ``counts`` floats (``f`` or ``d``)."""
    params = checked_params(msg)
    if len(params) not in counts or any(type(p) is not float for p in params):
        types = "".join(type_letter(p) for p in params) or "none"
        want = " or ".join(str(c) for c in counts)
        raise OscDecodeError(
            f"{msg.address}: {what} needs {want} float arguments ('f' or 'd'), got {types}"
        )
    return cast(list[float], params)


def type_letter(value: object) -> str:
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


def check_time(time: float, where: str) -> float:
    if not math.isfinite(time):
        raise OscDecodeError(f"{where}: time is {time} (must be a finite number of seconds)")
    return time


def check_positions(positions: np.ndarray, n_markers: int) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (n_markers, 3):
        raise InputError(f"positions must be ({n_markers}, 3), got shape {pos.shape}")
    return pos


def check_markers(markers: Sequence[str]) -> tuple[str, ...]:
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
