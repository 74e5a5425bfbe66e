"""Play a recording onto OSC or MQTT as a motion-capture system would stream it.

The logic of the replay tool, importable from the installed package (the repository's
``tools/replay`` is a thin wrapper around :func:`main`)::

    python -m streamrec.live.playback RECORDING --to URL [--rate R] [--loop] [--session S]

URLs:

* ``osc://HOST:PORT?layout=flat|markers|qtm`` (``&address=/streamrec/frame`` for
  ``flat`` and ``markers``): one OSC datagram per frame, see :mod:`streamrec.live.codecs.osc`;
  ``qtm`` sends what Qualisys Track Manager sends (millimetres, microsecond timestamps).
* ``mqtt://HOST[:PORT]/TOPIC?payload=json|binary&qos=0|1|2``: one message per frame on
  ``TOPIC`` (default ``mocap/SESSION/frame``), payloads of :mod:`streamrec.live.codecs.frames`.

Frames carry the recording's own times (and frame indices); ``--rate`` scales the pace
(``2`` = twice real time, ``0`` = as fast as possible). A progress bar goes to stderr on a
terminal. Exit status: 0 done, 1 network failure, 2 bad options or recording, 130 on Ctrl-C.
:func:`play` is the coroutine behind it, for use in a running event loop.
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
from typing import TYPE_CHECKING, Protocol
from urllib.parse import parse_qs, urlsplit

from streamrec.errors import ConfigError, RecordingError, SourceError, StreamrecError
from streamrec.events import Frame
from streamrec.formats import read_recording
from streamrec.live.codecs.frames import encode_binary_frame, encode_json_frame
from streamrec.live.codecs.osc import (
    DEFAULT_SESSION,
    LAYOUTS,
    FlatCodec,
    check_address,
    check_session,
    make_codec,
)
from streamrec.live.sinks.osc import UdpSender
from streamrec.live.sources.replay import ReplaySource
from streamrec.recording import Recording

if TYPE_CHECKING:
    import aiomqtt

PROG = "python -m streamrec.live.playback"


class UsageError(Exception):
    """A bad option: printed as ``PROG: error: ...`` with exit status 2."""


@dataclass(frozen=True)
class Target:
    scheme: str
    host: str
    port: int
    options: dict[str, str] = field(default_factory=dict)
    topic: str = ""


_OSC_OPTIONS = {"layout": LAYOUTS, "address": None}
_MQTT_OPTIONS = {"payload": ("json", "binary"), "qos": ("0", "1", "2")}


def parse_target(url: str, session: str = DEFAULT_SESSION) -> Target:
    """Check ``--to URL`` and return what it names; :class:`UsageError` says what is wrong."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in ("osc", "mqtt"):
        raise UsageError(
            f"--to {url!r}: unknown scheme {parts.scheme or '(none)'!r}; use "
            "osc://HOST:PORT?layout=flat|markers|qtm or mqtt://HOST:PORT/TOPIC"
        )
    if not parts.hostname:
        raise UsageError(f"--to {url!r}: no host (e.g. {scheme}://127.0.0.1:9000)")
    try:
        port = parts.port
    except ValueError:
        raise UsageError(f"--to {url!r}: the port must be a number in 1..65535") from None
    if port is None:
        if scheme == "osc":
            raise UsageError(f"--to {url!r}: an OSC URL needs a port (osc://HOST:PORT)")
        port = 1883
    if port == 0:
        raise UsageError(f"--to {url!r}: the port must be a number in 1..65535")
    query = parse_qs(parts.query, keep_blank_values=True)
    allowed = _OSC_OPTIONS if scheme == "osc" else _MQTT_OPTIONS
    options: dict[str, str] = {}
    for key, values in query.items():
        if key not in allowed:
            raise UsageError(
                f"--to {url!r}: unknown option {key!r} for {scheme}:// "
                f"(known: {', '.join(allowed)})"
            )
        if len(values) != 1:
            raise UsageError(f"--to {url!r}: option {key!r} given {len(values)} times")
        choices = allowed[key]
        if choices is not None and values[0] not in choices:
            raise UsageError(
                f"--to {url!r}: {key}={values[0]!r} is not one of {', '.join(choices)}"
            )
        options[key] = values[0]
    topic = ""
    if scheme == "osc":
        options.setdefault("layout", "flat")
        if parts.path not in ("", "/"):
            raise UsageError(
                f"--to {url!r}: an OSC URL has no path; use ?address=... for the address"
            )
        if "address" in options:
            if options["layout"] == "qtm":
                raise UsageError(f"--to {url!r}: the qtm layout has fixed /qtm/... addresses")
            try:
                check_address(options["address"])
            except ConfigError as exc:
                raise UsageError(f"--to {url!r}: {exc}") from None
    else:
        options.setdefault("payload", "json")
        options.setdefault("qos", "0")
        topic = parts.path.lstrip("/") or f"mocap/{session}/frame"
        if any(c in topic for c in "+#\0") or "//" in topic or topic.endswith("/"):
            raise UsageError(f"--to {url!r}: {topic!r} is not an MQTT topic to publish to")
    return Target(scheme, parts.hostname, port, options, topic)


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
        if isinstance(codec, FlatCodec):
            data = codec.encode(frame.time, frame.positions, session=self.session)
        else:
            data = codec.encode(
                frame.time, frame.positions, frame=frame.frame, session=self.session
            )
        await self.sender.send(data)

    async def close(self) -> None:
        await self.sender.close()


class MqttPublisher:
    def __init__(self, target: Target, markers: tuple[str, ...]) -> None:
        self.target = target
        self.markers = markers
        self.binary = target.options["payload"] == "binary"
        self.qos = int(target.options["qos"])
        self._client: aiomqtt.Client | None = None

    async def open(self) -> None:
        import aiomqtt

        client = aiomqtt.Client(self.target.host, self.target.port, timeout=5.0)
        try:
            await client.__aenter__()
        except aiomqtt.MqttError as exc:
            raise SourceError(
                f"cannot connect to the MQTT broker {self.target.host}:{self.target.port}: {exc}"
            ) from exc
        self._client = client

    async def send(self, frame: Frame) -> None:
        import aiomqtt

        payload = (
            encode_binary_frame(frame) if self.binary else encode_json_frame(frame, self.markers)
        )
        assert self._client is not None
        try:
            await self._client.publish(self.target.topic, payload, qos=self.qos)
        except aiomqtt.MqttError as exc:
            raise SourceError(f"MQTT publish to {self.target.topic!r} failed: {exc}") from exc

    async def close(self) -> None:
        import aiomqtt

        client, self._client = self._client, None
        if client is not None:
            with contextlib.suppress(aiomqtt.MqttError):
                await client.__aexit__(None, None, None)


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
    else:
        publisher = MqttPublisher(target, recording.markers)
    bar = Progress(recording.n_frames, loop, progress)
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
            if last is not None:
                bar.update(sent, last, force=True)
    finally:
        bar.finish()
        await publisher.close()
    where = f"{target.scheme}://{target.host}:{target.port}"
    if target.scheme == "mqtt":
        where += f"/{target.topic}"
    print(f"sent {sent} frames of {recording.name or 'recording'} to {where}", file=sys.stderr)
    return 0


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Play a recording (.c3d, .csv, .npz) onto OSC or MQTT in real time, "
        "as a motion-capture system streams it.",
        epilog="URLs: osc://HOST:PORT?layout=flat|markers|qtm  "
        "mqtt://HOST:PORT/mocap/SESSION/frame?payload=json|binary",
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
