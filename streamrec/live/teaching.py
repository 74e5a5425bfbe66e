"""Teach it live: labelled examples recorded from the running stream, trained in a process
of their own, and the new model swapped into the running pipeline without losing a frame.

``streamrec run MODEL --teach DIR`` (one process): the :class:`Teacher` sees every frame
the pipeline accepts and takes commands from an OSC control port (``--control``, default
``127.0.0.1:9100``) and from the live page (``--view``)::

    /streamrec/teach/record s:LABEL [s:SESSION]   an example of LABEL starts now
    /streamrec/teach/stop [s:SESSION]             it ends now; written to DIR
    /streamrec/teach/cancel [s:SESSION]           it is dropped
    /streamrec/teach/train                        DIR's examples -> a model that replaces
                                                  the running one

Without ``SESSION`` a command is for the session whose frame came last (the performer on
stage). Each answer goes back to the sender as ``/streamrec/teach/status s:TEXT`` (and to
the live page, and the log).

An example is a take of its own: the frames from ``PRE_S`` before ``record`` to
``POST_S`` after ``stop`` (the stillness around a motion is what the trainer learns the
filler from), labelled from ``record`` to ``stop``, written as ``DIR/SESSION-LABEL-N.npz``
with its ``.labels.csv``: ``streamrec train DIR/*.npz`` reads them as any take. ``train``
trains on *every* take in ``DIR`` (put the takes a model was first trained on there too
to keep its motions), with the running model's method, in a separate process so that
recognition never waits; the model is written to ``DIR/model.npz``, then each session's
recognizer decides what it has pending and the next frame goes to a recognizer of the
new model. Examples may be recorded while it trains; a failed training keeps the old
model and says why.
"""

from __future__ import annotations

import asyncio
import logging
import re
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, StreamrecError
from streamrec.events import Frame
from streamrec.live.codecs.osc_wire import OscDecodeError, encode_message, parse_message
from streamrec.live.sessions import session_problem
from streamrec.live.sources.osc import is_loopback
from streamrec.model import Model
from streamrec.recording import Label, Recording

__all__ = [
    "POST_S",
    "PRE_S",
    "TEACH_ADDRESS",
    "TEACH_TOPIC",
    "MqttControl",
    "Teacher",
    "Trainer",
    "label_problem",
]

log = logging.getLogger(__name__)

#: Seconds of frames kept before an example's start and after its end.
PRE_S = 1.0
POST_S = 1.0
#: An example longer than this ends by itself (a forgotten ``stop``).
MAX_EXAMPLE_S = 60.0
TEACH_ADDRESS = "/streamrec/teach"
TEACH_TOPIC = "streamrec/teach"
_LABEL = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
#: ``trainer(directory, method, out)``: trains on the takes in ``directory`` with
#: ``method``, writes the model to ``out``, returns a summary (``takes``, ``labels``,
#: ``seconds``); run in a process of its own, so a module-level function
#: (:func:`streamrec.training.examples.train_examples`: ``run`` gives it).
Trainer = Callable[[str, str, str], dict[str, Any]]


def label_problem(label: object) -> str | None:
    """Why ``label`` cannot name taught motions (it names files too), or None."""
    if isinstance(label, str) and _LABEL.fullmatch(label):
        return None
    return f"label {label!r}: 1-64 letters, digits, '_', '-' or '.'"


@dataclass
class _Example:
    label: str
    start: float  # session time of ``record``
    end: float | None = None  # of ``stop``
    times: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)


@dataclass
class _Performer:
    """One session's recent frames and the example under way."""

    recent: deque[tuple[float, np.ndarray]] = field(default_factory=deque)
    example: _Example | None = None
    last: float = -np.inf  # its latest frame time


class Teacher:
    """Records examples of ``markers`` frames into ``directory`` and trains on them
    (module docstring). ``swap(model)`` puts a new model into the running pipeline
    (:meth:`~streamrec.live.pipeline.Pipeline.replace_model`, bound by the pipeline);
    each of ``listeners`` hears every answer (the live page, :class:`MqttControl`);
    ``trainer`` trains (:data:`Trainer`). ``control``: the OSC control port (None: none)."""

    def __init__(
        self,
        directory: str | Path,
        markers: Sequence[str],
        fps: float,
        method: str,
        trainer: Trainer,
        *,
        control: tuple[str, int] | None = ("127.0.0.1", 9100),
    ) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise ConfigError(f"--teach {directory}: no such folder (make it first)")
        self.markers = tuple(markers)
        self.fps = float(fps)
        self.method = method
        self.trainer = trainer
        self.control = control
        self.swap: Callable[[Model], Awaitable[None]] | None = None
        #: who else hears each answer: the live page, the MQTT control's status topic
        self.listeners: list[Callable[[str], object]] = []
        #: more ways in, opened and closed with the teacher (:class:`MqttControl`)
        self.controls: list[MqttControl] = []
        self.examples = sum(1 for _ in self.directory.glob("*.labels.csv"))
        self._performers: dict[str, _Performer] = {}
        self._latest: str | None = None
        self._training: asyncio.Task[None] | None = None
        self._pool: Any = None  # a spawned multiprocessing pool of one process
        self._transport: asyncio.DatagramTransport | None = None
        self._trainer_reply: tuple[str, int] | None = None  # who asked for the training
        self.port: int | None = None

    # -- the control port -------------------------------------------------------------

    async def open(self) -> None:
        for extra in self.controls:
            await extra.open()
        if self.control is None:
            return
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Control(self), local_addr=self.control
            )
        except OSError as exc:
            raise ConfigError(
                f"--control cannot listen on UDP {self.control[0]}:{self.control[1]}: "
                f"{exc.strerror or exc}"
            ) from exc
        self.port = int(self._transport.get_extra_info("sockname")[1])
        if not is_loopback(self.control[0]):
            log.warning(
                "teaching: the control port %s:%d takes commands from beyond this machine: "
                "any host that reaches it can record examples and replace the running "
                "model; bind 127.0.0.1 unless that is meant", self.control[0], self.port,
            )  # fmt: skip
        log.warning(
            "teaching: OSC commands on %s:%d (%s/record LABEL, /stop, /cancel, /train); "
            "examples in %s", self.control[0], self.port, TEACH_ADDRESS, self.directory,
        )  # fmt: skip

    async def close(self) -> None:
        """Stop taking commands; examples under way are written; a training under way is
        stopped (the run is ending: its process is terminated, nothing is swapped in)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        for extra in self.controls:
            await extra.close()
        for name, p in self._performers.items():
            if p.example is not None:
                if p.example.end is None:
                    p.example.end = p.last
                self._write(name, p.example)
                p.example = None
        self.swap = None
        if self._training is not None and not self._training.done():
            self._training.cancel()
            self.say("training stopped: the run ended")
        if self._training is not None:
            await asyncio.gather(self._training, return_exceptions=True)
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    # -- frames -----------------------------------------------------------------------

    def write_frames(self, session: str, frames: Sequence[Frame]) -> None:
        """Every frame the pipeline gave a recognizer (its recorder hook)."""
        p = self._performers.get(session)
        if p is None:
            p = self._performers[session] = _Performer()
        self._latest = session
        for f in frames:
            p.last = f.time
            ex = p.example
            if ex is not None:
                ex.times.append(f.time)
                ex.positions.append(f.positions)
                if ex.end is None and f.time - ex.start > MAX_EXAMPLE_S:
                    ex.end = f.time
                    self.say(f"{session}: the example of {ex.label} ran {MAX_EXAMPLE_S:g} s "
                              "without a stop: ended there")  # fmt: skip
                if ex.end is not None and f.time >= ex.end + POST_S:
                    self._write(session, ex)
                    p.example = None
            p.recent.append((f.time, f.positions))
            while p.recent and p.recent[0][0] < f.time - PRE_S:
                p.recent.popleft()

    # -- commands ---------------------------------------------------------------------

    def command(
        self, verb: str, args: Sequence[object] = (), reply_to: tuple[str, int] | None = None
    ) -> str:
        """Do one command (``record``, ``stop``, ``cancel``, ``train``); the answer, also
        sent to ``reply_to`` (an OSC sender's address)."""
        try:
            text = self._command(verb, list(args))
        except (ConfigError, ValueError) as exc:
            text = f"refused: {exc}"
        self.say(text, reply_to)
        return text

    def _command(self, verb: str, args: list[object]) -> str:
        if verb == "train":
            if args:
                raise ConfigError("train takes no argument")
            return self._train()
        if verb not in ("record", "stop", "cancel"):
            raise ConfigError(f"unknown command {verb!r} (record LABEL, stop, cancel, train)")
        label = None
        if verb == "record":
            if not args:
                raise ConfigError("record needs a label: /streamrec/teach/record s:LABEL")
            label = args.pop(0)
            if (why := label_problem(label)) is not None:
                raise ConfigError(why)
        if len(args) > 1 or (args and not isinstance(args[0], str)):
            raise ConfigError(f"{verb} takes at most a session name after it")
        session = str(args[0]) if args else self._latest
        if session is None:
            raise ConfigError("no frame came yet: which session?")
        if (why := session_problem(session)) is not None:
            raise ConfigError(why)
        p = self._performers.get(session)
        if p is None:
            raise ConfigError(f"no frame of session {session!r} came yet")
        ex = p.example
        if verb == "record":
            assert isinstance(label, str)
            if ex is not None and ex.end is None:
                raise ConfigError(f"{session}: an example of {ex.label} is under way: stop it")
            if ex is not None:  # (its trailing frames cut short: written now)
                self._write(session, ex)
            new = _Example(label, p.last)
            for t, pos in p.recent:
                new.times.append(t)
                new.positions.append(pos)
            p.example = new
            return f"{session}: recording {label} from {p.last:.2f} s"
        if ex is None or ex.end is not None:
            raise ConfigError(f"{session}: no example is being recorded")
        if verb == "cancel":
            p.example = None
            return f"{session}: the example of {ex.label} is dropped"
        ex.end = p.last
        if ex.end <= ex.start:
            p.example = None
            raise ConfigError(f"{session}: no frame came since record: nothing kept")
        return f"{session}: {ex.label} from {ex.start:.2f} to {ex.end:.2f} s"

    def _write(self, session: str, ex: _Example) -> None:
        from streamrec.formats import sidecar_path, write_labels, write_recording

        assert ex.end is not None
        n = 1 + sum(1 for _ in self.directory.glob(f"{session}-{ex.label}-*.npz"))
        path = self.directory / f"{session}-{ex.label}-{n:03d}.npz"
        rec = Recording(np.stack(ex.positions), np.array(ex.times), self.markers, self.fps,
                        name=path.stem)  # fmt: skip
        write_recording(path, rec)
        write_labels(sidecar_path(path), [Label(ex.label, ex.start, ex.end)])
        self.examples += 1
        self.say(f"wrote {path.name}: {ex.label} from {ex.start:.2f} to {ex.end:.2f} s")

    def _train(self) -> str:
        if self._training is not None and not self._training.done():
            return "training already: wait for it"
        if self._pool is None:  # (spawned: a fork of this loop's process is not safe)
            self._pool = get_context("spawn").Pool(1)
        out = self.directory / "model.npz"
        job = self._pool.apply_async(self.trainer, (str(self.directory), self.method, str(out)))
        self._training = asyncio.get_running_loop().create_task(self._swap_when_trained(job, out))
        return f"training on the examples in {self.directory}"

    async def _swap_when_trained(self, job: Any, out: Path) -> None:
        try:
            while not job.ready():  # (polled: a stopped run terminates the pool)
                await asyncio.sleep(0.05)
            done = job.get()
            model = Model.load(out)
            if tuple(model.markers) != self.markers:
                raise ConfigError("the examples' markers are not the running model's")
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # (the job's error, whatever it is: said, the run goes on)
            why = str(exc) if isinstance(exc, StreamrecError) else f"{type(exc).__name__}: {exc}"
            self.say(f"training failed, the running model stays: {why}")
            return
        if self.swap is None:
            self.say(f"trained ({out}), but the run is ending: not swapped in")
            return
        await self.swap(model)
        self.say(
            f"now recognizing {len(done['labels'])} motions ({', '.join(done['labels'])}) "
            f"taught by {done['takes']} takes, trained in {done['seconds']:.1f} s; "
            f"model in {out}"
        )

    def say(self, text: str, reply_to: tuple[str, int] | None = None) -> None:
        """An answer: logged, heard by the listeners (the live page, the MQTT status
        topic), sent over OSC to ``reply_to`` (the command's sender) and to whoever sent
        the last ``train`` (its outcome comes later)."""
        log.warning("teaching: %s", text)
        for listener in self.listeners:
            listener(text)
        to = {reply_to, self._trainer_reply} - {None}
        if self._transport is not None and to:
            status = encode_message(f"{TEACH_ADDRESS}/status", "s", [text])
            for address in to:
                self._transport.sendto(status, address)


class _Control(asyncio.DatagramProtocol):
    """OSC commands to the teacher (``/streamrec/teach/VERB ...``)."""

    def __init__(self, teacher: Teacher) -> None:
        self.teacher = teacher

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            msg = parse_message(data)
        except OscDecodeError as exc:
            log.warning("teaching: not an OSC command from %s:%d: %s", addr[0], addr[1], exc)
            return
        verb = msg.address.removeprefix(TEACH_ADDRESS + "/")
        if verb == "train":
            self.teacher._trainer_reply = addr
        self.teacher.command(verb if verb != msg.address else msg.address, msg.params, addr)


def mqtt_args(payload: bytes) -> list[object]:
    """A command's arguments from an MQTT payload: a JSON object (``{"label": "wave",
    "session": "p1"}``), else words (``wave p1``); empty: none."""
    import json

    text = payload.decode("utf-8", "replace").strip()
    if text.startswith("{"):
        try:
            obj = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"the payload is not JSON: {exc}") from None
        if not isinstance(obj, dict):
            raise ConfigError("the payload is not a JSON object")
        return [str(obj[k]) for k in ("label", "session") if obj.get(k)]
    return list(text.split())


class MqttControl:
    """The teacher's commands over MQTT (``--control mqtt://[USER@]HOST[:PORT]/PREFIX``):
    a message on ``PREFIX/record`` (payload ``LABEL [SESSION]`` or JSON), ``PREFIX/stop``,
    ``PREFIX/cancel``, ``PREFIX/train``; every answer is published on ``PREFIX/status``.
    The connection is the shared one of :mod:`streamrec.live.mqtt_connection` (logins,
    TLS, reconnecting)."""

    def __init__(
        self,
        teacher: Teacher,
        host: str,
        port: int,
        security: Any,
        prefix: str = TEACH_TOPIC,
        *,
        connect_timeout: float = 30.0,
    ) -> None:
        self.teacher = teacher
        self.host = host
        self.port = port
        self.security = security
        self.prefix = prefix.strip("/")
        self.connect_timeout = connect_timeout
        self.connected = asyncio.Event()
        self._client: Any = None
        self._task: asyncio.Task[None] | None = None
        self._sends: set[asyncio.Task[None]] = set()
        teacher.listeners.append(self._publish)
        teacher.controls.append(self)

    async def open(self) -> None:
        from streamrec.live.mqtt_connection import GaveUp, Reconnect

        reconnect = Reconnect(
            f"teaching control {self.host}:{self.port}", 0.5, 5.0, self.connect_timeout,
            self.connected, log, (self.host, self.port, bool(self.security.tls)),
        )  # fmt: skip

        async def run() -> None:
            try:
                await reconnect.run(self._connection, failed=lambda: None)
            except GaveUp as exc:
                log.error("teaching: no MQTT control: %s", exc)

        self._task = asyncio.get_running_loop().create_task(run())

    async def close(self) -> None:
        for task in list(self._sends):
            await asyncio.gather(task, return_exceptions=True)
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)

    async def _connection(self, reconnecting: bool) -> None:
        from streamrec.live.mqtt_connection import new_client

        async with new_client(self.host, self.port, self.security) as client:
            await client.subscribe(f"{self.prefix}/+", qos=1)
            self._client = client
            self.connected.set()
            log.warning("teaching: commands on MQTT %s:%d %s/record|stop|cancel|train",
                        self.host, self.port, self.prefix)  # fmt: skip
            try:
                async for message in client.messages:
                    verb = str(message.topic).rpartition("/")[2]
                    if verb == "status":
                        continue
                    payload = message.payload if isinstance(message.payload, bytes) else b""
                    try:
                        args = mqtt_args(payload)
                    except ConfigError as exc:
                        self.teacher.say(f"refused: {verb}: {exc}")
                        continue
                    self.teacher.command(verb, args)
            finally:
                self._client = None

    def _publish(self, text: str) -> None:
        client = self._client
        if client is None:
            return
        task = asyncio.get_running_loop().create_task(
            client.publish(f"{self.prefix}/status", text.encode(), qos=1)
        )
        self._sends.add(task)
        task.add_done_callback(self._sends.discard)
