"""The ``wekinator`` OSC layout (:class:`WekinatorCodec`): Wekinator's input convention,
so that a program written to feed Wekinator (``/wek/inputs`` on port 6448) feeds
streamrec as it is.

One message per frame, ``/wek/inputs`` with the features as float arguments: here the
x, y, z of every marker in the model's order, metres (NaN: missing). Wekinator's inputs
carry no time and no session: a frame's time is when it arrived (this machine's
monotonic clock, in seconds) and its session ``default``.
"""

from __future__ import annotations

import time as _time

import numpy as np
from pythonosc.osc_message_builder import OscMessageBuilder

from streamrec.errors import ConfigError
from streamrec.live.codecs.osc_wire import (
    DecodedFrame,
    OscDecodeError,
    check_address,
    check_positions,
    float_params,
    parse_message,
)
from streamrec.live.sessions import DEFAULT_SESSION

__all__ = ["WEKINATOR_INPUT_PORT", "WekinatorCodec"]

#: The port Wekinator listens on for inputs.
WEKINATOR_INPUT_PORT = 6448


class WekinatorCodec:
    """``/wek/inputs`` messages of ``3 * n_markers`` floats (module docstring)."""

    layout = "wekinator"

    def __init__(self, n_markers: int, address: str = "/wek/inputs") -> None:
        if not isinstance(n_markers, int) or n_markers < 1:
            raise ConfigError(f"n_markers must be a positive integer, got {n_markers!r}")
        self.n_markers = n_markers
        self.address = check_address(address)

    def encode(
        self, time: float, positions: np.ndarray, *, frame: int = -1, session: str | None = None
    ) -> bytes:
        """The datagram of one frame (``positions`` ``(n_markers, 3)``, NaN = missing);
        Wekinator's inputs carry no ``time``, ``frame`` or ``session``: they are left out."""
        pos = check_positions(positions, self.n_markers)
        builder = OscMessageBuilder(self.address)
        for v in pos.reshape(-1).tolist():
            builder.add_arg(float(v), "f")
        return builder.build().dgram

    def decode(self, data: bytes) -> DecodedFrame:
        """One frame from a datagram, timed at its arrival; :class:`OscDecodeError` says
        what is wrong."""
        if not data.startswith(b"/"):
            raise OscDecodeError("not an OSC message (the wekinator layout takes no bundles)")
        msg = parse_message(data)
        if msg.address != self.address:
            raise OscDecodeError(f"unexpected address {msg.address!r}, expected {self.address}")
        n = 3 * self.n_markers
        values = float_params(msg, (n,), f"a frame of {self.n_markers} markers")
        pos = np.array(values, dtype=np.float64).reshape(-1, 3)
        if np.isinf(pos).any():
            raise OscDecodeError(f"{self.address}: an infinite coordinate")
        return DecodedFrame(DEFAULT_SESSION, _time.monotonic(), -1, pos)
