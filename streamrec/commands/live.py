"""The ``streamrec`` subcommands on live streams: ``run`` (a model on a source, events to
sinks) and ``demo`` (synthesize, train, then recognize a held-back session over OSC)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from streamrec.errors import ConfigError
from streamrec.progress import compile_notice

#: ``streamrec run``'s exit status when something accepted was lost: a sink did not deliver
#: every event it was given, or a worker process died with frames and motions under way.
EXIT_UNDELIVERED = 3


def cmd_run(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import logging
    import shutil
    import signal

    from streamrec.limits import back_gap_for
    from streamrec.live.pipeline import PipelineStats, PipelineStatus, run_pipeline
    from streamrec.live.sources.base import until_reading
    from streamrec.live.urls import make_sink, make_source, parse_sink, parse_source
    from streamrec.live.view.server import parse_view_address
    from streamrec.model import Model

    if not args.idle_flush >= 0:
        raise ConfigError(f"--idle-flush must be >= 0 seconds, got {args.idle_flush}")
    if not args.silence_flush >= 0:
        raise ConfigError(f"--silence-flush must be >= 0 seconds, got {args.silence_flush}")
    if not args.max_lag >= 0:
        raise ConfigError(f"--max-lag must be >= 0 seconds, got {args.max_lag}")
    if not args.max_gap > 0:
        raise ConfigError(f"--max-gap must be > 0 seconds, got {args.max_gap}")
    if not args.max_sessions > 0:
        raise ConfigError(f"--max-sessions must be at least 1, got {args.max_sessions}")
    source_url = parse_source(args.source)
    sink_urls = [parse_sink(url) for url in args.sink or ["jsonl:-"]]
    view_at = parse_view_address(args.view) if args.view else None
    keeps_frames = view_at is not None or any(u.scheme == "record" for u in sink_urls)
    teach = getattr(args, "teach", None)
    keeps_frames = keeps_frames or teach is not None
    if args.workers == "auto":
        cores = os.cpu_count() or 1
        many = source_url.scheme in ("osc", "mqtt", "mqtts", "nats")
        args.workers = cores if many and not keeps_frames else 1
    if teach is not None and args.workers > 1:
        raise ConfigError("--teach records and swaps models in one process: use --workers 1")
    if view_at is not None and args.workers > 1:
        raise ConfigError("--view shows the frames of one process: use --workers 1")
    if not args.workers >= 1:
        raise ConfigError(f"--workers must be at least 1, got {args.workers}")
    if args.workers > 1 and source_url.scheme not in ("osc", "mqtt", "mqtts", "nats"):
        raise ConfigError(
            f"--workers {args.workers} needs an osc://, mqtt:// or nats:// source, got "
            f"{source_url.scheme}: (use --workers 1)"
        )
    if args.workers > 1 and any(u.scheme == "record" for u in sink_urls):
        raise ConfigError("a record: sink keeps the frames of one process: use --workers 1")
    model = Model.load(args.model)
    compile_notice("run")
    tty = sys.stderr.isatty()
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format=("\r\033[K" if tty else "") + "streamrec run: %(message)s",
    )

    def show(status: PipelineStatus) -> None:
        width = shutil.get_terminal_size().columns - 1
        sys.stderr.write("\r\033[K" + status.line()[:width])
        sys.stderr.flush()

    async def serve() -> PipelineStats:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()

        def on_signal() -> None:  # the first one ends the stream cleanly, a second aborts
            if stop.is_set() and task is not None:
                task.cancel()
            stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, on_signal)
        back = back_gap_for(model.fps)  # a replay started again is a new take, not late
        sinks: list[Any] = [
            make_sink(url, label_ids=model.label_ids, markers=model.markers, fps=model.fps)
            for url in sink_urls
        ]
        teacher = None
        if teach is not None:
            from streamrec.live.teaching import Teacher
            from streamrec.training.examples import train_examples

            mqtt = args.control.startswith(("mqtt://", "mqtts://"))
            teacher = Teacher(
                teach, model.markers, model.fps, model.method, train_examples,
                control=None if mqtt else parse_view_address(
                    args.control.removeprefix("osc://"), "--control"
                ),
            )  # fmt: skip
            if mqtt:
                from streamrec.live.teaching import MqttControl

                spec = parse_sink(args.control)
                MqttControl(teacher, spec.host, spec.port, spec.security,
                            f"{spec.options['prefix']}/teach")  # fmt: skip
        server = None
        if view_at is not None:
            from streamrec.live.view import start_view

            server = await start_view(model, *view_at, teacher=teacher)
            sinks.append(server.hub)
        pipeline_options: dict[str, Any] = dict(
            idle_flush=args.idle_flush or None,
            silence_flush=args.silence_flush or None,
            max_gap=args.max_gap,
            max_sessions=args.max_sessions,
            recognizer_options={"candidates": True} if args.candidates else None,
            max_lag=args.max_lag or None,
        )
        if args.workers > 1:
            from streamrec.live.workers import run_workers

            def ready(port: int) -> None:
                print(f"streamrec run: {args.workers} workers reading {source_url.scheme} "
                      f"{source_url.host}:{port}", file=sys.stderr, flush=True)  # fmt: skip

            return await run_workers(
                args.workers, args.model, args.source, sinks, stop,
                source_options={"max_gap": args.max_gap, "back_gap": back},
                pipeline_options=pipeline_options, on_ready=ready,
                status=show if tty else None,
            )  # fmt: skip
        source = make_source(source_url, model.markers, max_gap=args.max_gap, back_gap=back)
        if server is not None:
            _show_truth(server.hub, source)
        try:
            async with source:
                if await until_reading(source, stop):  # (a broker: once subscribed)
                    name = getattr(source, "name", None) or source_url.url
                    print(f"streamrec run: reading {name}", file=sys.stderr, flush=True)
                return await run_pipeline(
                    model,
                    source,
                    sinks,
                    status=show if tty else None,
                    stop=stop,
                    teacher=teacher,
                    **pipeline_options,
                )
        finally:
            if server is not None:
                if args.view_linger > 0:
                    print(f"streamrec run: the view stays at {server.url} for "
                          f"{args.view_linger:g} s", file=sys.stderr, flush=True)  # fmt: skip
                    with contextlib.suppress(asyncio.CancelledError):
                        await asyncio.wait_for(stop.wait(), args.view_linger)
                await server.close()

    try:
        stats = asyncio.run(serve())
    except asyncio.CancelledError:
        print("\nstreamrec run: aborted", file=sys.stderr)
        return 130
    if tty:
        sys.stderr.write("\r\033[K")
    print(f"streamrec run: {stats.summary()}", file=sys.stderr)
    if args.stats:
        import json

        with open(args.stats, "w", encoding="utf-8") as fh:
            json.dump(stats.to_json(), fh, indent=1)
    status = 0
    if stats.undelivered:
        print(
            f"streamrec run: {stats.undelivered} accepted event(s) were not delivered by a sink "
            f"(exit status {EXIT_UNDELIVERED})",
            file=sys.stderr,
        )
        status = EXIT_UNDELIVERED
    if stats.worker_deaths:
        print(
            f"streamrec run: {stats.worker_deaths} worker(s) died, {stats.worker_lost} frame(s) "
            f"and the motions they had under way lost with them (exit status {EXIT_UNDELIVERED})",
            file=sys.stderr,
        )
        status = EXIT_UNDELIVERED
    return status


def cmd_demo(args: argparse.Namespace) -> int:
    from streamrec.demo import run_demo
    from streamrec.live.view.server import parse_view_address

    exercises = args.exercises.split(",") if args.exercises else None
    compile_notice("demo")
    result = run_demo(
        sessions=args.sessions,
        seed=args.seed,
        port=args.port,
        rate=args.rate,
        out_dir=args.out,
        exercises=exercises,
        view=parse_view_address(args.view) if args.view else None,
        view_linger=args.view_linger,
    )
    return 130 if result.interrupted else 0


def _show_truth(hub: Any, source: Any) -> None:
    """A replayed file's labels (its sidecar, where it has one) on the view's timeline."""
    from streamrec.live.sources.replay import ReplaySource

    if isinstance(source, ReplaySource) and source.labels:
        hub.truth(source.session, source.labels, source.period if source.loop else 0.0)
