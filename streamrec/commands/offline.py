"""The ``streamrec`` subcommands on recordings and models on disk: ``synth``, ``segment``,
``labels``, ``skeletons``, ``train``, ``recognize``, ``evaluate`` and ``plot``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from streamrec.errors import ConfigError, StreamrecError
from streamrec.progress import bar, compile_notice, stages

if TYPE_CHECKING:
    from streamrec.recording import Recording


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
    from streamrec.stages.segmenter import Segmenter, SegmenterOptions

    rec = read_stated(args.recording, args.units)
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
    detected = []
    for p in paths:
        u = units or (csv_units if p.lower().endswith(".csv") else None)
        rec, labels = read_recording(p, units=u), read_sidecar_labels(p)
        if rec.units_note:
            detected.append((p, rec))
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
    if detected:
        p, rec = detected[0]
        more = f" (and {len(detected) - 1} more file(s) read so)" if len(detected) > 1 else ""
        print(f"note: {p}: {rec.units_note}{more}", file=sys.stderr)
    return takes


def read_stated(path: str, units: str | None) -> Recording:
    """The recording at ``path``; where its units were detected, a note says which."""
    from streamrec.formats import read_recording

    rec = read_recording(path, units=units)
    if rec.units_note:
        print(f"note: {path}: {rec.units_note}", file=sys.stderr)
    return rec


def _missing_markers(path: str, rec: object, markers: Sequence[str]) -> None:
    """Warn about the model's markers that are missing in every frame of ``rec`` (its
    markers those, in that order)."""
    import numpy as np

    positions = rec.positions  # type: ignore[attr-defined]
    empty = [m for i, m in enumerate(markers) if np.isnan(positions[:, i]).all()]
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
    from streamrec.commands.options import parse_body_option, parse_pose_option
    from streamrec.model_options import BodyMethodOptions, PoseMethodOptions
    from streamrec.skeleton import detect_skeleton, load_skeleton
    from streamrec.training.pose import motion_summary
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

    body = BodyMethodOptions(**dict(parse_body_option(pair) for pair in args.body))
    pose = PoseMethodOptions(**dict(parse_pose_option(pair) for pair in args.pose))
    methods, method = None, "pose"
    if args.method:
        method, methods = args.method[0], args.method[1:]
    options = TrainOptions(parts=parts, body=body, pose=pose, skeleton=skeleton, method=method,
                           methods=methods)  # fmt: skip
    model = train(takes, options, progress)
    model.save(args.output)
    kinds = sorted({lab.label for _, labels in takes for lab in labels})
    known = {r.label for r in model.part(model.method).references}
    lost = sorted(set(kinds) - known)
    t1 = model.training["table1"]
    print(
        f"trained on {len(takes)} recordings, {model.training['n_labels']} labelled motions "
        f"({len(kinds)} kinds); {model.references_text()}; default method {model.method}; "
        f"wrote {args.output}",
        file=sys.stderr,
    )
    for line in motion_summary(takes, model.pose.references):
        print(line, file=sys.stderr)
    for key in ("pose_grid", "pose_metric", "pose_tempo_variants", "pose_unexplained",
                "pose_filler"):  # fmt: skip
        if key in model.training:
            print(model.training[key], file=sys.stderr)
    if lost:
        print(
            f"warning: no reference of the {model.method} method could tell these motions from "
            f"the rest of the training data, so they will not be recognized: {', '.join(lost)}",
            file=sys.stderr,
        )
    per_part = bool(model.per_part.references)
    print(
        "primitive motions per part (the segment events' symbols"
        + ("; the per-part method's references)" if per_part else ")"),
        file=sys.stderr,
    )
    for part, row in t1.items():
        count = f"  per-part references {row['references']:>5}" if per_part else ""
        print(
            f"  {part:<14} segments {row['segments']:>6}  clusters {row['clusters']:>5}{count}",
            file=sys.stderr,
        )
    return 0


def cmd_recognize(args: argparse.Namespace) -> int:
    from streamrec.events import Symbol
    from streamrec.model import Model
    from streamrec.recognizer import Recognizer

    model = Model.load(args.model)
    rec = read_stated(args.recording, args.units)
    compile_notice("recognize")
    if rec.missing(model.markers):
        raise ConfigError(
            f"{args.recording}: lacks the model's markers {rec.why_missing(model.markers)}"
        )
    rec = rec.select(model.markers)
    _missing_markers(args.recording, rec, model.markers)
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
    from streamrec.formats import read_sidecar_labels
    from streamrec.model import Model

    model = Model.load(args.model)
    rec = read_stated(args.recording, args.units)
    try:
        labels = read_sidecar_labels(args.recording)
    except StreamrecError:
        labels = []
    plot_recording(
        model, rec, labels, args.output, part=args.part, t_from=args.t_from, t_to=args.t_to
    )
    print(f"wrote {args.output}", file=sys.stderr)
    return 0
