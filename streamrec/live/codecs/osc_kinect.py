"""The Kinect OSC bridges' layouts: what KinectV2-OSC and OSCeleton send, read as they are.

``kinectv2osc`` (:class:`KinectV2OscCodec`)
    microcosm's KinectV2-OSC (Kinect for Windows SDK 2.0): per tracked body and frame,
    one message per joint, ``/bodies/ID/joints/JOINT fff`` (metres; some versions add a
    tracking state string), then ``/bodies/ID/hands/Left`` and ``/bodies/ID/hands/Right``
    (``ss``, hand state and confidence). Not bundled: the codec assembles a body's frame
    from its joint messages and gives it when the ``Left`` hand message closes it (or
    when one of its joints comes again: the next frame began without one). The session
    is ``body`` + the body's tracking ID; a joint sent ``NotTracked`` is NaN.
``osceleton`` (:class:`OsceletonCodec`)
    Sensebloom's OSCeleton (OpenNI): one bundle per user and frame of ``/joint s i fff``
    (joint name, user ID, x, y, z); joints under OpenNI's confidence 0.5 are not sent
    (NaN). OSCeleton normalises real-world millimetres as ``x = (1280 - X) / 2560``,
    ``y = (1280 - Y) / 2560``, ``z = Z / 1280``; the codec inverts that (with its default
    multipliers and offsets) to metres. ``/new_user``, ``/new_skel`` carry no frame;
    ``/lost_user i`` ends the user's take. The session is ``user`` + the user ID.

Neither bridge sends a time: a frame is timed when its first message arrived (this
machine's monotonic clock). Joints are matched to the model's markers by name; a model
trained on Kinect v1 names (MSR Action3D, MSRC-12: ``ShoulderCenter``, ``HipCenter``)
reads both bridges through the name tables below.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Sequence

import numpy as np

from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
from streamrec.live.codecs.osc_wire import (
    BUNDLE,
    DecodedFrame,
    NotAFrame,
    OscDecodeError,
    check_markers,
    checked_params,
    encode_bundle,
    encode_message,
    parse_bundle,
    parse_message,
    type_letter,
)
from streamrec.live.sessions import session_problem
from streamrec.marker_names import MarkerIndex

__all__ = ["KINECT_V1_NAMES", "KinectV2OscCodec", "OsceletonCodec"]

#: A bridge's joint name -> the Kinect v1 name a model of Kinect v1 takes calls it, where
#: they differ (Kinect v2's JointType names; OpenNI's, as OSCeleton spells them).
KINECT_V1_NAMES = {
    "SpineBase": "HipCenter", "SpineMid": "Spine", "SpineShoulder": "ShoulderCenter",
    "head": "Head", "neck": "ShoulderCenter", "torso": "Spine", "waist": "HipCenter",
    "l_shoulder": "ShoulderLeft", "l_elbow": "ElbowLeft", "l_wrist": "WristLeft",
    "l_hand": "HandLeft", "l_hip": "HipLeft", "l_knee": "KneeLeft", "l_ankle": "AnkleLeft",
    "l_foot": "FootLeft", "r_shoulder": "ShoulderRight", "r_elbow": "ElbowRight",
    "r_wrist": "WristRight", "r_hand": "HandRight", "r_hip": "HipRight", "r_knee": "KneeRight",
    "r_ankle": "AnkleRight", "r_foot": "FootRight",
}  # fmt: skip


class _Joints:
    """Joint names -> the model's marker index (its own name first, else the Kinect v1
    name), remembered; the names none matches are reported once each."""

    def __init__(self, markers: Sequence[str]) -> None:
        self.markers = check_markers(markers)
        self._index = MarkerIndex(self.markers)
        self._known: dict[str, int] = {}

    def __call__(self, name: str) -> int:
        i = self._known.get(name)
        if i is None:
            found = self._index.get(name)
            if found is None and name in KINECT_V1_NAMES:
                found = self._index.get(KINECT_V1_NAMES[name])
            i = -1 if found is None else found
            if len(self._known) < 4096:
                self._known[name] = i
        return i


def _ident(session: str | None, prefix: str, default: str, digits: bool = False) -> str:
    """The bridge's body / user ID that decodes back to ``session``."""
    if session is None:
        return default
    ident = session[len(prefix) :] if session.startswith(prefix) else session
    return ident if ident and (ident.isdigit() or not digits) else default


def _session(prefix: str, ident: object) -> str:
    name = f"{prefix}{ident}"
    if session_problem(name) is not None:
        raise OscDecodeError(f"{prefix} ID {ident!r} does not make a session name")
    return name


class KinectV2OscCodec:
    """``/bodies/ID/joints/JOINT fff[s]`` messages assembled into frames (module docstring).

    :meth:`decode` returns a frame once a body's frame is complete and None for a joint
    message it holds (:attr:`held` counts them; ``parts`` in the source's stats)."""

    layout = "kinectv2osc"

    def __init__(self, markers: Sequence[str], max_bodies: int = 64) -> None:
        self._joints = _Joints(markers)
        self.markers = self._joints.markers
        self.max_bodies = max_bodies
        # session -> (time of its first message, positions, joints seen, unknown names)
        self._open: dict[str, tuple[float, np.ndarray, set[int], list[str]]] = {}

    def encode(self, positions: np.ndarray, *, session: str | None = None) -> list[bytes]:
        """The datagrams KinectV2-OSC sends for one body's frame (``body`` + ID of
        ``session``, else the session itself as the ID): each marker as a joint (NaN:
        ``NotTracked``), then both hands."""
        ident = _ident(session, "body", "1")
        out = []
        for name, xyz in zip(self.markers, np.asarray(positions, np.float64), strict=True):
            seen = bool(np.isfinite(xyz).all())
            values = [*(xyz.tolist() if seen else (0.0, 0.0, 0.0)), "Tracked" if seen else
                      "NotTracked"]  # fmt: skip
            out.append(encode_message(f"/bodies/{ident}/joints/{name}", "fffs", values))
        for hand in ("Left", "Right"):
            out.append(encode_message(f"/bodies/{ident}/hands/{hand}", "ss", ["Unknown", "Low"]))
        return out

    def decode(self, data: bytes) -> DecodedFrame | None:
        if data.startswith(BUNDLE):
            raise OscDecodeError("kinectv2osc takes single messages, not bundles")
        msg = parse_message(data)
        parts = msg.address.split("/")
        if len(parts) != 5 or parts[1] != "bodies" or parts[3] not in ("joints", "hands"):
            raise OscDecodeError(
                f"unexpected address {msg.address!r}, expected /bodies/ID/joints/JOINT or "
                "/bodies/ID/hands/HAND"
            )
        session = _session("body", parts[2])
        if parts[3] == "hands":
            if parts[4] == "Left" and session in self._open:
                return self._close(session)
            raise NotAFrame(f"{msg.address}: a hand state")
        params = checked_params(msg)
        xyz, state = params[:3], params[3:]
        if len(params) not in (3, 4) or any(type(v) is not float for v in xyz) or (
            state and not isinstance(state[0], str)
        ):  # fmt: skip
            types = "".join(type_letter(p) for p in params) or "none"
            raise OscDecodeError(f"{msg.address}: a joint needs fff or fffs, got {types}")
        done = None
        i = self._joints(parts[4])
        pending = self._open.get(session)
        if pending is not None and i >= 0 and i in pending[2]:
            done = self._close(session)  # the joint again: the next frame began
            pending = None
        if pending is None:
            if len(self._open) >= self.max_bodies:  # bodies that left mid-frame
                self._open.pop(next(iter(self._open)))
            pending = (_time.monotonic(), np.full((len(self.markers), 3), np.nan), set(), [])
            self._open[session] = pending
        if i < 0:
            pending[3].append(parts[4])
        elif not (state and state[0] == "NotTracked"):
            pending[1][i] = xyz
            pending[2].add(i)
        return done

    def _close(self, session: str) -> DecodedFrame:
        t, pos, _, unknown = self._open.pop(session)
        if np.isinf(pos).any():
            raise OscDecodeError(f"body {session}: an infinite coordinate")
        return DecodedFrame(session, t, -1, pos, tuple(unknown))

    def pending(self) -> list[DecodedFrame]:
        """The frames begun and not closed (at the end of the stream)."""
        return [self._close(s) for s in list(self._open)]


class OsceletonCodec:
    """``/joint s i fff`` bundles, one per user and frame (module docstring)."""

    layout = "osceleton"

    def __init__(self, markers: Sequence[str]) -> None:
        self._joints = _Joints(markers)
        self.markers = self._joints.markers
        self.bundle_limits = (MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS)

    def encode(self, positions: np.ndarray, *, session: str | None = None) -> bytes:
        """The bundle OSCeleton sends for one user's frame (``user`` + ID of ``session``,
        else user 1): each marker seen, normalised as OSCeleton does."""
        user = int(_ident(session, "user", "1", digits=True))
        joints = []
        for name, (x, y, z) in zip(self.markers, np.asarray(positions).tolist(), strict=True):
            if not all(map(math.isfinite, (x, y, z))):
                continue  # (OSCeleton sends no joint under OpenNI's confidence 0.5)
            xyz = [(1.28 - x) / 2.56, (1.28 - y) / 2.56, z / 1.28]
            joints.append(encode_message("/joint", "sifff", [name, user, *xyz]))
        return encode_bundle(joints)

    def decode(self, data: bytes) -> DecodedFrame:
        if data.startswith(BUNDLE):
            _, messages = parse_bundle(data, self.bundle_limits)
        else:
            messages = [parse_message(data)]
        head = messages[0]
        if head.address in ("/new_user", "/new_skel", "/lost_user"):
            params = checked_params(head)
            if len(params) != 1 or type(params[0]) is not int:
                raise OscDecodeError(f"{head.address}: needs one int, the user ID")
            user = _session("user", params[0])
            raise NotAFrame(
                f"{head.address} {params[0]}",
                session=user,
                ends_take="OSCeleton lost the user" if head.address == "/lost_user" else "",
            )
        pos = np.full((len(self.markers), 3), np.nan)
        session: str | None = None
        unknown: list[str] = []
        for msg in messages:
            if msg.address != "/joint":
                raise OscDecodeError(f"unexpected address {msg.address!r}, expected /joint")
            params = checked_params(msg)
            types = "".join(type_letter(p) for p in params)
            if types != "sifff":
                raise OscDecodeError(f"/joint needs sifff (name, user, x, y, z), got {types}")
            joint = str(params[0])
            x, y, z = (float(v) for v in params[2:])  # type: ignore[arg-type]
            here = _session("user", params[1])
            if session not in (None, here):
                raise OscDecodeError(f"one bundle holds joints of {session} and {here}")
            session = here
            i = self._joints(joint)
            if i < 0:
                unknown.append(joint)
                continue
            pos[i] = ((1280.0 - 2560.0 * x) * 1e-3, (1280.0 - 2560.0 * y) * 1e-3, 1.28 * z)
        if np.isinf(pos).any():
            raise OscDecodeError(f"{session}: an infinite coordinate")
        assert session is not None  # (a bundle holds at least one message)
        return DecodedFrame(session, _time.monotonic(), -1, pos, tuple(unknown))
