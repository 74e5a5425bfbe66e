"""Frame payloads for MQTT (or any byte transport): JSON and a compact binary layout.

JSON (``encode_json_frame`` / ``decode_json_frame``), UTF-8::

    {"time": 1.25, "frame": 150, "markers": {"LASI": [0.12, -0.03, 0.98], "RASI": null}}

``time`` seconds (finite), ``frame`` the sender's frame number (optional; -1 = none),
``markers`` maps names to ``[x, y, z]`` metres or ``null`` for a missing marker. On decode,
markers absent from the object are missing (NaN), names the model does not have are
returned in ``DecodedPayload.unknown``, other keys are ignored.

Binary (``encode_binary_frame`` / ``decode_binary_frame``), all little-endian::

    offset  size   type      field
    0       4      bytes     magic b"SRF1"
    4       4      uint32    frame number (0xFFFFFFFF = none, decoded as -1)
    8       8      float64   time, seconds
    16      2      uint16    n_markers
    18      12*n   float32   x, y, z of each marker in the model's marker order, metres;
                             NaN = missing

18 + 12 n bytes in all (306 for 24 markers). The layout carries no names: sender and
receiver must agree on the marker order (decode checks the count).

Decoding raises :class:`FrameDecodeError` naming what is wrong.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from streamrec.errors import InputError
from streamrec.events import Frame
from streamrec.marker_names import MarkerIndex

__all__ = [
    "BINARY_MAGIC",
    "DecodedPayload",
    "FrameDecodeError",
    "binary_frame_size",
    "decode_binary_frame",
    "decode_json_frame",
    "decode_payload",
    "encode_binary_frame",
    "encode_json_frame",
]

BINARY_MAGIC = b"SRF1"
_HEADER = struct.Struct("<4sIdH")
_NO_FRAME = 0xFFFFFFFF


class FrameDecodeError(InputError):
    """A payload that is not a frame: the message says what was expected and found."""


class DecodedPayload(NamedTuple):
    """A decoded frame and the names of markers in the payload the model does not have."""

    frame: Frame
    unknown: tuple[str, ...] = ()


def binary_frame_size(n_markers: int) -> int:
    """Bytes of a binary frame with ``n_markers`` markers."""
    return _HEADER.size + 12 * n_markers


def _positions(frame: Frame, n: int | None = None) -> np.ndarray:
    pos = np.asarray(frame.positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or (n is not None and pos.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(n_markers, 3)"
        raise InputError(f"frame positions must be {want}, got shape {pos.shape}")
    return pos


def encode_json_frame(frame: Frame, markers: Sequence[str]) -> bytes:
    """``frame`` as the JSON payload; a marker with any NaN coordinate is ``null``."""
    pos = _positions(frame, len(markers))
    seen = ~np.isnan(pos).any(axis=1)
    values = pos.tolist()
    obj = {
        "time": float(frame.time),
        "frame": int(frame.frame),
        "markers": {m: (values[i] if seen[i] else None) for i, m in enumerate(markers)},
    }
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def decode_json_frame(
    payload: bytes | str,
    markers: Sequence[str],
    *,
    session: str = "default",
    received: float = 0.0,
    index: Mapping[str, int] | None = None,
) -> DecodedPayload:
    """Decode a JSON payload into a frame of the model's ``markers``.

    ``index`` (``{name: position in markers}``) may be passed to save building it per
    frame. ``session`` and ``received`` go into the :class:`Frame` as given.
    """
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise FrameDecodeError(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise FrameDecodeError(f"expected a JSON object, got {type(obj).__name__}")
    t: Any = obj.get("time")
    if not _number(t) or not math.isfinite(t):
        raise FrameDecodeError(f"'time' must be a finite number of seconds, got {t!r}")
    number = obj.get("frame", -1)
    if isinstance(number, bool) or not isinstance(number, int):
        raise FrameDecodeError(f"'frame' must be an integer, got {number!r}")
    entries = obj.get("markers")
    if not isinstance(entries, dict):
        raise FrameDecodeError(
            f"'markers' must be an object of name: [x, y, z] or null, got {entries!r}"
        )
    if index is None:
        index = MarkerIndex(markers)
    pos = np.full((len(markers), 3), np.nan)
    unknown = []
    for name, value in entries.items():
        i = index.get(name)
        if i is None:
            unknown.append(name)
            continue
        if value is None:
            continue
        if not (isinstance(value, list) and len(value) == 3 and all(map(_number, value))):
            raise FrameDecodeError(f"marker {name!r} must be [x, y, z] or null, got {value!r}")
        pos[i] = value
        if np.isinf(pos[i]).any():
            raise FrameDecodeError(f"marker {name!r} has an infinite coordinate: {value!r}")
    return DecodedPayload(Frame(session, float(t), pos, number, received), tuple(unknown))


def encode_binary_frame(frame: Frame) -> bytes:
    """``frame`` in the binary layout (frame number -1 is written as 0xFFFFFFFF)."""
    pos = _positions(frame)
    n = pos.shape[0]
    if n > 0xFFFF:
        raise InputError(f"the binary layout holds at most 65535 markers, got {n}")
    number = _NO_FRAME if frame.frame == -1 else frame.frame
    if not 0 <= number <= _NO_FRAME:
        raise InputError(f"frame number must be -1 or 0..{_NO_FRAME - 1}, got {frame.frame}")
    header = _HEADER.pack(BINARY_MAGIC, number, float(frame.time), n)
    return header + pos.astype("<f4").tobytes()


def decode_binary_frame(
    payload: bytes,
    markers: Sequence[str] | int,
    *,
    session: str = "default",
    received: float = 0.0,
) -> DecodedPayload:
    """Decode a binary payload; ``markers`` (or their count) must match its ``n_markers``."""
    n_model = markers if isinstance(markers, int) else len(markers)
    if len(payload) < _HEADER.size:
        raise FrameDecodeError(
            f"truncated: {len(payload)} bytes, the header alone is {_HEADER.size}"
        )
    magic, number, t, n = _HEADER.unpack_from(payload)
    if magic != BINARY_MAGIC:
        raise FrameDecodeError(f"bad magic {magic!r}, expected {BINARY_MAGIC!r}")
    if n != n_model:
        raise FrameDecodeError(f"{n} markers in the payload, the model has {n_model}")
    if len(payload) != binary_frame_size(n):
        raise FrameDecodeError(
            f"{len(payload)} bytes, expected {binary_frame_size(n)} for {n} markers"
        )
    if not math.isfinite(t):
        raise FrameDecodeError(f"time is {t} (must be a finite number of seconds)")
    with np.errstate(invalid="ignore"):  # a signalling NaN (a corrupt payload) is NaN
        pos = np.frombuffer(payload, "<f4", 3 * n, _HEADER.size).astype(np.float64).reshape(n, 3)
    frame = -1 if number == _NO_FRAME else int(number)
    return DecodedPayload(Frame(session, float(t), pos, frame, received))


def decode_payload(
    payload: bytes,
    layout: str,
    markers: Sequence[str],
    *,
    session: str = "default",
    received: float = 0.0,
    index: Mapping[str, int] | None = None,
) -> DecodedPayload:
    """A message's frame in ``layout`` ``"binary"``, ``"json"`` or ``"auto"`` (binary if it
    starts with :data:`BINARY_MAGIC`, else JSON), as the MQTT and NATS sources carry them."""
    if layout == "binary" or (layout == "auto" and payload.startswith(BINARY_MAGIC)):
        return decode_binary_frame(payload, len(markers), session=session, received=received)
    return decode_json_frame(payload, markers, session=session, received=received, index=index)
