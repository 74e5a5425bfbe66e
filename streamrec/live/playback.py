"""Play a recording onto OSC, MQTT or NATS as a motion-capture system would stream it.

The logic of the replay tool, importable from the installed package (the repository's
``tools/replay`` is a thin wrapper around :func:`main`)::

    python -m streamrec.live.playback RECORDING --to URL [--rate R] [--loop] [--session S]

``--to`` takes the URLs ``streamrec run --source`` reads, parsed by the same code
(:func:`~streamrec.live.url_parsing.parse_source`), so whatever ``run`` can read from,
replay can send to:

* ``osc://HOST:PORT?layout=flat|markers|qtm|kinectv2osc|osceleton`` (``&address=...``
  for ``flat`` and ``markers``): one OSC datagram per frame, see
  :mod:`streamrec.live.codecs.osc`; ``qtm`` sends what Qualisys Track Manager sends
  (millimetres, microsecond timestamps), ``kinectv2osc`` and ``osceleton`` what those
  Kinect bridges send (a message per joint; a normalised bundle per user).
* ``mqtt[s]://[USER@]HOST[:PORT]/TOPIC?payload=json|binary&qos=0|1|2`` (logins and TLS as
  :mod:`streamrec.live.mqtt_security` says): one message per frame on ``TOPIC`` (default
  ``mocap/+/frame``, the session in place of ``+``), payloads of
  :mod:`streamrec.live.codecs.frames`.
* ``nats://HOST[:4222][,HOST2...]/SUBJECT?payload=json|binary`` (default
  ``mocap.*.frame``, the session in place of ``*``; ``pip install 'streamrec[nats]'``).

Frames carry the recording's own times (and frame indices); ``--rate`` scales the pace
(``2`` = twice real time, ``0`` = as fast as possible); a replay that falls more than a
second behind says so, and the summary gives the rate achieved. A progress bar goes to
stderr on a terminal. Exit status: 0 done, 1 network failure, 2 bad options or recording,
130 on Ctrl-C. :func:`play` is the coroutine behind it, for use in a running event loop.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol
from urllib.parse import parse_qs

from streamrec.errors import ConfigError, RecordingError, SourceError, StreamrecError
from streamrec.events import Frame
from streamrec.formats import read_recording
from streamrec.live.codecs.frames import encode_binary_frame, encode_json_frame
from streamrec.live.codecs.osc import (
    DEFAULT_SESSION,
    FlatCodec,
    KinectV2OscCodec,
    OsceletonCodec,
    check_session,
    make_codec,
)
from streamrec.live.mqtt_security import MqttSecurity, fatal_connect_error
from streamrec.live.sinks.osc import UdpSender
from streamrec.live.sources.replay import ReplaySource
from streamrec.live.url_parsing import parse_source
from streamrec.recording import Recording

if TYPE_CHECKING:
    import aiomqtt

PROG = "python -m streamrec.live.playback"


class UsageError(Exception):
    """A bad option: printed as ``PROG: error: ...`` with exit status 2."""


#: The URLs ``--to`` takes: those ``streamrec run --source`` reads, and what of their query
#: means something to a sender (the rest is the receiver's business and refused).
TARGET_FORMS = (
    "osc://HOST:PORT?layout=flat|markers|qtm|kinectv2osc|osceleton, mqtt[s]://[USER@]HOST[:PORT]/mocap/+/frame"
    "?payload=json|binary&qos=0|1|2 or nats://HOST[:PORT][,HOST2...]/mocap.*.frame"
    "?payload=json|binary"
)
_SENDER_OPTIONS = {
    "osc": ("layout", "address"),
    "mqtt": ("payload", "qos", "password_env"),
    "mqtts": ("payload", "qos", "password_env", "ca", "cert", "key"),
    "nats": ("payload",),
}


@dataclass(frozen=True)
class Target:
    """Where ``--to`` sends: ``scheme`` ``osc``, ``mqtt``, ``mqtts`` or ``nats``; ``topic``
    the MQTT topic or NATS subject with the session in its wildcard level; ``servers`` the
    NATS servers; ``security`` an MQTT login and TLS."""

    scheme: str
    host: str
    port: int
    options: dict[str, str] = field(default_factory=dict)
    topic: str = ""
    servers: tuple[str, ...] = ()
    security: MqttSecurity | None = None

    @property
    def where(self) -> str:
        if self.scheme == "nats":
            return (
                f"nats://{','.join(s.removeprefix('nats://') for s in self.servers)}/{self.topic}"
            )
        where = f"{self.scheme}://{self.host}:{self.port}"
        return f"{where}/{self.topic}" if self.topic else where


def parse_target(url: str, session: str = DEFAULT_SESSION) -> Target:
    """Check ``--to URL`` (a URL ``streamrec run --source`` reads, parsed as it parses it:
    logins, TLS and NATS clusters alike) and return where it sends ``session``'s frames;
    :class:`UsageError` says what is wrong."""
    scheme = url.partition(":")[0].lower() if ":" in url else ""
    if scheme not in _SENDER_OPTIONS:
        raise UsageError(f"--to {url!r}: unknown scheme {scheme or '(none)'!r}; use {TARGET_FORMS}")
    query = url.partition("?")[2]
    given = {k for k in parse_qs(query.replace("+", "%2B"), keep_blank_values=True)}
    extra = sorted(given - set(_SENDER_OPTIONS[scheme]))
    if extra:
        raise UsageError(
            f"--to URL {url!r}: unknown option {extra[0]!r} for a sender to {scheme}:// "
            f"(known: {', '.join(_SENDER_OPTIONS[scheme])})"
        )
    try:
        spec = parse_source(url, role="--to")
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    options = {k: v for k, v in spec.options.items() if k in _SENDER_OPTIONS[scheme]}
    if scheme == "osc":
        if spec.port == 0:
            raise UsageError(f"--to URL {url!r}: port 0 means any free port; give the receiver's")
        return Target(scheme, spec.host, spec.port, options)
    if options.get("payload", "auto") == "auto":
        options["payload"] = "json"
    separator, wildcard = (".", "*") if scheme == "nats" else ("/", "+")
    levels = spec.path.split(separator)
    if any(level in ("#", ">") for level in levels):
        raise UsageError(
            f"--to URL {url!r}: {spec.path!r} is a filter of many topics; name one, or put "
            f"{wildcard!r} where the session goes"
        )
    topic = separator.join(session if level == wildcard else level for level in levels)
    if scheme == "nats":
        return Target(scheme, "", 0, options, topic, spec.servers)
    options.setdefault("qos", "0")
    return Target(scheme, spec.host, spec.port, options, topic, security=spec.security)


class Publisher(Protocol):
    async def open(self) -> None: ...

    async def send(self, frame: Frame) -> None: ...

    async def close(self) -> None: ...


class OscPublisher:
    def __init__(self, target: Target, markers: tuple[str, ...], session: str) -> None:
        self.target = target
        self.layout = target.options["layout"]
        self.session = None if session == DEFAULT_SESSION else session
        address = target.options.get("address", "/streamrec/frame")
        self.codec = make_codec(self.layout, markers, address)
        self.sender = UdpSender(target.host, target.port)

    async def open(self) -> None:
        await self.sender.open()

    async def send(self, frame: Frame) -> None:
        codec = self.codec
        if isinstance(codec, KinectV2OscCodec):  # a message per joint, as the bridge does
            for data in codec.encode(frame.positions, session=self.session):
                await self.sender.send(data)
            return
        if isinstance(codec, OsceletonCodec):
            data = codec.encode(frame.positions, session=self.session)
        elif isinstance(codec, FlatCodec):
            data = codec.encode(frame.time, frame.positions, session=self.session)
        else:
            data = codec.encode(
                frame.time, frame.positions, frame=frame.frame, session=self.session
            )
        await self.sender.send(data)

    async def close(self) -> None:
        await self.sender.close()


def _payload(target: Target, markers: tuple[str, ...], frame: Frame) -> bytes:
    if target.options["payload"] == "binary":
        return encode_binary_frame(frame)
    return encode_json_frame(frame, markers)


class MqttPublisher:
    """Frames to an MQTT broker, logged in and over TLS as ``run``'s MQTT source would
    be (:mod:`streamrec.live.mqtt_security`, :func:`~streamrec.live.mqtt_connection.new_client`)."""

    def __init__(self, target: Target, markers: tuple[str, ...]) -> None:
        self.target = target
        self.markers = markers
        self.qos = int(target.options["qos"])
        self._client: aiomqtt.Client | None = None

    async def open(self) -> None:
        import aiomqtt

        from streamrec.live.mqtt_connection import diagnose_port, new_client

        t = self.target
        security = t.security or MqttSecurity()
        client = new_client(t.host, t.port, security, timeout=5.0)
        try:
            await client.__aenter__()
        except aiomqtt.MqttError as exc:
            hint = fatal_connect_error(exc) or diagnose_port(t.host, t.port, security.tls)
            raise SourceError(
                f"cannot connect to the MQTT broker {t.host}:{t.port}: {exc}"
                + (f" ({hint})" if hint else "")
            ) from exc
        self._client = client

    async def send(self, frame: Frame) -> None:
        import aiomqtt

        assert self._client is not None
        try:
            await self._client.publish(
                self.target.topic, _payload(self.target, self.markers, frame), qos=self.qos
            )
        except aiomqtt.MqttError as exc:
            raise SourceError(f"MQTT publish to {self.target.topic!r} failed: {exc}") from exc

    async def close(self) -> None:
        import aiomqtt

        client, self._client = self._client, None
        if client is not None:
            with contextlib.suppress(aiomqtt.MqttError):
                await client.__aexit__(None, None, None)


class NatsPublisher:
    """Frames to a NATS server or cluster (nats-py, ``pip install 'streamrec[nats]'``),
    flushed at the end."""

    def __init__(self, target: Target, markers: tuple[str, ...]) -> None:
        self.target = target
        self.markers = markers
        self._nc: Any = None

    async def open(self) -> None:
        try:
            import nats
        except ImportError as exc:
            raise SourceError("--to nats:// needs nats-py: pip install 'streamrec[nats]'") from exc
        servers = list(self.target.servers)
        try:
            self._nc = await asyncio.wait_for(
                nats.connect(servers=servers, connect_timeout=5.0, allow_reconnect=False,
                             name="streamrec-replay"),
                10.0,
            )  # fmt: skip
        except Exception as exc:
            raise SourceError(
                f"cannot connect to the NATS server {','.join(servers)}: "
                f"{type(exc).__name__}: {exc}"
            ) from exc

    async def send(self, frame: Frame) -> None:
        try:
            await self._nc.publish(self.target.topic, _payload(self.target, self.markers, frame))
        except Exception as exc:
            raise SourceError(f"NATS publish to {self.target.topic!r} failed: {exc}") from exc

    async def close(self) -> None:
        nc, self._nc = self._nc, None
        if nc is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(nc.drain(), 10.0)


class Progress:
    """``[#####.....]  45%  frame 540/1200  4.50 s`` on stderr, about ten times a second."""

    def __init__(self, n_frames: int, loop: bool, enabled: bool) -> None:
        self.n = max(n_frames, 1)
        self.loop = loop
        self.enabled = enabled
        self._next = 0.0

    def update(self, sent: int, frame: Frame, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next and not force:
            return
        self._next = now + 0.1
        cycle, i = divmod(sent, self.n)
        if self.loop:
            done = i / self.n
            tail = f"pass {cycle + 1}"
        else:
            done = min(sent / self.n, 1.0)
            tail = ""
        bar = "#" * int(done * 30)
        line = (
            f"\r[{bar:<30}] {done * 100:3.0f}%  frame {sent}/{self.n}  t={frame.time:.2f} s  {tail}"
        )
        sys.stderr.write(line)
        sys.stderr.flush()

    def finish(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


async def play(
    recording: Recording,
    target: Target,
    rate: float | None,
    session: str,
    loop: bool,
    progress: bool,
) -> int:
    publisher: Publisher
    if target.scheme == "osc":
        publisher = OscPublisher(target, recording.markers, session)
    elif target.scheme == "nats":
        publisher = NatsPublisher(target, recording.markers)
    else:
        publisher = MqttPublisher(target, recording.markers)
    bar = Progress(recording.n_frames, loop, progress)
    pace = Pace(rate)
    sent = 0
    await publisher.open()
    try:
        async with ReplaySource(recording, rate, session, loop) as source:
            last: Frame | None = None
            async for frame in source:
                await publisher.send(frame)
                sent += 1
                last = frame
                bar.update(sent, frame)
                pace.update(frame.time)
            if last is not None:
                bar.update(sent, last, force=True)
    finally:
        bar.finish()
        await publisher.close()
    print(
        f"sent {sent} frames of {recording.name or 'recording'} to {target.where}{pace.summary()}",
        file=sys.stderr,
    )
    return 0


class Pace:
    """The rate a replay achieves against the one asked for: a warning, once, when it
    falls more than :attr:`BEHIND` behind (a sender that cannot keep up is a slower
    stream than the one the user meant), and the figure in the summary."""

    #: Seconds behind the asked pace that make the warning.
    BEHIND = 1.0

    def __init__(self, rate: float | None) -> None:
        self.rate = rate
        self._first: tuple[float, float] | None = None  # (frame time, wall time)
        self._last: tuple[float, float] | None = None
        self._warned = False

    def update(self, frame_time: float) -> None:
        now = time.monotonic()
        if self._first is None:
            self._first = (frame_time, now)
        self._last = (frame_time, now)
        if self.rate is None or self._warned:
            return
        due = self._first[1] + (frame_time - self._first[0]) / self.rate
        if now - due > self.BEHIND:
            self._warned = True
            logging.getLogger("streamrec.live.playback").warning(
                "falling behind: %.1f s late at t=%.2f s (asked %gx real time); the "
                "receiver sees a slower stream",
                now - due,
                frame_time,
                self.rate,
            )

    def achieved(self) -> float | None:
        """Recording seconds sent per wall second (None: under two frames or no time)."""
        if self._first is None or self._last is None:
            return None
        span, wall = self._last[0] - self._first[0], self._last[1] - self._first[1]
        return span / wall if span > 0 and wall > 0 else None

    def summary(self) -> str:
        got = self.achieved()
        if got is None:
            return ""
        asked = "as fast as possible" if self.rate is None else f"asked {self.rate:g}x"
        return f" at {got:.2f}x real time ({asked})"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Play a recording (.c3d, .csv, .trc, .bvh, .npz) onto OSC, MQTT or NATS "
        "in real time, as a motion-capture system streams it. --to takes the URLs "
        "`streamrec run --source` reads (logins, TLS, clusters alike), the session in "
        "place of the topic's or subject's wildcard.",
        epilog=f"URLs: {TARGET_FORMS}",
    )
    parser.add_argument("recording", metavar="RECORDING", help="recording file to play")
    parser.add_argument("--to", required=True, metavar="URL", help="where to send the frames")
    parser.add_argument(
        "--rate",
        type=float,
        default=1.0,
        metavar="R",
        help="speed factor: 1 real time (default), 2 twice as fast, 0 as fast as possible",
    )
    parser.add_argument("--loop", action="store_true", help="start over at the end, forever")
    parser.add_argument(
        "--session",
        default=DEFAULT_SESSION,
        metavar="S",
        help="session name: OSC address prefix /S/..., default MQTT topic mocap/S/frame",
    )
    parser.add_argument(
        "--units", default=None, help="units of a .csv / .c3d file's numbers (m, cm, mm)"
    )
    return parser


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    """The command line (``prog`` names it in usage and messages); returns the exit status."""
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        if not math.isfinite(args.rate) or args.rate < 0:
            raise UsageError(f"--rate must be 0 (as fast as possible) or positive, got {args.rate}")
        if args.session != DEFAULT_SESSION:
            try:
                check_session(args.session)
            except ConfigError as exc:
                raise UsageError(f"--session: {exc}") from None
        target = parse_target(args.to, args.session)
        try:
            recording = read_recording(args.recording, units=args.units)
        except RecordingError as exc:
            raise UsageError(str(exc)) from None
        if recording.units_note:
            print(f"note: {args.recording}: {recording.units_note}", file=sys.stderr)
        if recording.n_frames == 0:
            raise UsageError(f"{args.recording}: the recording has no frames")
        if target.scheme == "osc" and target.options["layout"] == "qtm" and recording.times[0] < 0:
            raise UsageError(
                f"{args.recording}: starts at {recording.times[0]} s; QTM timestamps are "
                "microseconds from start and cannot be negative"
            )
    except UsageError as exc:
        parser.print_usage(sys.stderr)
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    rate = None if args.rate == 0 else args.rate
    tty = sys.stderr.isatty()
    # warnings (e.g. "connection refused": nobody listens yet) replace the progress line
    logging.basicConfig(format=("\r\033[K" if tty else "") + f"{prog}: %(message)s")
    try:
        return asyncio.run(play(recording, target, rate, args.session, args.loop, tty))
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return 130
    except StreamrecError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
