"""``streamrec demo``: the whole system end to end, with nothing but the package.

1. synthesize ``sessions`` training sessions and one more, held back (another performer);
2. train a model on the training sessions;
3. start the live pipeline on a loopback OSC port (``flat`` layout);
4. replay the held-back session into it with :mod:`streamrec.live.playback` in a subprocess, as
   a capture system would stream it, ``rate`` times real time;
5. print the motions as they are recognized, then the event precision / recall / F1
   against the held-back session's labels (:func:`streamrec.evaluation.metrics.event_scores`).

Everything goes to ``out`` (the sessions and their labels, ``model.npz``,
``events.jsonl``), a temporary directory by default.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from streamrec.errors import ConfigError, SourceError
from streamrec.evaluation.metrics import event_scores
from streamrec.events import Detection
from streamrec.formats import write_labels, write_recording
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sinks.console import PrintSink
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.sources.osc import OscSource
from streamrec.model import Model
from streamrec.recording import Label, Recording
from streamrec.synth import EXERCISES, session_seed, synthesize_session
from streamrec.training.trainer import train

__all__ = ["DemoResult", "PrintSink", "run_demo"]

#: Default replay speed: 8x real time keeps the full model's pipeline well within its
#: capacity (zero loss) and a three-minute session takes about 25 s.
DEFAULT_RATE = 8.0


@dataclass(frozen=True)
class DemoResult:
    """What the demo measured: the pipeline's stats, the body motions, the scores."""

    stats: PipelineStats
    detections: list[Detection]
    labels: list[Label]
    scores: dict[str, object]
    frames_sent: int
    interrupted: bool = False


def _say(out: TextIO, text: str) -> None:
    print(text, file=out, flush=True)


def _synthesize(
    out_dir: Path, n_train: int, seed: int, exercises: Sequence[str] | None, out: TextIO
) -> list[tuple[Path, Recording, list[Label]]]:
    sessions = []
    for i in range(n_train + 1):
        rec, labels = synthesize_session(session_seed(seed, i), exercises=exercises)
        path = out_dir / f"session_{i:03d}.npz"
        write_recording(path, rec)
        write_labels(out_dir / f"session_{i:03d}.labels.csv", labels)
        role = "held back" if i == n_train else "training"
        _say(
            out,
            f"  {path.name}  {rec.duration:6.1f} s  {len(labels):3d} motions  ({role})",
        )
        sessions.append((path, rec, labels))
    return sessions


def _train(takes: list[tuple[Recording, list[Label]]], out: TextIO) -> Model:
    tty = out.isatty()
    last = [""]

    def progress(stage: str, done: int, total: int) -> None:
        if tty:
            print(f"\r\033[K  training: {stage} {done}/{total}", end="", file=out, flush=True)
        elif stage != last[0]:
            _say(out, f"  training: {stage}")
        last[0] = stage

    model = train(takes, progress=progress)
    if tty:
        print("\r\033[K", end="", file=out, flush=True)
    return model


def _env() -> dict[str, str]:
    """The subprocess imports this very package, installed or not."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env


async def _replay(
    path: Path, port: int, rate: float, source: OscSource, n_frames: int, stop: asyncio.Event
) -> None:
    """Replay ``path`` onto the source's port, then end the stream once it has all arrived."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "streamrec.live.playback",
        str(path),
        "--to",
        f"osc://127.0.0.1:{port}?layout=flat",
        "--rate",
        f"{rate:g}",
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE,
        env=_env(),
    )
    try:
        waiter = asyncio.ensure_future(proc.communicate())
        stopper = asyncio.ensure_future(stop.wait())
        await asyncio.wait({waiter, stopper}, return_when=asyncio.FIRST_COMPLETED)
        if not waiter.done():  # interrupted: stop the replay
            proc.terminate()
        _, err = await waiter
        stopper.cancel()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    if proc.returncode != 0 and not stop.is_set():
        stop.set()
        raise SourceError(f"the replay failed (exit {proc.returncode}): {err.decode().strip()}")
    # the last datagrams may still be in the socket buffer: wait until they are read
    deadline = time.monotonic() + 2.0
    while source.stats.received < n_frames and time.monotonic() < deadline:
        await asyncio.sleep(0.01)
    stop.set()


async def _live(
    model: Model,
    held: tuple[Path, Recording, list[Label]],
    port: int,
    rate: float,
    out_dir: Path,
    out: TextIO,
    view: tuple[str, int] | None = None,
    view_linger: float = math.inf,
) -> tuple[PipelineStats, PrintSink, bool]:
    path, rec, _ = held
    stop = asyncio.Event()
    interrupted = False
    loop = asyncio.get_running_loop()

    leave = asyncio.Event()  # Ctrl-C, also while the view stays after the stream

    def interrupt() -> None:
        nonlocal interrupted
        leave.set()
        interrupted = True
        stop.set()

    signals = (signal.SIGINT, signal.SIGTERM)
    for sig in signals:
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, interrupt)
    printer = PrintSink(out)
    jsonl = SessionJsonlSink(out_dir / "events.jsonl")
    sinks: list[Any] = [printer, jsonl]
    server = None
    try:
        if view is not None:
            from streamrec.live.view import start_view

            server = await start_view(model, *view)
            sinks.append(server.hub)
        async with OscSource(model.markers, "127.0.0.1", port, "flat") as source:
            _say(
                out,
                f"live: listening on osc://127.0.0.1:{source.port}?layout=flat; replaying "
                f"{path.name} ({rec.n_frames} frames) at {rate:g}x real time",
            )
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(_replay(path, source.port, rate, source, rec.n_frames, stop))
                    pipeline = tg.create_task(run_pipeline(model, source, sinks, stop=stop))
            except BaseExceptionGroup as group:
                if len(group.exceptions) == 1:
                    raise group.exceptions[0] from None
                raise
            was_interrupted = interrupted
            if server is not None and not interrupted and view_linger > 0:
                forever = math.isinf(view_linger)
                until = " until Ctrl-C" if forever else f" for {view_linger:g} s"
                _say(out, f"the view stays at {server.url}{until}")
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(leave.wait(), None if forever else view_linger)
            return pipeline.result(), printer, was_interrupted
    finally:
        if server is not None:
            await server.close()
        for sig in signals:
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


def run_demo(
    *,
    sessions: int = 4,
    seed: int = 0,
    port: int = 0,
    rate: float = DEFAULT_RATE,
    out_dir: str | os.PathLike[str] | None = None,
    exercises: Sequence[str] | None = None,
    out: TextIO | None = None,
    view: tuple[str, int] | None = None,
    view_linger: float = math.inf,
) -> DemoResult:
    """Run the demo (see the module docstring), printing to ``out`` (stdout)."""
    stream = sys.stdout if out is None else out
    if sessions < 1:
        raise ConfigError(f"the demo needs at least one training session, got {sessions}")
    if not (rate > 0):
        raise ConfigError(
            f"rate must be positive (1 = real time), got {rate}: as fast as possible "
            "would flood the UDP socket"
        )
    if exercises is not None:
        unknown = [e for e in exercises if e not in EXERCISES]
        if unknown or not exercises:
            raise ConfigError(
                f"unknown exercises {unknown}: expected names from {sorted(EXERCISES)}"
            )
    with contextlib.ExitStack() as stack:
        if out_dir is None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="streamrec-")))
        else:
            folder = Path(out_dir)
            folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        _say(stream, f"synthesizing {sessions} training session(s) + 1 held back (seed {seed})")
        made = _synthesize(folder, sessions, seed, exercises, stream)
        t1 = time.perf_counter()
        _say(stream, f"training on {sessions} session(s) ...")
        model = _train([(rec, labels) for _, rec, labels in made[:-1]], stream)
        model.save(folder / "model.npz")
        t2 = time.perf_counter()
        _say(
            stream,
            f"model: {len(model.labels)} motions, {model.references_text()} "
            f"(trained in {t2 - t1:.1f} s)",
        )
        stats, printer, interrupted = asyncio.run(
            _live(model, made[-1], port, rate, folder, stream, view, view_linger)
        )
        labels = made[-1][2]
        scores = event_scores(printer.detections, labels)
        src = stats.source
        sent = made[-1][1].n_frames
        _say(
            stream,
            f"stream: {sent} frames sent, {src.received} received, {stats.frames} recognized, "
            f"{src.lost + (sent - src.received)} lost; latency p50 "
            f"{_ms(stats.latency_p50)} p99 {_ms(stats.latency_p99)}"
            + ("  (interrupted)" if interrupted else ""),
        )
        _say(
            stream,
            f"score vs the held-back labels: precision {scores['event_precision']:.2f}  "
            f"recall {scores['event_recall']:.2f}  F1 {scores['event_f1']:.2f}  "
            f"({scores['n_matched']} of {scores['n_labels']} motions found, "
            f"{scores['n_detections']} detections, IoU >= {scores['iou']:g})",
        )
        where = f"files in {folder}" if out_dir is not None else "temporary files removed"
        _say(stream, f"done in {time.perf_counter() - t0:.1f} s; {where}")
        return DemoResult(stats, list(printer.detections), labels, scores, sent, interrupted)
    raise AssertionError("unreachable")  # pragma: no cover


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.2f} ms"
