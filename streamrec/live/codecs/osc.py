"""Encode and decode streamrec's OSC frame layouts, straight from datagram bytes.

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
``wekinator`` (:class:`~streamrec.live.codecs.osc_wekinator.WekinatorCodec`)
    Wekinator's inputs, ``/wek/inputs`` with x, y, z of every marker as floats (no time:
    the arrival's; no session), so a program that feeds Wekinator feeds streamrec.
``kinectv2osc``, ``osceleton`` (:mod:`~streamrec.live.codecs.osc_kinect`)
    What the Kinect OSC bridges send: KinectV2-OSC's ``/bodies/ID/joints/JOINT`` messages
    (assembled into frames) and OSCeleton's ``/joint s i fff`` bundles.

Every layout takes an optional session prefix: ``/SESSION/streamrec/frame`` gives session
``SESSION``; without one the session is ``"default"``. Bundles are parsed with python-osc
(``OscBundle`` / ``OscMessage``); only ``flat`` has the hand-written fast path, which gives
values identical to python-osc's (both widen the big-endian float32 exactly).

The code lives in :mod:`~streamrec.live.codecs.osc_wire` (wire primitives, errors),
:mod:`~streamrec.live.codecs.osc_flat`, :mod:`~streamrec.live.codecs.osc_markers`,
:mod:`~streamrec.live.codecs.osc_qtm` (the layouts) and
:mod:`~streamrec.live.codecs.osc_bundles` (the bundle layouts' cache); this module
re-exports them and picks a layout's codec (:func:`make_codec`).
"""

from __future__ import annotations

from collections.abc import Sequence

from streamrec.errors import ConfigError
from streamrec.live.codecs.osc_flat import FlatCodec
from streamrec.live.codecs.osc_kinect import KinectV2OscCodec, OsceletonCodec
from streamrec.live.codecs.osc_markers import MarkersCodec
from streamrec.live.codecs.osc_qtm import QTM_TAKE_EVENTS, QtmCodec, qtm_take_end
from streamrec.live.codecs.osc_wekinator import WekinatorCodec
from streamrec.live.codecs.osc_wire import (
    DecodedFrame,
    NotAFrame,
    OscDecodeError,
    check_address,
    check_markers,
    encode_bundle,
    encode_message,
    osc_string,
)
from streamrec.live.sessions import DEFAULT_SESSION, check_session

__all__ = [
    "DEFAULT_SESSION",
    "LAYOUTS",
    "QTM_TAKE_EVENTS",
    "Codec",
    "DecodedFrame",
    "FlatCodec",
    "KinectV2OscCodec",
    "MarkersCodec",
    "NotAFrame",
    "OscDecodeError",
    "OsceletonCodec",
    "QtmCodec",
    "check_address",
    "check_session",
    "encode_bundle",
    "encode_message",
    "make_codec",
    "osc_string",
    "qtm_take_end",
]

LAYOUTS = ("flat", "markers", "qtm", "wekinator", "kinectv2osc", "osceleton")

Codec = FlatCodec | MarkersCodec | QtmCodec | WekinatorCodec | KinectV2OscCodec | OsceletonCodec


def make_codec(
    layout: str,
    markers: Sequence[str],
    address: str = "/streamrec/frame",
    marker_address: str = "/streamrec/marker",
) -> Codec:
    """The codec of ``layout`` (one of :data:`LAYOUTS`) for the model's ``markers``."""
    if layout == "flat":
        names = check_markers(markers)
        return FlatCodec(len(names), address)
    if layout == "markers":
        return MarkersCodec(markers, address, marker_address)
    if layout == "qtm":
        return QtmCodec(markers)
    if layout == "kinectv2osc":
        return KinectV2OscCodec(markers)
    if layout == "osceleton":
        return OsceletonCodec(markers)
    if layout == "wekinator":
        names = check_markers(markers)
        wek = "/wek/inputs" if address == "/streamrec/frame" else address
        return WekinatorCodec(len(names), wek)
    raise ConfigError(f"unknown OSC layout {layout!r}: expected one of {', '.join(LAYOUTS)}")
