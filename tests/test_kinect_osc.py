"""The Kinect OSC bridges' layouts (``kinectv2osc``, ``osceleton``) on a real loopback UDP
socket, fed the messages each bridge sends, built by python-osc's own builders."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from streamrec.events import Frame
from streamrec.live.codecs.osc import OscDecodeError, make_codec
from streamrec.live.sources.osc import OscSource


def message(address: str, *args: object) -> OscMessageBuilder:
    b = OscMessageBuilder(address)
    for a in args:
        b.add_arg(a, "f" if isinstance(a, float) else "i" if isinstance(a, int) else "s")
    return b


def dgram(address: str, *args: object) -> bytes:
    return message(address, *args).build().dgram


def bundle(*messages: OscMessageBuilder) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        b.add_content(m.build())  # type: ignore[arg-type]
    return b.build().dgram


KINECT_V2 = ("SpineBase", "SpineMid", "Neck", "Head", "HandLeft", "ThumbRight")


def body_frame(body: int, pos: np.ndarray, hands: bool = True, lost: int = -1) -> list[bytes]:
    """What KinectV2-OSC sends for one body in one frame: each joint, then both hands."""
    out = []
    for j, name in enumerate(KINECT_V2):
        state = "NotTracked" if j == lost else "Tracked"
        out.append(dgram(f"/bodies/{body}/joints/{name}", *map(float, pos[j]), state))
    if hands:
        out += [dgram(f"/bodies/{body}/hands/Left", "Open", "High"),
                dgram(f"/bodies/{body}/hands/Right", "Closed", "Low")]  # fmt: skip
    return out


async def feed(layout: str, markers: tuple[str, ...], datagrams: list[bytes],
               n: int) -> tuple[list[Frame], OscSource]:  # fmt: skip
    async with OscSource(markers, port=0, layout=layout) as src:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            for d in datagrams:
                out.sendto(d, ("127.0.0.1", src.port))
                await asyncio.sleep(0.0005)
        got = [await asyncio.wait_for(anext(src), 5) for _ in range(n)]
        while src.stats.received < len(datagrams):
            await asyncio.sleep(0.01)
    async for f in src:  # what the close gave (frames begun)
        got.append(f)
    return got, src


def test_kinectv2osc_assembles_each_bodys_joints_into_frames_in_v1_names_too() -> None:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1, 1, (4, len(KINECT_V2), 3)).astype(np.float32).astype(np.float64)
    datagrams = []
    for k in range(3):  # two bodies, interleaved as the SDK gives them
        datagrams += body_frame(7205, pos[k], lost=3 if k == 1 else -1)
        datagrams += body_frame(42, pos[k + 1])
    datagrams += body_frame(7205, pos[3], hands=False)  # the last frame: never closed
    # a Kinect v1 model (MSR Action3D's names): SpineBase is its HipCenter, SpineMid Spine
    markers = ("HipCenter", "Spine", "Head", "HandLeft", "HandRight")
    got, src = asyncio.run(feed("kinectv2osc", markers, datagrams, 6))
    assert len(got) == 7 and [f.session for f in got[:2]] == ["body7205", "body42"]
    for i, f in enumerate(got):
        k = i // 2 + (f.session == "body42")
        want = np.full((5, 3), np.nan)
        want[[0, 1, 2, 3]] = pos[k][[0, 1, 3, 4]]
        if f.session == "body7205" and k == 1:
            want[2] = np.nan  # its head was NotTracked
        np.testing.assert_array_equal(f.positions, want)
    s = src.stats
    assert s.accepted == 7 and s.malformed == 0 and s.ignored == 6  # the Right hands
    assert s.unknown_marker == 2 * 7  # Neck, ThumbRight in every frame
    assert s.accounted == s.received == len(datagrams)


def test_kinectv2osc_without_hand_messages_a_joint_again_closes_the_frame() -> None:
    pos = np.arange(3 * len(KINECT_V2) * 3, dtype=np.float64).reshape(3, -1, 3) / 100
    datagrams = [d for k in range(3) for d in body_frame(1, pos[k], hands=False)]
    datagrams.insert(3, dgram("/bodies/1/joints/Head", 1.0, 2.0))  # two floats: malformed
    got, src = asyncio.run(feed("kinectv2osc", KINECT_V2, datagrams, 2))
    assert len(got) == 3
    for k, f in enumerate(got):
        np.testing.assert_allclose(f.positions, pos[k].astype(np.float32), rtol=1e-6)
    assert src.stats.malformed == 1 and src.stats.accounted == len(datagrams)


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (dgram("/skeleton/1/joints/Head", 0.0, 0.0, 0.0), "expected /bodies/ID/joints/JOINT"),
        (dgram("/bodies/1/joints/Head", 0.0, 0.0, "x"), "a joint needs fff or fffs, got ffs"),
        (bundle(message("/bodies/1/joints/Head", 0.0, 0.0, 0.0)), "not bundles"),
        (dgram("/bodies/a b/joints/Head", 0.0, 0.0, 0.0), "does not make a session name"),
    ],
)
def test_kinectv2osc_names_what_is_wrong(data: bytes, reason: str) -> None:
    with pytest.raises(OscDecodeError, match=reason):
        make_codec("kinectv2osc", KINECT_V2).decode(data)


def osceleton(user: int, joints: dict[str, tuple[float, float, float]]) -> bytes:
    return bundle(*(message("/joint", name, user, *xyz) for name, xyz in joints.items()))


def normalised(xyz_mm: np.ndarray) -> tuple[float, float, float]:
    """OSCeleton's normalisation of real-world millimetres (its default multipliers)."""
    x, y, z = xyz_mm
    return (1280 - x) / 2560, (1280 - y) / 2560, z * 7.8125 / 10000


def test_osceleton_bundles_are_frames_in_metres_and_a_lost_user_ends_the_take() -> None:
    mm = np.array([[100.0, 600.0, 2000.0], [-250.0, 300.0, 2100.0], [50.0, -700.0, 1900.0]])
    names = ("head", "l_hand", "r_foot")
    frame = {n: normalised(p) for n, p in zip(names, mm, strict=True)}
    datagrams = [
        bundle(message("/new_user", 3)),
        bundle(message("/new_skel", 3)),
        osceleton(3, frame),
        osceleton(3, {**{k: v for k, v in frame.items() if k != "head"}, "l_collar": (0.5,) * 3}),
        bundle(message("/joint", "head", 3, 0.5, 0.5)),  # a coordinate short: malformed
        bundle(message("/lost_user", 3)),
    ]
    markers = ("Head", "HandLeft", "FootRight", "HandRight")  # Kinect v1 names
    got, src = asyncio.run(feed("osceleton", markers, datagrams, 3))
    frames = [f for f in got if not f.end_of_take]
    assert [f.session for f in got] == ["user3"] * 3 and got[2].end_of_take
    want = np.vstack([mm * 1e-3, [[np.nan] * 3]])
    np.testing.assert_allclose(frames[0].positions, want, atol=2e-6)  # (float32 on the wire)
    assert np.isnan(frames[1].positions[0]).all()  # head not sent (under OpenNI's 0.5)
    s = src.stats
    assert s.malformed == 1 and s.unknown_marker == 1 and s.ignored == 3 and s.takes_ended == 1
