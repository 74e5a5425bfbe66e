"""The ``streamrec`` command."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from streamrec import __version__
from streamrec.errors import ConfigError, StreamrecError
from streamrec.limits import MAX_GAP_S, MAX_SESSIONS
from streamrec.progress import bar, compile_notice, stages

#: ``streamrec.model.METHODS``, repeated here so that ``--help`` needs no numba import.
METHODS = ("pose", "body", "parts")
METHOD_HELP = (
    "recognition method: pose (CDP over body-frame poses, the default), body (CDP over "
    "symbol states) or parts (the paper's per-part CDP and votes)"
)


def cmd_synth(args: argparse.Namespace) -> int:
    from streamrec.synth import write_sessions

    paths = write_sessions(
        Path(args.out_dir),
        args.sessions,
        args.seed,
        fmt=args.format,
        fps=args.fps,
        progress=bar("synth"),
    )
    for path in paths:
        print(path)
    return 0


def cmd_segment(args: argparse.Namespace) -> int:
    from streamrec.formats import read_recording
    from streamrec.stages.segmenter import Segmenter, SegmenterOptions

    rec = read_recording(args.recording, units=args.units)
    parts = args.parts.split(",") if args.parts else None
    options = SegmenterOptions(v_min=args.v_min) if args.v_min is not None else None
    seg = Segmenter(rec.markers, rec.fps, options, parts)
    segments = seg.update_block(rec.positions, rec.times) + seg.flush()
    segments.sort(key=lambda s: (s.start, s.part))
    out = sys.stdout
    for s in segments:
        out.write(json.dumps(s.to_json()) + "\n")
    print(
        f"{len(segments)} segments of {len(seg.parts)} parts in {rec.n_frames} frames "
        f"({rec.duration:.1f} s at {rec.fps:g} Hz)",
        file=sys.stderr,
    )
    return 0


def _takes(paths: Sequence[str], units: str | None, csv_units: str | None = None):
    """Recordings and their labels (``csv_units``: the default of CSV files); a warning
    for every label outside its recording."""
    from streamrec.formats import read_recording, read_sidecar_labels

    takes = []
    for p in paths:
        u = units or (csv_units if p.lower().endswith(".csv") else None)
        rec, labels = read_recording(p, units=u), read_sidecar_labels(p)
        t0, t1 = float(rec.times[0]), float(rec.times[-1])
        outside = [lab for lab in labels if lab.end < t0 or lab.start > t1]
        beyond = [lab for lab in labels if lab not in outside and (lab.start < t0 or lab.end > t1)]
        for what, found in (("lie outside", outside), ("reach beyond", beyond)):
            if found:
                shown = ", ".join(f"{x.label} {x.start:g}-{x.end:g} s" for x in found[:3])
                print(
                    f"warning: {p}: {len(found)} label(s) {what} the recording's "
                    f"{t0:g}-{t1:g} s ({shown}{', ...' if len(found) > 3 else ''})",
                    file=sys.stderr,
                )
        takes.append((rec, labels))
    return takes


def _missing_markers(path: str, rec: object, markers: Sequence[str]) -> None:
    """Warn about the model's markers that are missing in every frame of ``rec``."""
    import numpy as np

    positions = rec.positions  # type: ignore[attr-defined]
    names = list(rec.markers)  # type: ignore[attr-defined]
    empty = [m for m in markers if m in names and np.isnan(positions[:, names.index(m)]).all()]
    if empty:
        print(
            f"warning: {path}: the model's markers {', '.join(empty)} are missing in every "
            "frame; recognition works without them, but worse",
            file=sys.stderr,
        )


def cmd_labels(args: argparse.Namespace) -> int:
    from streamrec.model import Model

    model = Model.load(args.model)
    for label, i in sorted(model.label_ids.items(), key=lambda kv: kv[1]):
        print(f"{i}\t{label}")
    return 0


def cmd_skeletons(args: argparse.Namespace) -> int:
    from streamrec.skeleton import load_skeleton, preset_names

    for name in preset_names():
        sk = load_skeleton(name)
        markers = len({m for names in sk.points.values() for m in names})
        print(f"{name:20s} {len(sk.points):2d} points from {markers:2d} marker names, up "
              f"{sk.up:2s} {sk.units or '':2s}  {sk.description}")  # fmt: skip
    print("\n(train --skeleton NAME|FILE; a file is TOML like streamrec/skeletons/*.toml, "
          "docs/SKELETONS.md)")  # fmt: skip
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from streamrec.skeleton import detect_skeleton, load_skeleton
    from streamrec.training.body import parse_body_option
    from streamrec.training.pose import motion_summary, parse_pose_option
    from streamrec.training.trainer import TrainOptions, train

    csv_units = None
    if args.skeleton not in ("auto", "none"):
        chosen = load_skeleton(args.skeleton)  # a bad name or file fails before reading
        csv_units = chosen.units
    takes = _takes(args.recordings, args.units, csv_units)
    parts = tuple(args.parts.split(",")) if args.parts else None
    skeleton = args.skeleton
    if skeleton == "auto" and parts is None:  # detected here, once, to say which
        found, why = detect_skeleton(takes[0][0].markers)
        print(("" if found else "warning: ") + why, file=sys.stderr)
        skeleton = found.name if found else "none"
    compile_notice("train")
    show = stages("train")

    def progress(stage: str, done: int, total: int) -> None:
        if show is not None:
            show(stage, done, total)

    body = dict(TrainOptions().body)
    for pair in args.body:
        key, value = parse_body_option(pair)
        body[key] = value
    if args.method:
        body["method"] = args.method
    pose = dict(TrainOptions().pose)
    for pair in args.pose:
        key, value = parse_pose_option(pair)
        pose[key] = value
    options = TrainOptions(parts=parts, body=body, pose=pose, skeleton=skeleton)
    model = train(takes, options, progress)
    model.save(args.output)
    kinds = sorted({lab.label for _, labels in takes for lab in labels})
    refs = {"pose": model.pose_references, "body": model.body_references}
    known = {r.label for r in refs.get(model.method, model.references)}
    lost = sorted(set(kinds) - known)
    t1 = model.training["table1"]
    print(
        f"trained on {len(takes)} recordings, {model.training['n_labels']} labelled motions "
        f"({len(kinds)} kinds); {len(model.references)} reference patterns over "
        f"{len(model.parts)} parts; default method {model.method}; wrote {args.output}",
        file=sys.stderr,
    )
    for line in motion_summary(takes, model.pose_references):
        print(line, file=sys.stderr)
    if lost:
        print(
            f"warning: no reference of the {model.method} method could tell these motions from "
            f"the rest of the training data, so they will not be recognized: {', '.join(lost)}",
            file=sys.stderr,
        )
    for part, row in t1.items():
        print(
            f"  {part:<14} segments {row['segments']:>6}  clusters {row['clusters']:>5}  "
            f"references {row['references']:>5}",
            file=sys.stderr,
        )
    return 0


def cmd_recognize(args: argparse.Namespace) -> int:
    from streamrec.events import Symbol
    from streamrec.formats import read_recording
    from streamrec.model import Model
    from streamrec.recognizer import Recognizer

    model = Model.load(args.model)
    rec = read_recording(args.recording, units=args.units)
    compile_notice("recognize")
    missing = [m for m in model.markers if m not in rec.markers]
    if missing:
        raise ConfigError(f"{args.recording}: lacks the model's markers {missing}")
    _missing_markers(args.recording, rec, model.markers)
    rec = rec.select(model.markers)
    r = Recognizer(
        model,
        mode=args.mode,
        method=args.method,
        symbols=not args.motions_only,
        candidates=args.candidates,
    )
    out = sys.stdout
    for event in r.update_block(rec.positions, rec.times) + r.flush():
        if args.motions_only and isinstance(event, Symbol):
            continue
        out.write(json.dumps(event.to_json()) + "\n")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from streamrec.evaluation.report import evaluate_recordings, format_report
    from streamrec.model import Model

    model = Model.load(args.model)
    takes = _takes(args.recordings, args.units)
    known = set(model.labels)
    unknown: dict[str, int] = {}
    for _, labels in takes:
        for lab in labels:
            if lab.label not in known:
                unknown[lab.label] = unknown.get(lab.label, 0) + 1
    if unknown:
        shown = ", ".join(f"{k} ({n})" for k, n in sorted(unknown.items()))
        print(
            f"warning: the model knows no motion of these labels; they count as misses: {shown}",
            file=sys.stderr,
        )
    compile_notice("evaluate")
    result = evaluate_recordings(
        model, takes, mode=args.mode, method=args.method, progress=bar("evaluate")
    )
    print(format_report(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from streamrec.evaluation.plot import plot_recording
    from streamrec.formats import read_recording, read_sidecar_labels
    from streamrec.model import Model

    model = Model.load(args.model)
    rec = read_recording(args.recording, units=args.units)
    try:
        labels = read_sidecar_labels(args.recording)
    except StreamrecError:
        labels = []
    plot_recording(
        model, rec, labels, args.output, part=args.part, t_from=args.t_from, t_to=args.t_to
    )
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


#: ``streamrec run``'s exit status when a sink did not deliver every event it was given.
EXIT_UNDELIVERED = 3


def _workers(text: str) -> int | str:
    """``--workers``: a whole number, or ``auto``."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number or auto, got {text!r}") from None


def cmd_run(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import logging
    import shutil
    import signal

    from streamrec.limits import back_gap_for
    from streamrec.live.pipeline import PipelineStats, PipelineStatus, run_pipeline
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
    if args.workers == "auto":
        cores = os.cpu_count() or 1
        many = source_url.scheme in ("osc", "mqtt", "mqtts", "nats")
        args.workers = cores if many and not keeps_frames else 1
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
        server = None
        if view_at is not None:
            from streamrec.live.view import start_view

            server = await start_view(model, *view_at)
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
            )  # fmt: skip
        source = make_source(source_url, model.markers, max_gap=args.max_gap, back_gap=back)
        try:
            async with source:
                name = getattr(source, "name", None) or source_url.url
                print(f"streamrec run: reading {name}", file=sys.stderr, flush=True)
                return await run_pipeline(
                    model,
                    source,
                    sinks,
                    status=show if tty else None,
                    stop=stop,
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
    if stats.undelivered:
        print(
            f"streamrec run: {stats.undelivered} accepted event(s) were not delivered by a sink "
            f"(exit status {EXIT_UNDELIVERED})",
            file=sys.stderr,
        )
        return EXIT_UNDELIVERED
    return 0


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="streamrec",
        description="Recognize human motion in motion-capture recordings and live streams.",
    )
    parser.add_argument("--version", action="version", version=f"streamrec {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "synth",
        help="write synthetic aerobic sessions with label sidecars",
        description="Write N synthetic 24-marker sessions (one performer each) with "
        "sidecar labels OUT_DIR/session_NNN.labels.csv. The same seed gives the same files.",
    )
    p.add_argument("out_dir", metavar="OUT_DIR")
    p.add_argument("--sessions", type=int, default=4, help="number of sessions (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--format", choices=("csv", "npz"), default="csv")
    p.add_argument("--fps", type=float, default=120.0, help="frame rate (default 120)")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser(
        "segment",
        help="print the segments of a recording as JSON lines",
        description="Cut every body part of RECORDING (.c3d, .csv, .npz) at its breakpoints "
        'and print one JSON line per segment: {"type": "segment", "part", "start", "end", '
        '"n_frames"} (seconds).',
    )
    p.add_argument("recording", metavar="RECORDING")
    p.add_argument("--parts", help="comma-separated markers to use as body parts (default all)")
    p.add_argument("--units", choices=("m", "cm", "mm"), help="units of a CSV file (default m)")
    p.add_argument("--v-min", type=float, help="speed threshold in m/s (default 0.10)")
    p.set_defaults(func=cmd_segment)

    p = sub.add_parser(
        "labels",
        help="the model's motions and their integer ids",
        description="Print each motion of MODEL with its stable integer id (what the OSC "
        "sink's full layout sends beside the name), one 'ID<TAB>LABEL' line each.",
    )
    p.add_argument("model", metavar="MODEL")
    p.set_defaults(func=cmd_labels)

    p = sub.add_parser(
        "skeletons",
        help="list the marker-set presets",
        description="List the skeleton presets: which capture system's markers make "
        "streamrec's body points (train --skeleton NAME|FILE).",
    )
    p.set_defaults(func=cmd_skeletons)

    p = sub.add_parser(
        "train",
        help="train a model on labelled recordings",
        description="Train a model on RECORDING files with label sidecars "
        "(take1.csv -> take1.labels.csv) and write it to MODEL (.npz).",
    )
    p.add_argument("recordings", nargs="+", metavar="RECORDING")
    p.add_argument("-o", "--output", required=True, metavar="MODEL")
    p.add_argument(
        "--skeleton",
        default="auto",
        metavar="NAME|FILE",
        help="the marker set: a preset (streamrec skeletons), a TOML file, 'auto' (default: "
        "the preset the markers match, said on stderr) or 'none' (markers as they are)",
    )
    p.add_argument("--parts", help="comma-separated markers to use as body parts")
    p.add_argument(
        "--units",
        choices=("m", "cm", "mm"),
        help="units of CSV files (default m, or the skeleton's)",
    )
    p.add_argument(
        "--body",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a whole-body spotter option, e.g. snap_s=0, hold=false, cover=false, "
        "horizon_s=1.0 (repeatable; see docs/RECOGNITION.md)",
    )
    p.add_argument(
        "--pose",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a pose-method option, e.g. horizon_s=0.5, hold=false, min_moving=0.8 "
        "(repeatable; see docs/RECOGNITION.md)",
    )
    p.add_argument(
        "--method", choices=METHODS, help="the model's default recognition method (pose)"
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "recognize",
        help="print the motions (and segments) recognized in a recording",
        description='One JSON object per line: {"type": "motion", "label", "start", "end", '
        '"score", "part", "decided_at"} and {"type": "segment", "part", "symbol", "start", '
        '"end"} (seconds).',
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("recording", metavar="RECORDING")
    p.add_argument(
        "--motions-only", action="store_true", help="print only motion (and candidate) lines"
    )
    p.add_argument(
        "--candidates",
        action="store_true",
        help="also emit early candidate events, each followed by its motion or a cancel "
        "(docs/RECOGNITION.md)",
    )
    p.add_argument("--mode", choices=("spotting", "sequential"), help="per-part spotting rule")
    p.add_argument("--method", choices=METHODS, help=METHOD_HELP)
    p.add_argument("--units", choices=("m", "cm", "mm"))
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser(
        "evaluate",
        help="score a model against labelled recordings",
        description="Recognize each RECORDING and score it against its label sidecar: "
        "segment accuracy (the paper's Table 2), event precision / recall / F1 (IoU >= 0.5), "
        "boundary error and latency.",
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("recordings", nargs="+", metavar="RECORDING")
    p.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    p.add_argument("--mode", choices=("spotting", "sequential"), help="per-part spotting rule")
    p.add_argument("--method", choices=METHODS, help=METHOD_HELP)
    p.add_argument("--units", choices=("m", "cm", "mm"))
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "plot",
        help="draw one recording: speed, breakpoints, symbols, motions",
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("recording", metavar="RECORDING")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png")
    p.add_argument("--part", help="body part whose speed is drawn (default: the first)")
    p.add_argument("--units", choices=("m", "cm", "mm"))
    p.add_argument("--from", dest="t_from", type=float, metavar="S",
                   help="draw from S seconds on (the recording's times)")  # fmt: skip
    p.add_argument("--to", dest="t_to", type=float, metavar="S",
                   help="draw up to S seconds (default: the end)")  # fmt: skip
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser(
        "run",
        help="recognize motions live from OSC, MQTT or a replayed recording",
        description="Recognize the motions of MODEL in a live stream (one recognizer per "
        "session) and send every event to every sink until the stream ends or SIGINT / "
        "SIGTERM, which flush the pending decisions first. A status line goes to stderr on "
        "a terminal. Sources: osc://HOST:PORT?layout=flat|markers|qtm, "
        "mqtt://HOST:PORT/mocap/+/frame?payload=auto|json|binary, file:PATH?rate=1&loop=1. "
        "Sinks: jsonl:- (default), jsonl:PATH, osc://HOST:PORT?prefix=/ADDR, "
        "mqtt://HOST:PORT?prefix=streamrec. The summary at the end names every loss by "
        "cause. Exit status: 0; 2 on a bad option or a failure; 3 when a sink did not "
        "deliver every event it was given; 130 when aborted (a second signal). "
        "See docs/LIVE.md.",
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("--source", required=True, metavar="URL", help="where frames come from")
    p.add_argument(
        "--sink", action="append", metavar="URL", help="where events go (repeatable; jsonl:-)"
    )
    p.add_argument(
        "--idle-flush",
        type=float,
        default=2.0,
        metavar="S",
        help="decide a session's pending motions once it sent nothing for S seconds while "
        "other sessions' frames kept coming (default 2; 0: off)",
    )
    p.add_argument(
        "--silence-flush",
        type=float,
        default=10.0,
        metavar="S",
        help="decide every session's pending motions once the source delivered nothing at "
        "all for S seconds; a shorter stall (a frozen broker) changes nothing (default 10; "
        "0: only at the end)",
    )
    p.add_argument(
        "--max-lag",
        type=float,
        default=0.0,
        metavar="S",
        help="load shedding: drop, unprocessed, a frame that waited more than S seconds "
        "since its receipt (counted as 'shed', per session), so latency stays bounded "
        "when the process cannot keep up (default 0: off; the bounded queue and the "
        "socket drop instead, counted too)",
    )
    p.add_argument(
        "--max-gap",
        type=float,
        default=MAX_GAP_S,
        metavar="S",
        help="a session's clock jumping more than S seconds (forwards, or back: a restarted "
        f"take) ends its stream and starts a new one (default {MAX_GAP_S:g})",
    )
    p.add_argument(
        "--workers",
        type=_workers,
        default="auto",
        metavar="N",
        help="worker processes, each session on one: an osc:// source's port shared "
        "(SO_REUSEPORT keeps each sender on one worker), an mqtt:// or nats:// source's "
        "sessions split by a stable hash; their events reach the sinks as one stream "
        "(default auto: one per core for osc, mqtt and nats sources without a record: "
        "sink, else 1)",
    )
    p.add_argument(
        "--view",
        metavar="HOST:PORT",
        help="serve a live web page of the stream, its symbols and events there (loopback "
        "unless another address is given; needs aiohttp: pip install 'streamrec[view]')",
    )
    p.add_argument(
        "--view-linger",
        type=float,
        default=0.0,
        metavar="S",
        help="keep the view up S seconds after the stream ends (default 0)",
    )
    p.add_argument(
        "--max-sessions",
        type=int,
        default=MAX_SESSIONS,
        metavar="N",
        help="sessions live at once; a new one flushes and evicts the least recently active "
        f"(default {MAX_SESSIONS})",
    )
    p.add_argument(
        "--candidates",
        action="store_true",
        help="also emit early candidate events, each followed by its motion or a cancel "
        "(docs/RECOGNITION.md)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log sessions and connections")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "demo",
        help="synthesize, train, then recognize a held-back session live over OSC",
        description="Synthesize N training sessions and one held back (another performer), "
        "train a model, start the live pipeline on a loopback OSC port, replay the held-back "
        "session into it, print the motions as they are recognized and the score against "
        "its labels.",
    )
    p.add_argument("--sessions", type=int, default=4, help="training sessions (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--port", type=int, default=0, help="UDP port (default 0: a free one)")
    p.add_argument(
        "--rate", type=float, default=8.0, help="replay speed, 1 = real time (default 8)"
    )
    p.add_argument("--out", metavar="DIR", help="keep the sessions, model and events here")
    p.add_argument("--exercises", metavar="LIST", help="comma-separated exercises (default all)")
    p.add_argument(
        "--view",
        metavar="HOST:PORT",
        help="serve the live web page there while the demo runs, e.g. 127.0.0.1:8080 "
        "(needs aiohttp: pip install 'streamrec[view]')",
    )
    p.add_argument(
        "--view-linger",
        type=float,
        default=float("inf"),
        metavar="S",
        help="with --view, keep the page up S seconds after the stream (default: until Ctrl-C)",
    )
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "sessions", 1) < 1:
        parser.error(f"--sessions must be at least 1, got {args.sessions}")
    try:
        return int(args.func(args))
    except StreamrecError as exc:
        print(f"streamrec {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `streamrec segment ... | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
