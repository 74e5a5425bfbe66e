"""The ``flat`` OSC layout (:class:`FlatCodec`): one message per frame, decoded with a
hand-written fast path for the fixed ``,f fff...`` / ``,d fff...`` shapes."""

from __future__ import annotations

import struct
from typing import NoReturn

import numpy as np

from streamrec.errors import ConfigError
from streamrec.live.codecs.osc_wire import (
    BUNDLE,
    DecodedFrame,
    OscDecodeError,
    check_address,
    check_positions,
    check_time,
    osc_string,
    parse_message,
    session_prefix,
)
from streamrec.live.sessions import DEFAULT_SESSION, session_problem

__all__ = ["FlatCodec"]

_MAX_CACHED_SESSIONS = 1024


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
            header = osc_string(session_prefix(session) + self.address) + tag
            self._headers[(session, time_type)] = header
        pos = check_positions(positions, self.n_markers)
        stamp = struct.pack(">f" if time_type == "f" else ">d", time)
        return header + stamp + pos.astype(">f4").tobytes()

    def decode(self, data: bytes) -> DecodedFrame:
        """One frame from a datagram; :class:`OscDecodeError` says what is wrong."""
        if not data.startswith(b"/"):
            if data.startswith(BUNDLE):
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
        time = check_time(struct.unpack_from(fmt, data, args_at)[0], self.address)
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
        params = parse_message(data).params
        time = check_time(params[0], self.address)
        pos = np.array(params[1:], dtype=np.float64).reshape(-1, 3)
        return DecodedFrame(session, time, -1, pos)
