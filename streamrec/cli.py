"""The ``streamrec`` command."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from streamrec import __version__
from streamrec.commands.live import EXIT_UNDELIVERED as EXIT_UNDELIVERED  # (re-exported)
from streamrec.commands.live import cmd_demo, cmd_run
from streamrec.commands.offline import (
    cmd_evaluate,
    cmd_labels,
    cmd_plot,
    cmd_recognize,
    cmd_segment,
    cmd_skeletons,
    cmd_synth,
    cmd_train,
)
from streamrec.errors import StreamrecError
from streamrec.limits import MAX_GAP_S, MAX_SESSIONS

#: ``streamrec.model.METHODS``, repeated here so that ``--help`` needs no numba import.
METHODS = ("pose", "body", "parts")
METHOD_HELP = (
    "recognition method: pose (CDP over body-frame poses, the default), body (CDP over "
    "symbol states) or parts (the paper's per-part CDP and votes)"
)


def _workers(text: str) -> int | str:
    """``--workers``: a whole number, or ``auto``."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number or auto, got {text!r}") from None


def _methods(text: str) -> tuple[str, ...]:
    """``train --method``: one method or a comma list, the first the model's default."""
    names = tuple(m.strip() for m in text.split(","))
    bad = [m for m in names if m not in METHODS]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"one of {', '.join(METHODS)} or a comma list of them, got {text!r}"
        )
    return names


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
        "--method",
        type=_methods,
        metavar="METHOD[,METHOD...]",
        help="the methods to train (pose, body, parts; default pose): the first is the "
        "model's default, the others can be asked for with recognize --method",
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
        help="recognize motions live from OSC, MQTT, NATS, QTM, NatNet, LSL or a recording",
        description="Recognize the motions of MODEL in a live stream (one recognizer per "
        "session) and send every event to every sink until the stream ends or SIGINT / "
        "SIGTERM, which flush the pending decisions first. A status line goes to stderr on "
        "a terminal. Sources: "
        "osc://HOST:PORT?layout=flat|markers|qtm|wekinator|kinectv2osc|osceleton, "
        "mqtt[s]://HOST:PORT/mocap/+/frame?payload=auto|json|binary, "
        "nats://HOST:PORT/mocap.*.frame, qtm://HOST, natnet://HOST (OptiTrack Motive), "
        "lsl://NAME, "
        "file:PATH?rate=1&loop=1 (.c3d .csv .trc .bvh .npz). "
        "Sinks: jsonl:- (default), jsonl:PATH, osc://HOST:PORT?prefix=/ADDR, "
        "mqtt[s]://HOST:PORT?prefix=streamrec, nats://HOST:PORT?prefix=streamrec, "
        "lsl:NAME (an LSL marker stream, beside EEG), "
        "record:PATH.npz (the frames, to label and train on); every event sink takes "
        "?events=motion,segment,candidate,cancel. The summary at the end names every loss by "
        "cause. Exit status: 0; 2 on a bad option or a failure; 3 when something accepted "
        "was lost (a sink did not deliver every event it was given, or a worker process "
        "died); 130 when aborted (a second signal). "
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
        "--teach",
        metavar="DIR",
        help="teach it live: record labelled examples from the stream into DIR (OSC "
        "commands on --control, or the --view page's buttons), train on DIR's takes and "
        "swap the new model in without losing a frame (one process; see docs/LIVE.md)",
    )
    p.add_argument(
        "--control",
        metavar="HOST:PORT",
        default="127.0.0.1:9100",
        help="with --teach: where its commands come: [osc://]HOST:PORT, OSC "
        "/streamrec/teach/record LABEL, /stop, /cancel, /train (default 127.0.0.1:9100); "
        "or mqtt[s]://[USER@]HOST[:PORT][?prefix=streamrec], messages on "
        "PREFIX/teach/record (payload LABEL), /stop, /cancel, /train",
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
    p.add_argument(
        "--stats",
        metavar="PATH",
        help="at the end, write the run's figures to PATH as JSON: every counter of the "
        "summary, the losses by cause, each sink's and each session's",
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
