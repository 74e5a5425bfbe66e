"""The ``streamrec`` command."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .errors import StreamrecError


def _progress(label: str):
    """A one-line progress counter on a terminal, nothing otherwise."""
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        end = "\n" if done >= total else ""
        print(f"\r{label}: {done}/{total}", end=end, file=sys.stderr, flush=True)

    return show


def cmd_synth(args: argparse.Namespace) -> int:
    from .synth import write_sessions

    paths = write_sessions(
        Path(args.out_dir),
        args.sessions,
        args.seed,
        fmt=args.format,
        fps=args.fps,
        progress=_progress("sessions"),
    )
    for path in paths:
        print(path)
    return 0


def cmd_segment(args: argparse.Namespace) -> int:
    from .formats import read_recording
    from .segmenter import Segmenter, SegmenterOptions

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
