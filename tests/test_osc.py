"""OSC source and codec: real UDP sockets on free loopback ports, raw datagram bytes.

Frames sent by our encoder, by python-osc's builders and by liblo's ``oscsend`` arrive as
equal Frames; every bad datagram is counted and later good frames still arrive.
"""

from __future__ import annotations

import asyncio
import logging
import math
import shutil
import socket
import struct
import subprocess
from collections.abc import Awaitable, Callable, Sequence
from typing import TypeVar

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame
from streamrec.live.codecs.osc import (
    FlatCodec,
    MarkersCodec,
    NotAFrame,
    OscDecodeError,
    QtmCodec,
    encode_bundle,
    encode_message,
    make_codec,
    osc_string,
)
from streamrec.live.sources import OscSource

LIBLO_HINT = "liblo's OSC tools are missing: apt-get install -y liblo-tools"
MARKERS = tuple(f"M{i:02d}" for i in range(24))
T = TypeVar("T")


def run(coro_fn: Callable[[], Awaitable[T]], timeout: float = 10.0) -> T:
    async def main() -> T:
        async with asyncio.timeout(timeout):
            return await coro_fn()

    return asyncio.run(main())


def positions(rng: np.random.Generator, n: int = len(MARKERS), gaps: bool = True) -> np.ndarray:
    """Float32-representable positions (what travels) with a few missing markers."""
    pos = rng.uniform(-2.0, 2.0, (n, 3)).astype(np.float32).astype(np.float64)
    if gaps and n > 2:
        pos[rng.choice(n, 2, replace=False)] = np.nan
    return pos


class Sender:
    def __init__(self, port: int) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def __call__(self, *datagrams: bytes) -> None:
        for d in datagrams:
            self.sock.sendto(d, ("127.0.0.1", self.port))

    def close(self) -> None:
        self.sock.close()


async def take(source: OscSource, n: int, timeout: float = 3.0) -> list[Frame]:
    frames: list[Frame] = []
    if n == 0:
        return frames
    async with asyncio.timeout(timeout):
        async for frame in source:
            frames.append(frame)
            if len(frames) == n:
                break
    return frames


async def settle(source: OscSource, received: int, timeout: float = 3.0) -> None:
    """Wait until the source has seen ``received`` datagrams (without consuming)."""
    async with asyncio.timeout(timeout):
        while source.stats.received < received:
            await asyncio.sleep(0.005)


def assert_frame(frame: Frame, session: str, t: float, pos: np.ndarray, number: int = -1) -> None:
    assert frame.session == session
    assert frame.time == t
    assert frame.frame == number
    assert frame.positions.shape == pos.shape and frame.positions.dtype == np.float64
    np.testing.assert_array_equal(frame.positions, pos)
    assert frame.received > 0


def builder_flat(address: str, t: float, pos: np.ndarray, time_type: str = "f") -> bytes:
    b = OscMessageBuilder(address)
    b.add_arg(t, time_type)
    for v in pos.ravel():
        b.add_arg(float(v), "f")
    return b.build().dgram


def builder_markers_bundle(
    prefix: str,
    pos: np.ndarray,
    names: Sequence[str],
    t: float | None,
    number: int = 0,
    timetag: float = IMMEDIATELY,
) -> bytes:
    bundle = OscBundleBuilder(timetag)  # type: ignore[arg-type]  # typed int, takes float
    if t is not None:
        m = OscMessageBuilder(prefix + "/streamrec/frame")
        m.add_arg(number, "i")
        m.add_arg(t, "f")
        bundle.add_content(m.build())
    for name, row in zip(names, pos, strict=True):
        if np.isnan(row).all():
            continue
        m = OscMessageBuilder(f"{prefix}/streamrec/marker/{name}")
        for v in row:
            m.add_arg(float(v), "f")
        bundle.add_content(m.build())
    return bundle.build().dgram


def builder_qtm_bundle(
    micros: int, frame: int, mm: np.ndarray, names: Sequence[str], extra: bool = True
) -> bytes:
    bundle = OscBundleBuilder(IMMEDIATELY)
    header = OscMessageBuilder("/qtm/data")
    hi, lo = struct.unpack(">ii", struct.pack(">Q", micros))
    for v in (hi, lo, 0, frame, 0, 0, 2):
        header.add_arg(v, "i")
    bundle.add_content(header.build())
    for name, row in zip(names, mm, strict=True):
        m = OscMessageBuilder(f"/qtm/3d/{name}")
        for v in row:
            m.add_arg(float(v), "f")
        bundle.add_content(m.build())
    if extra:  # another component QTM may stream alongside: ignored
        body = OscMessageBuilder("/qtm/6d/body1")
        for v in range(12):
            body.add_arg(float(v), "f")
        bundle.add_content(body.build())
    return bundle.build().dgram


# -- the codecs on raw bytes ------------------------------------------------------------


def test_osc_string_padding_is_osc_1_0() -> None:
    assert osc_string("/a") == b"/a\x00\x00"
    assert osc_string("/abc") == b"/abc\x00\x00\x00\x00"  # always at least one NUL
    assert osc_string(",fff") == b",fff\x00\x00\x00\x00"


def test_flat_encoder_is_byte_identical_to_python_osc() -> None:
    rng = np.random.default_rng(1)
    pos = positions(rng)
    codec = FlatCodec(len(MARKERS))
    assert codec.encode(1.5, pos, time_type="f") == builder_flat("/streamrec/frame", 1.5, pos)
    assert codec.encode(1.5, pos, session="s1") == builder_flat(
        "/s1/streamrec/frame", 1.5, pos, "d"
    )


@pytest.mark.parametrize("n_markers", [1, 2, 24, 57])
def test_fast_flat_decoder_equals_python_osc_on_random_frames(n_markers: int) -> None:
    rng = np.random.default_rng(n_markers)
    codec = FlatCodec(n_markers)
    for k in range(50):
        values = rng.normal(0.0, 3.0, 3 * n_markers)
        values[rng.random(values.size) < 0.1] = np.nan
        if k % 7 == 0:
            values[0] = np.inf
        t = float(rng.uniform(0, 1e5))
        time_type = "fd"[k % 2]
        b = OscMessageBuilder("/streamrec/frame")
        b.add_arg(t, time_type)
        for v in values:
            b.add_arg(float(v), "f")
        data = b.build().dgram
        reference = OscMessage(data).params
        decoded = codec.decode(data)
        assert decoded.time == reference[0]
        np.testing.assert_array_equal(decoded.positions.ravel(), np.array(reference[1:]))
        assert np.isnan(decoded.positions).sum() == sum(math.isnan(v) for v in reference[1:])


def test_flat_decoder_falls_back_to_python_osc_for_doubles() -> None:
    rng = np.random.default_rng(2)
    pos = rng.normal(size=(3, 3))
    b = OscMessageBuilder("/streamrec/frame")
    b.add_arg(2.5, "d")
    for i, v in enumerate(pos.ravel()):
        b.add_arg(float(v), "d" if i % 2 else "f")
    data = b.build().dgram
    decoded = FlatCodec(3).decode(data)
    assert decoded.time == 2.5
    np.testing.assert_array_equal(decoded.positions.ravel(), np.array(OscMessage(data).params[1:]))


def test_flat_decoder_reads_liblo_style_bytes() -> None:
    # what `oscsend - /streamrec/frame dfff 0.5 1.5 nan -2` writes (liblo 0.31)
    data = bytes.fromhex(
        "2f73747265616d7265632f6672616d6500000000"  # "/streamrec/frame" + 4 NULs
        "2c64666666000000"  # ",dfff" + 3 NULs
        "3fe0000000000000"
        "3fc00000"
        "7fc00000"
        "c0000000"
    )
    decoded = FlatCodec(1).decode(data)
    assert decoded.time == 0.5
    assert decoded.positions[0, 0] == 1.5 and math.isnan(decoded.positions[0, 1])
    assert decoded.positions[0, 2] == -2.0


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "not an OSC message"),
        (b"\x00\xff garbage \x13", "not an OSC message"),
        (b"/streamrec/frame", "not NUL-terminated"),
        (osc_string("/streamrec/frame"), "no arguments"),
        (encode_message("/other", "fff", [0.0, 1.0, 2.0]), "unexpected address"),
        (encode_message("/a/b/streamrec/frame", "ffff", [0.0, 1, 2, 3]), "unexpected address"),
        (encode_message("/streamrec/frame", "fff", [0.0, 1.0, 2.0]), "3 arguments, expected 4"),
        (encode_message("/streamrec/frame", "ffffff", [0.0] * 6), "6 arguments, expected 4"),
        (encode_message("/streamrec/frame", "ifff", [0, 1.0, 2.0, 3.0]), "time has OSC type 'i'"),
        (encode_message("/streamrec/frame", "ffsf", [0, 1, "x", 3]), "argument 3 has OSC type"),
        (encode_message("/streamrec/frame", "ffff", [math.nan, 1, 2, 3]), "time is nan"),
        (encode_message("/streamrec/frame", "dfff", [math.inf, 1, 2, 3]), "time is inf"),
        (encode_message("/streamrec/frame", "ffff", [0.0, 1, 2, 3])[:-2], "truncated"),
        (encode_message("/streamrec/frame", "ffff", [0.0, 1, 2, 3]) + b"\x00" * 4, "unexpected"),
        (encode_message("/streamrec/frame", "fdff", [0.0, 1, 2, 3])[:-1], "truncated"),
        (encode_bundle([encode_message("/streamrec/frame", "ffff", [0.0] * 4)]), "bundle"),
    ],
)
def test_flat_decoder_names_what_is_wrong(data: bytes, reason: str) -> None:
    with pytest.raises(OscDecodeError, match=reason):
        FlatCodec(1).decode(data)


def test_markers_codec_round_trip_unknown_and_missing() -> None:
    rng = np.random.default_rng(3)
    pos = positions(rng)
    codec = MarkersCodec(MARKERS)
    decoded = codec.decode(codec.encode(7.25, pos, frame=870, session="bob"))
    assert (decoded.session, decoded.time, decoded.frame) == ("bob", 7.25, 870)
    np.testing.assert_array_equal(decoded.positions, pos)
    # python-osc's bundle: a marker the model lacks, two the bundle lacks, f time
    names = [*MARKERS[2:], "EXTRA"]
    rows = np.vstack([pos[2:], [[1.0, 2.0, 3.0]]])
    decoded = codec.decode(builder_markers_bundle("", rows, names, 1.5, 12))
    assert decoded.unknown == ("EXTRA",) and decoded.frame == 12 and decoded.time == 1.5
    assert np.isnan(decoded.positions[:2]).all()
    np.testing.assert_array_equal(decoded.positions[2:], pos[2:])


def test_markers_codec_takes_the_time_from_the_timetag_without_a_frame_message() -> None:
    rng = np.random.default_rng(4)
    pos = positions(rng, gaps=False)
    codec = MarkersCodec(MARKERS)
    t = 1_700_000_000.25
    decoded = codec.decode(builder_markers_bundle("/p2", pos, MARKERS, None, timetag=t))
    assert decoded.session == "p2" and decoded.frame == -1
    assert decoded.time == pytest.approx(t, abs=1e-6)
    ours = codec.decode(codec.encode(12.5, pos, frame_message=False))
    assert ours.time == pytest.approx(12.5, abs=1e-9)
    with pytest.raises(OscDecodeError, match="immediately"):
        codec.decode(builder_markers_bundle("", pos, MARKERS, None))


def test_markers_codec_reads_nested_bundles() -> None:
    codec = MarkersCodec(["a", "b"])
    inner = encode_bundle([encode_message("/streamrec/marker/b", "fff", [4.0, 5.0, 6.0])])
    outer = encode_bundle(
        [encode_message("/streamrec/frame", "id", [3, 0.5]), inner,
         encode_message("/streamrec/marker/a", "ddd", [1.0, 2.0, 3.0])]
    )  # fmt: skip
    decoded = codec.decode(outer)
    np.testing.assert_array_equal(decoded.positions, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(
    ("elements", "reason"),
    [
        ([], "empty bundle"),
        ([encode_message("/streamrec/marker/a", "fff", [1.0, 2, 3])], "immediately"),
        ([encode_message("/streamrec/frame", "id", [1, 0.0]),
          encode_message("/streamrec/marker/a", "ff", [1.0, 2])], "needs 3 float"),
        ([encode_message("/streamrec/frame", "id", [1, 0.0]),
          encode_message("/streamrec/marker/a", "fif", [1.0, 2, 3.0])], "got fif"),
        ([encode_message("/streamrec/frame", "fi", [0.0, 1])], "i:frame f:time"),
        ([encode_message("/streamrec/frame", "id", [1, math.nan])], "time is nan"),
        ([encode_message("/streamrec/frame", "id", [1, 0.0]),
          encode_message("/somewhere/else", "f", [1.0])], "unexpected address"),
        ([encode_message("/streamrec/frame", "id", [1, 0.0]),
          encode_message("/x/streamrec/marker/a", "fff", [1.0, 2, 3])], "mixes sessions"),
        ([encode_message("/streamrec/frame", "id", [1, 0.0]),
          encode_message("/streamrec/marker/a", "fff", [1.0, 2, 3]),
          encode_message("/streamrec/marker/a", "fff", [1.0, 2, 3])], "twice"),
    ],
)  # fmt: skip
def test_markers_codec_names_what_is_wrong(elements: list[bytes], reason: str) -> None:
    with pytest.raises(OscDecodeError, match=reason):
        MarkersCodec(["a", "b"]).decode(encode_bundle(elements))


def test_markers_codec_rejects_truncated_and_non_bundles() -> None:
    codec = MarkersCodec(["a"])
    good = codec.encode(1.0, np.ones((1, 3)), frame=1)
    for cut in (4, 15, 20, len(good) - 2):
        with pytest.raises(OscDecodeError):
            codec.decode(good[:cut])
    with pytest.raises(OscDecodeError, match="single message"):
        codec.decode(encode_message("/streamrec/marker/a", "fff", [1.0, 2, 3]))
    with pytest.raises(OscDecodeError, match="not an OSC bundle"):
        codec.decode(b"\x01\x02\x03\x04")


def test_qtm_codec_reads_what_qtm_sends() -> None:
    rng = np.random.default_rng(5)
    mm = rng.uniform(-3000, 3000, (len(MARKERS), 3)).astype(np.float32).astype(np.float64)
    mm[4] = np.nan
    micros = 2**32 + 123_456_789  # past the low word: Lo is a negative Int32
    codec = QtmCodec(MARKERS)
    decoded = codec.decode(builder_qtm_bundle(micros, 4321, mm, MARKERS))
    assert decoded.session == "default" and decoded.frame == 4321
    assert decoded.time == pytest.approx(micros * 1e-6, abs=1e-9)
    np.testing.assert_allclose(decoded.positions, mm / 1000.0, rtol=1e-12)
    assert np.isnan(decoded.positions[4]).all()
    # our encoder: all 32 bits set for a missing marker, as QTM's 3D component does
    pos = positions(rng)
    data = codec.encode(3.5, pos, frame=420, session="lab")
    assert b"\xff\xff\xff\xff" * 3 in data
    decoded = codec.decode(data)
    assert (decoded.session, decoded.time, decoded.frame) == ("lab", 3.5, 420)
    np.testing.assert_allclose(decoded.positions, pos, atol=1e-6)
    np.testing.assert_array_equal(np.isnan(decoded.positions), np.isnan(pos))


def test_qtm_codec_residuals_absent_markers_and_control_messages() -> None:
    codec = QtmCodec(["a", "b", "c"])
    header = encode_message("/qtm/data", "iiii", [0, 1_000_000, 0, 9])
    data = encode_bundle(
        [
            header,
            encode_message("/qtm/3d/a", "ffff", [1000.0, 0, 0, 0.7]),
            encode_message("/qtm/3d_res/c", "ffff", [0.0, 2000, 0, 0.3]),
            encode_message("/qtm/3d/zz", "fff", [1.0, 2, 3]),
        ]
    )
    decoded = codec.decode(data)
    assert decoded.time == 1.0 and decoded.unknown == ("zz",)
    np.testing.assert_array_equal(decoded.positions[0], [1.0, 0, 0])
    assert np.isnan(decoded.positions[1]).all()
    np.testing.assert_array_equal(decoded.positions[2], [0, 2.0, 0])
    for address, types, args in [
        ("/qtm/cmd_res", "s", ["QTM RT Interface connected"]),
        ("/qtm/event", "s", ["Capture Started"]),
        ("/qtm/no_data", "", []),
    ]:
        with pytest.raises(NotAFrame, match=address):
            codec.decode(encode_message(address, types, args))
    with pytest.raises(OscDecodeError, match="no /qtm/data"):
        codec.decode(encode_bundle([encode_message("/qtm/3d/a", "fff", [1.0, 2, 3])]))
    with pytest.raises(OscDecodeError, match="Int32"):
        codec.decode(encode_bundle([encode_message("/qtm/data", "ff", [1.0, 2.0])]))
    with pytest.raises(OscDecodeError, match="as bundles"):
        codec.decode(encode_message("/qtm/3d/a", "fff", [1.0, 2, 3]))


def test_bad_options_raise_config_errors() -> None:
    with pytest.raises(ConfigError, match="layout"):
        OscSource(MARKERS, layout="xml")
    with pytest.raises(ConfigError, match="address"):
        OscSource(MARKERS, address="streamrec/frame")
    with pytest.raises(ConfigError, match="port"):
        OscSource(MARKERS, port=70000)
    with pytest.raises(ConfigError, match="queue_size"):
        OscSource(MARKERS, queue_size=0)
    with pytest.raises(ConfigError, match="duplicate"):
        make_codec("markers", ["a", "a"])


# -- the source on real sockets ---------------------------------------------------------


@pytest.mark.parametrize("layout", ["flat", "markers", "qtm"])
def test_round_trip_ours_and_python_osc_arrive_as_equal_frames(layout: str) -> None:
    rng = np.random.default_rng(6)
    frames = [(0.5 + i / 120, positions(rng)) for i in range(6)]

    async def main() -> tuple[list[Frame], OscSource]:
        async with OscSource(MARKERS, port=0, layout=layout) as source:
            send = Sender(source.port)
            codec = make_codec(layout, MARKERS)
            for i, (t, pos) in enumerate(frames):
                if layout == "flat":
                    ours = (
                        codec.encode(t, pos)
                        if i % 2 == 0
                        else builder_flat("/streamrec/frame", t, pos, "d")
                    )
                elif layout == "markers":
                    assert isinstance(codec, MarkersCodec)
                    ours = (
                        codec.encode(t, pos, frame=i)
                        if i % 2 == 0
                        else (builder_markers_bundle("", pos, MARKERS, t, i))
                    )
                else:
                    assert isinstance(codec, QtmCodec)
                    ours = (
                        codec.encode(t, pos, frame=i)
                        if i % 2 == 0
                        else (builder_qtm_bundle(round(t * 1e6), i, pos * 1000, MARKERS))
                    )
                send(ours)
            got = await take(source, len(frames))
            send.close()
        return got, source

    got, source = run(main)
    for i, (frame, (t, pos)) in enumerate(zip(got, frames, strict=True)):
        if layout == "markers" and i % 2:
            t = float(np.float32(t))  # python-osc's builder wrote the time as 'f'
        number = -1 if layout == "flat" else i
        if layout == "qtm":
            assert frame.time == pytest.approx(t, abs=1e-6)
            np.testing.assert_allclose(frame.positions, pos, rtol=1e-6, atol=1e-9)
            assert frame.frame == number
        else:
            assert_frame(frame, "default", t, pos, number)
    assert source.stats.accepted == len(frames) and source.stats.lost == 0


def test_session_prefix_sets_the_frame_session() -> None:
    pos = np.zeros((len(MARKERS), 3))

    async def main() -> list[Frame]:
        async with OscSource(MARKERS, port=0, address="/mocap/frame") as source:
            send = Sender(source.port)
            codec = FlatCodec(len(MARKERS), "/mocap/frame")
            send(codec.encode(1.0, pos), codec.encode(1.0, pos, session="alice"))
            send(builder_flat("/bob/mocap/frame", 1.0, pos))
            send(builder_flat("/streamrec/frame", 2.0, pos))  # not the configured address
            got = await take(source, 3)
            await settle(source, 4)
            send.close()
            assert source.stats.malformed == 1
            return got

    assert [f.session for f in run(main)] == ["default", "alice", "bob"]


def test_malformed_datagrams_are_counted_logged_and_later_frames_arrive(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger="streamrec.live.sources.osc")
    codec = FlatCodec(len(MARKERS))
    pos = np.ones((len(MARKERS), 3))
    good = codec.encode(1.0, pos)
    bad = [
        b"\xde\xad\xbe\xef" * 10,
        b"",
        encode_message("/wrong/address", "ffff", [0.0, 1, 2, 3]),
        encode_message("/streamrec/frame", "fff", [1.0, 2, 3]),
        encode_message("/streamrec/frame", "s" + "f" * 72, ["x", *[0.0] * 72]),
        codec.encode(math.nan, pos),
        good[:-5],
        builder_qtm_bundle(1, 1, pos, MARKERS),
    ]

    async def main() -> OscSource:
        async with OscSource(MARKERS, port=0) as source:
            send = Sender(source.port)
            send(*bad)
            send(good, codec.encode(2.0, pos))
            got = await take(source, 2)
            assert [f.time for f in got] == [1.0, 2.0]
            send.close()
        return source

    source = run(main)
    assert source.stats.malformed == len(bad)
    assert source.stats.received == len(bad) + 2 and source.stats.accepted == 2
    # rate-limited: the first is logged with its reason, the rest summarized later
    lines = [r.getMessage() for r in caplog.records if "malformed" in r.getMessage()]
    assert lines and "not an OSC message" in lines[0] and "from 127.0.0.1:" in lines[0]


def test_each_malformed_reason_is_logged_when_spaced_out(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger="streamrec.live.sources.osc")
    source = OscSource(["a"])
    source._log.interval = 0.0
    cases = {
        b"junk": "not an OSC message",
        encode_message("/streamrec/frame", "ff", [0.0, 1.0]): "2 arguments, expected 4",
        encode_message("/streamrec/frame", "ifff", [0, 1.0, 2.0, 3.0]): "OSC type 'i'",
        encode_message("/streamrec/frame", "ffff", [math.nan, 1, 2, 3]): "time is nan",
    }
    for data in cases:
        source._datagram(data, ("127.0.0.1", 1234))
    text = "\n".join(r.getMessage() for r in caplog.records)
    for reason in cases.values():
        assert reason in text
    assert source.stats.malformed == len(cases)


def test_unknown_markers_are_counted_and_missing_ones_are_nan() -> None:
    names = ("a", "b", "c")

    async def main() -> tuple[list[Frame], OscSource]:
        async with OscSource(names, port=0, layout="markers") as source:
            send = Sender(source.port)
            rows = np.array([[1.0, 2, 3], [7.0, 8, 9], [4.0, 5, 6]])
            send(builder_markers_bundle("", rows, ["a", "x", "c"], 1.0, 1))
            send(builder_markers_bundle("", rows[:1], ["y"], 2.0, 2))
            got = await take(source, 2)
            send.close()
        return got, source

    got, source = run(main)
    np.testing.assert_array_equal(got[0].positions[[0, 2]], [[1, 2, 3], [4, 5, 6]])
    assert np.isnan(got[0].positions[1]).all() and np.isnan(got[1].positions).all()
    assert source.stats.unknown_marker == 2 and source.stats.accepted == 2


def test_duplicate_and_out_of_order_frames_are_counted_and_dropped() -> None:
    codec = FlatCodec(2)
    pos = np.zeros((2, 3))
    times = [("default", 1.0), ("default", 1.0), ("other", 0.5), ("default", 0.9),
             ("other", 0.5), ("default", 1.1), ("other", 0.4), ("other", 0.6)]  # fmt: skip

    async def main() -> tuple[list[Frame], OscSource]:
        async with OscSource(["a", "b"], port=0) as source:
            send = Sender(source.port)
            for session, t in times:
                send(codec.encode(t, pos, session=session))
            await settle(source, len(times))
            got = await take(source, source.stats.accepted)
            send.close()
        return got, source

    got, source = run(main)
    assert [(f.session, f.time) for f in got] == [
        ("default", 1.0), ("other", 0.5), ("default", 1.1), ("other", 0.6)
    ]  # fmt: skip
    assert source.stats.duplicate == 2 and source.stats.out_of_order == 2


def test_queue_overflow_is_counted_not_blocking_and_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger="streamrec.live.sources.osc")
    codec = FlatCodec(1)

    async def main() -> tuple[list[Frame], OscSource]:
        async with OscSource(["a"], port=0, queue_size=5) as source:
            send = Sender(source.port)
            send(*(codec.encode(float(i), np.zeros((1, 3))) for i in range(20)))
            await settle(source, 20)  # nobody consumes meanwhile
            assert source.pending == 5
            got = await take(source, 5)
            send(codec.encode(4.5, np.zeros((1, 3))))
            got += await take(source, 1)
            send.close()
        return got, source

    got, source = run(main)
    assert [f.time for f in got] == [0.0, 1.0, 2.0, 3.0, 4.0, 4.5]
    assert source.stats.dropped == 15 and source.stats.accepted == 6
    assert any("queue full" in r.getMessage() for r in caplog.records)


def test_a_wake_reads_a_few_datagrams_while_the_pipeline_keeps_up_and_many_when_behind() -> None:
    """Keeping up (nothing queued when a datagram comes), a wake reads it and at most
    READ_KEEPING_UP more, so the first frames of a burst go on before the rest are
    decoded; behind (frames still queued), up to DRAIN_DATAGRAMS, so none waits in the
    kernel's buffer. Nothing is lost either way."""
    from streamrec.live.sources.base import READ_KEEPING_UP

    codec = FlatCodec(1)
    n = 6 * READ_KEEPING_UP

    async def main() -> tuple[list[int], list[Frame], OscSource]:
        async with OscSource(["a"], port=0) as source:
            send = Sender(source.port)
            send(*(codec.encode(float(i), np.zeros((1, 3))) for i in range(n)))  # all waiting
            seen: list[int] = []
            for _ in range(200):
                if source.pending and (not seen or seen[-1] != source.pending):
                    seen.append(source.pending)
                if source.pending == n:
                    break
                await asyncio.sleep(0)
            got = await take(source, n)
            send.close()
        return seen, got, source

    seen, got, source = run(main)
    assert seen == [READ_KEEPING_UP + 1, n]  # one short wake, then the rest at once
    assert [f.time for f in got] == [float(i) for i in range(n)]
    assert source.stats.accepted == n


def test_close_ends_the_iteration_after_the_queued_frames() -> None:
    codec = FlatCodec(1)

    async def main() -> tuple[list[float], list[float]]:
        source = OscSource(["a"], port=0)
        await source.start()
        send = Sender(source.port)

        async def consume() -> list[float]:
            return [f.time async for f in source]

        waiting = asyncio.create_task(consume())
        await asyncio.sleep(0.05)
        await source.close()  # the consumer is blocked on an empty queue
        first = await waiting
        # frames queued at close are still delivered, then the stream ends
        again = OscSource(["a"], port=0)
        await again.start()
        send.port = again.port
        send(*(codec.encode(float(i), np.zeros((1, 3))) for i in range(3)))
        await settle(again, 3)
        await again.close()
        second = [f.time async for f in again]
        assert [f async for f in again] == []  # ended stays ended
        send.close()
        return first, second

    assert run(main) == ([], [0.0, 1.0, 2.0])


def test_errors_are_source_errors() -> None:
    async def main() -> None:
        with pytest.raises(SourceError, match="not started"):
            await OscSource(["a"], port=0).__anext__()
        async with OscSource(["a"], port=0) as first:
            with pytest.raises(SourceError, match=f"cannot listen on UDP 127.0.0.1:{first.port}"):
                await OscSource(["a"], port=first.port).start()
            with pytest.raises(SourceError, match="only once"):
                await first.start()

    run(main)


# -- liblo interoperability -----------------------------------------------------------------


def _liblo(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(LIBLO_HINT, pytrace=False)
    return path


def test_frames_sent_with_oscsend_arrive() -> None:
    oscsend = _liblo("oscsend")

    async def main() -> list[Frame]:
        async with OscSource(["a", "b"], port=0) as source:
            port = str(source.port)
            commands = [
                ["/streamrec/frame", "fffffff", "0.5", "1", "2", "3", "4.5", "5", "6"],
                ["/liblo/streamrec/frame", "dffffff", "0.75", "1", "nan", "3", "4", "5", "6"],
                ["/streamrec/frame", "iffffff", "1", "1", "2", "3", "4", "5", "6"],  # bad
                ["/streamrec/frame", "dfddfdf", "1.25", "1", "2", "3", "4", "5", "6"],
            ]
            for args in commands:
                proc = await asyncio.create_subprocess_exec(oscsend, "127.0.0.1", port, *args)
                assert await proc.wait() == 0
            got = await take(source, 3)
            await settle(source, 4)
            assert source.stats.malformed == 1
            return got

    got = run(main)
    assert [(f.session, f.time) for f in got] == [
        ("default", 0.5), ("liblo", 0.75), ("default", 1.25)
    ]  # fmt: skip
    np.testing.assert_array_equal(got[0].positions, [[1, 2, 3], [4.5, 5, 6]])
    assert math.isnan(got[1].positions[0, 1])
    np.testing.assert_array_equal(got[2].positions, [[1, 2, 3], [4, 5, 6]])


def test_oscsend_bytes_decode_like_python_osc() -> None:
    oscsend = _liblo("oscsend")
    args = ["/streamrec/frame", "dffffff", "12.5", "0.1", "-0.2", "nan", "1e-3", "7", "-8"]
    data = subprocess.run([oscsend, "-", *args], capture_output=True, check=True).stdout
    decoded = FlatCodec(2).decode(data)
    reference = OscMessage(data).params
    assert decoded.time == reference[0] == 12.5
    np.testing.assert_array_equal(decoded.positions.ravel(), np.array(reference[1:]))


def test_qtm_streams_only_after_the_handshake_which_is_sent_again_after_silence() -> None:
    """Against a fake QTM that, like QTM, streams only to a client that sent Connect and
    StreamFrames; it then forgets the client (QTM restarted): the source asks again."""
    from fake_qtm import FakeQtm

    markers = ("a", "b")
    pos = np.arange(60.0).reshape(10, 2, 3) * 0.01

    async def main() -> tuple[FakeQtm, list[Frame], int]:
        qtm = FakeQtm(markers, pos, fps=100.0)
        qtm_port = await qtm.start()
        try:
            silent = OscSource(markers, port=0, layout="qtm")  # no handshake: nothing comes
            async with silent:
                await asyncio.sleep(0.3)
                assert silent.stats.received == 0 and qtm.commands == []
            source = OscSource(markers, port=0, layout="qtm", qtm=("127.0.0.1", qtm_port),
                               qtm_resend=0.3)  # fmt: skip
            async with source:
                first = await take(source, 5)
                qtm.forget()
                await asyncio.sleep(0.2)
                while source.pending:
                    await anext(source)
                again = await take(source, 5)  # asked again after 0.3 s without frames
                port = source.port
            await asyncio.sleep(0.1)
        finally:
            await qtm.stop()
        return qtm, first + again, port

    qtm, frames, port = run(main)
    assert len(frames) == 10
    np.testing.assert_allclose(frames[0].positions, pos[0], atol=1e-6)
    connects = [c for c in qtm.commands if c[1:] == ("Connect", port)]
    streams = [c for c in qtm.commands if c[1:] == ("StreamFrames AllFrames 3D",)]
    assert len(connects) >= 2 and len(streams) >= 2
    assert qtm.commands[-1] == ("/qtm", "Disconnect")


@pytest.mark.parametrize("layout", ["markers", "qtm"])
def test_bundles_of_a_kept_layout_decode_as_the_checking_decoder_does(layout: str) -> None:
    """The fast read of a layout seen before equals python-osc's checked parse, frame
    after frame (gaps, sessions, unknown markers), and a same-length bundle of another
    layout is not read with the wrong one."""
    names = ("ab", "cd", "ef")
    rng = np.random.default_rng(3)
    fast = make_codec(layout, names)
    sender = make_codec(layout, (*names, "zz"))  # "zz": a marker the model lacks
    for k in range(60):
        pos = rng.uniform(-2, 2, (4, 3))
        if k % 3 == 0:
            pos[1] = np.nan  # missing: left out (markers) or sent as NaN (qtm)
        session = ("p1", "p2", None)[k % 3]
        data = sender.encode(0.01 * k + 1, pos, frame=k, session=session)
        slow = make_codec(layout, names)._decode_checked(data)  # type: ignore[union-attr]
        got = fast.decode(data)
        assert (got.session, got.time, got.frame, got.unknown) == (
            slow.session, slow.time, slow.frame, slow.unknown,
        )  # fmt: skip
        np.testing.assert_array_equal(got.positions, slow.positions)
    swapped = make_codec(layout, ("cd", "ab", "ef", "zz"))
    data = swapped.encode(9.0, np.arange(12.0).reshape(4, 3), frame=1)
    assert len(data) in fast._cache._layouts  # type: ignore[union-attr]
    got = fast.decode(data)  # metres in, metres out (QTM's mm on the wire)
    np.testing.assert_allclose(got.positions[0], [3.0, 4.0, 5.0], rtol=1e-6)


def test_datagrams_waiting_in_the_socket_at_close_are_part_of_the_stream() -> None:
    """Frames the kernel holds for the source when it is stopped are read, not left in a
    closed socket where nobody counts them."""
    codec = FlatCodec(len(MARKERS))
    rng = np.random.default_rng(5)

    async def main() -> tuple[int, OscSource]:
        source = OscSource(MARKERS, port=0)
        async with source:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", source.port))
                for i in range(300):  # (the event loop gets no turn before close)
                    sock.send(codec.encode(0.01 * (i + 1), positions(rng)))
            await source.close()
            got = [f async for f in source]
        return len(got), source

    n, source = asyncio.run(main())
    assert n == 300 and source.stats.received == 300 and source.stats.lost == 0


def wek_inputs(values: Sequence[float], address: str = "/wek/inputs") -> bytes:
    """A ``/wek/inputs`` message as a program feeding Wekinator builds it."""
    b = OscMessageBuilder(address)
    for v in values:
        b.add_arg(float(v), "f")
    return b.build().dgram


def test_a_program_that_feeds_wekinator_feeds_the_wekinator_layout() -> None:
    """``layout=wekinator``: ``/wek/inputs`` with x, y, z of each marker, timed at arrival
    (Wekinator's inputs carry no time), session ``default``; a wrong count or address is
    malformed, counted, and the frames around it are kept."""
    markers = ("a", "b")

    async def main() -> tuple[list[Frame], OscSource]:
        async with OscSource(markers, port=0, layout="wekinator") as src:
            out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for data in (
                wek_inputs([0.1, 0.2, 0.3, 1.0, 1.1, float("nan")]),
                wek_inputs([0.1, 0.2, 0.3]),  # one marker short
                wek_inputs([0.0] * 6, "/wek/other"),
                wek_inputs([0.4, 0.5, 0.6, 1.4, 1.5, 1.6]),
            ):
                out.sendto(data, ("127.0.0.1", src.port))
                await asyncio.sleep(0.01)
            out.close()
            frames = [await anext(src) for _ in range(2)]
            await asyncio.sleep(0.05)
        return frames, src

    frames, src = run(main)
    np.testing.assert_allclose(frames[0].positions[0], [0.1, 0.2, 0.3], rtol=1e-6)
    assert np.isnan(frames[0].positions[1, 2]) and frames[1].positions[1, 0] == pytest.approx(1.4)
    assert frames[0].session == "default" and frames[1].time > frames[0].time
    assert src.stats.malformed == 2 and src.stats.accepted == 2


def test_the_wekinator_sink_sends_the_motions_class_as_wekinator_does() -> None:
    """``osc://HOST:12000?layout=wekinator``: each motion ``/wek/outputs f:class`` (the
    label's id plus one), candidates left out; it can send nothing else."""
    from streamrec.events import Candidate, Detection
    from streamrec.live.urls import make_sink

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    port = rx.getsockname()[1]
    ids = {"jump": 0, "squat": 4}

    async def main() -> object:
        sink = make_sink(f"osc://127.0.0.1:{port}?layout=wekinator", label_ids=ids)
        async with sink:
            await sink.send(Candidate("squat", 1.0, 0.1, 0.5, 1.2), "p1")
            await sink.send(Detection("squat", "body", 1.0, 2.0, 0.05, 2.3), "p1")
            await sink.send(Detection("jump", "body", 3.0, 4.0, 0.05, 4.3), "p2")
        return sink.stats

    stats = run(main)
    got = [OscMessage(rx.recv(65536)) for _ in range(2)]
    rx.close()
    assert [(m.address, m.params) for m in got] == [
        ("/wek/outputs", [5.0]),
        ("/wek/outputs", [1.0]),
    ]
    assert stats.sent == 2 and stats.skipped == 1  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="wekinator layout sends motions only"):
        make_sink(f"osc://127.0.0.1:{port}?layout=wekinator&events=motion,candidate")
