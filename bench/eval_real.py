"""Evaluation on real Kinect skeletons: MSR Action3D clips and MSRC-12 gesture sequences.

Run ``python bench/eval_real.py [--data DIR] [--json OUT]``. ``DIR`` defaults to
``$STREAMREC_SHARED_DATA`` or ``/work/shared/data``; without it the script says so and
exits 0. Every model is trained once, with default :class:`streamrec.train.TrainOptions`;
nothing is tuned per file, subject or gesture. Each trained model is then run twice on
every test recording with :func:`streamrec.evaluation.run_recognizer`, once per
recognition method:

- ``method="body"`` (the default): whole-body CDP over body states; it emits whole-body
  detections (``part == "body"``) only;
- ``method="parts"`` (the paper's): per-part CDP; it emits per-part detections (``part`` =
  a body part) and the fused whole-body detections (``part == "body"``).

(a) MSR Action3D (``msr_action3d_subset/real_world_coordinates``: subjects 1-3, 20
    actions, about 3 repetitions each, 20 joints at a nominal 15 fps). Each clip is one
    motion spanning the whole clip, so its training label is ``Label(action, t_first,
    t_last)``. For each training subject (1, 2, 3) a model is trained on that subject's
    clips and classifies every clip of the other two subjects: the clip's prediction is the
    label of a best-scoring (lowest score) detection. Four columns, one per choice of
    detection: ``body`` (the body method's best detection), ``parts`` (the parts method's
    best fused whole-body detection), ``part`` (the parts method's best per-part
    detection) and ``parts|part`` (``parts``, falling back to ``part`` when the parts
    method fused nothing). A clip with no detection of the choice counts as wrong. Chance
    is 1/20. Printed: one row per (training, test) subject pair, one per training subject
    (both other subjects) and one pooled over all pairs; then, per training subject, what
    limits it (body and per-part references kept, actions covered, training segments, and
    per method the test clips without any detection); the most frequent confusions of the
    body method for training subject 1. The JSON holds the accuracies per choice.
(b) MSRC-12 (``msrc12_subset``: one person, gestures G1, G10, G11, G12, about 10
    repetitions per file, tagged with one action point per repetition). One model is
    trained on one file per gesture: G1 and G12 have two files (train on the first,
    test on the other); G10 and G11 have one each, split in halves by time between the
    middle two action points (train on the first half's instances, test on the second
    half). Training spans are estimated from the action points as ``[point - w, point +
    w]`` with ``w`` = half the median spacing between consecutive points of the training
    part. Each method's spotted repetitions (its whole-body detections) are scored against
    the test action points with :func:`streamrec.metrics.action_point_scores` (a detection
    hits a point of its gesture that lies in its span, tolerance 0 s, one-to-one). Printed:
    one table with a row per (test file, method) and an overall row per method (the test
    files pooled on one clock): points, detections, hits, precision, recall, F1, mean
    latency over hits, false alarms naming a gesture not performed in the file, and
    per-part detections; then per method how its false alarms split. The JSON holds
    ``by_method[METHOD]`` = ``{"per_file", "overall", "false_alarms"}``; the top-level
    ``per_file`` and ``overall`` repeat the body method's, as before.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.errors import StreamrecError  # noqa: E402
from streamrec.evaluation import run_recognizer  # noqa: E402
from streamrec.events import Detection, Symbol  # noqa: E402
from streamrec.formats.datasets import (  # noqa: E402
    MSR_ACTION3D_ACTIONS,
    msr_action3d_info,
    read_msr_action3d,
    read_msrc12_take,
)
from streamrec.metrics import action_point_scores  # noqa: E402
from streamrec.model import Model  # noqa: E402
from streamrec.recording import Label, Recording  # noqa: E402
from streamrec.train import TrainOptions, train  # noqa: E402

DEFAULT_DATA = Path(os.environ.get("STREAMREC_SHARED_DATA", "/work/shared/data"))
METHODS = ("body", "parts")
CHOICES = ("body", "parts", "part", "parts|part")


def _grid(head: list[str], rows: list[list[Any]]) -> str:
    cells = [head, *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[k]) for r in cells) for k in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in cells
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _best(dets: list[Detection]) -> str | None:
    return min(dets, key=lambda d: d.score).label if dets else None


@dataclasses.dataclass(frozen=True)
class Run:
    """What one recognition method emitted on one recording."""

    body: list[Detection]  # whole-body detections, part == "body"
    part: list[Detection]  # per-part detections (the parts method only)
    n_symbols: int

    @property
    def empty(self) -> bool:
        return not self.body and not self.part


def _run(model: Model, rec: Recording, method: str) -> Run:
    events = run_recognizer(model, rec, method=method)
    dets = [e for e in events if isinstance(e, Detection)]
    return Run(
        body=[d for d in dets if d.part == "body"],
        part=[d for d in dets if d.part != "body"],
        n_symbols=sum(1 for e in events if isinstance(e, Symbol)),
    )


def _references(model: Model, noun: str, total: int | None = None) -> tuple[str, str]:
    """How many body and per-part references the model kept, for how many ``noun``."""
    of = "" if total is None else f"/{total}"
    body = {r.label for r in model.body_references}
    part = {r.label for r in model.references}
    return (
        f"{len(model.body_references)} body references for {len(body)}{of} {noun} "
        f"({model.training.get('body_references_dropped', 0)} dropped in calibration)",
        f"{len(model.references)} per-part references for {len(part)}{of} {noun} "
        f"({model.training.get('references_dropped', 0)} dropped)",
    )


# -- (a) MSR Action3D -----------------------------------------------------------------------


def _accuracy(k: int, n: int) -> dict[str, Any]:
    return {"correct": k, "clips": n, "accuracy": k / n if n else None}


def _guesses(runs: dict[str, Run]) -> dict[str, str | None]:
    """The predicted label of a clip for every choice of :data:`CHOICES`."""
    guess = {
        "body": _best(runs["body"].body),
        "parts": _best(runs["parts"].body),
        "part": _best(runs["parts"].part),
    }
    guess["parts|part"] = guess["parts"] or guess["part"]
    return guess


@dataclasses.dataclass
class Tally:
    """Classification counts over test clips: per choice, per method, and the confusions."""

    counts: dict[str, list[int]] = dataclasses.field(
        default_factory=lambda: {c: [0, 0] for c in CHOICES}
    )  # choice -> [correct, clips]
    #: method -> clips on which it emitted no detection at all
    empty: Counter[str] = dataclasses.field(default_factory=Counter)
    no_fused: int = 0  # clips on which the parts method fused no body detection
    n_symbols: list[int] = dataclasses.field(default_factory=list)  # per clip
    confusions: Counter[tuple[str, str]] = dataclasses.field(default_factory=Counter)
    seconds: Counter[str] = dataclasses.field(default_factory=Counter)  # method -> s

    def add(self, other: Tally) -> None:
        for c in CHOICES:
            self.counts[c][0] += other.counts[c][0]
            self.counts[c][1] += other.counts[c][1]
        self.empty.update(other.empty)
        self.no_fused += other.no_fused
        self.n_symbols += other.n_symbols
        self.confusions.update(other.confusions)
        self.seconds.update(other.seconds)

    def accuracy(self) -> dict[str, dict[str, Any]]:
        return {c: _accuracy(k, n) for c, (k, n) in self.counts.items()}

    def cells(self) -> list[str]:
        return [_pct(v["accuracy"]) for v in self.accuracy().values()]


def _classify(model: Model, clips: list[tuple[int, int, int, Recording]]) -> Tally:
    """Both methods on every clip; the body method's guess feeds the confusions."""
    tally = Tally()
    for a, _, _, rec in clips:
        truth = MSR_ACTION3D_ACTIONS[a]
        runs: dict[str, Run] = {}
        for m in METHODS:
            t0 = time.perf_counter()
            runs[m] = _run(model, rec, m)
            tally.seconds[m] += time.perf_counter() - t0
            tally.empty[m] += runs[m].empty
        tally.no_fused += not runs["parts"].body
        tally.n_symbols.append(runs["parts"].n_symbols)
        guess = _guesses(runs)
        if guess["body"] and guess["body"] != truth:
            tally.confusions[(truth, guess["body"])] += 1
        for c in CHOICES:
            tally.counts[c][0] += guess[c] == truth
            tally.counts[c][1] += 1
    return tally


def msr_action3d(root: Path) -> dict[str, Any]:
    folder = root / "msr_action3d_subset" / "real_world_coordinates"
    clips: list[tuple[int, int, int, Recording]] = []
    for path in sorted(folder.glob("*_skeleton3D.txt")):
        action, subject, rep = msr_action3d_info(path)
        clips.append((action, subject, rep, read_msr_action3d(path)))
    subjects = sorted({c[1] for c in clips})
    frames = [c[3].n_frames for c in clips]
    print("(a) MSR Action3D: classify isolated clips")
    print(
        f"    {len(clips)} clips, subjects {subjects}, {len({c[0] for c in clips})} actions; "
        f"{min(frames)}-{max(frames)} frames per clip (median {statistics.median(frames):g}) "
        f"at {clips[0][3].fps:g} fps; chance = 1/20 = 5.0 %"
    )
    print(
        "    training label: Label(action, first frame time, last frame time), the whole clip;"
        " prediction: the label of the best-scoring detection (none = wrong)\n"
        "    one model per training subject, run with method='body' and with method='parts':"
        " body = body method; parts = parts method's\n    fused body detections; part = its "
        "per-part detections; parts|part = parts, else part"
    )
    out: dict[str, Any] = {"n_clips": len(clips), "choices": CHOICES, "by_training_subject": {}}
    pooled = Tally()
    rows: list[list[Any]] = []
    limits: dict[str, Any] = {}
    for train_subject in subjects:
        t0 = time.perf_counter()
        takes = [
            (rec, [Label(MSR_ACTION3D_ACTIONS[a], float(rec.times[0]), float(rec.times[-1]))])
            for a, s, _, rec in clips
            if s == train_subject
        ]
        try:
            model = train(takes, TrainOptions())
        except StreamrecError as exc:
            print(f"    training on subject {train_subject} failed: {exc}")
            continue
        t_train = time.perf_counter() - t0
        t1 = table1_segments(model)
        res: dict[str, Any] = {
            "n_training_clips": len(takes),
            "body_references": len(model.body_references),
            "references": len(model.references),
            "labels_with_references": len(model.labels),
            "train_segments_per_clip": {p: n / len(takes) for p, n in t1.items()},
            "per_subject": {},
        }
        total = Tally()
        for test_subject in subjects:
            if test_subject == train_subject:
                continue
            tally = _classify(model, [c for c in clips if c[1] == test_subject])
            res["per_subject"][str(test_subject)] = tally.accuracy()
            total.add(tally)
            rows.append(
                [
                    f"train s{train_subject:02d} -> test s{test_subject:02d}",
                    tally.counts["body"][1],
                    *tally.cells(),
                ]
            )
        pooled.add(total)
        n_test = total.counts["body"][1]
        res["overall"] = total.accuracy()
        res["test_clips_without_any_detection"] = {m: total.empty[m] for m in METHODS}
        res["test_clips_without_fused_body_detection_parts"] = total.no_fused
        res["test_symbols_per_clip_median"] = (
            statistics.median(total.n_symbols) if total.n_symbols else 0
        )
        res["top_confusions_body_method"] = [
            {"truth": t, "predicted": g, "clips": k}
            for (t, g), k in total.confusions.most_common(5)
        ]
        res["train_seconds"] = t_train
        res["recognize_seconds"] = {m: total.seconds[m] for m in METHODS}
        out["by_training_subject"][str(train_subject)] = res
        rows.append([f"train s{train_subject:02d} -> both others", n_test, *total.cells()])
        n_frames = sum(rec.n_frames for rec, _ in takes)
        per_clip = statistics.mean(t1.values()) / len(takes)
        res["train_frames_per_segment"] = n_frames * len(t1) / max(1, sum(t1.values()))
        body_refs, part_refs = _references(model, "actions", 20)
        limits[str(train_subject)] = (
            f"    s{train_subject:02d}: {body_refs},\n          {part_refs}\n"
            f"          training: {per_clip:.1f} segments per clip and part, "
            f"{res['train_frames_per_segment']:.1f} frames per segment\n"
            f"          test clips without any detection: body method "
            f"{total.empty['body']}/{n_test}, parts method {total.empty['parts']}/{n_test} "
            f"({total.no_fused}/{n_test} without a fused body detection)"
        )
    out["overall"] = pooled.accuracy()
    rows.append(["all train/test pairs", pooled.counts["body"][1], *pooled.cells()])
    print()
    print(_grid(["training -> test subject", "clips", *CHOICES], rows))
    print("\n    what limits it:")
    for text in limits.values():
        print(text)
    sample = out["by_training_subject"].get("1", {}).get("top_confusions_body_method", [])
    if sample:
        print(
            "    most frequent confusions (train s01, body method): "
            + "; ".join(f"{c['truth']} -> {c['predicted']} x{c['clips']}" for c in sample)
        )
    steps = [
        float(np.nanmedian(np.linalg.norm(np.diff(rec.positions, axis=0), axis=2)))
        for _, _, _, rec in clips
        if rec.n_frames > 1
    ]
    fr = TrainOptions().segmenter.frames(clips[0][3].fps)
    print(
        f"    At 15 fps the default segmenter thresholds become a smoothing half-width of "
        f"{fr['h']} frames and a minimum gap of {fr['min_gap']} frame(s),\n"
        f"    so tracking jitter (the median step of a joint between frames is "
        f"{100 * statistics.median(steps):.1f} cm, {15 * statistics.median(steps):.2f} m/s, "
        f"above v_min {TrainOptions().segmenter.v_min:g} m/s) cuts\n"
        "    every part of a clip into many segments of a few frames: the symbol strings are "
        "long and noisy, so few references\n"
        "    survive calibration and few test clips match any of them well enough. Each "
        "training subject gives only 2-3 repetitions\n"
        "    per action, the clips hold no unlabelled time (a threshold sees only its own "
        "motion's other repetitions), and the 20\n"
        "    actions share strokes (arm waves, punches, throws)."
    )
    return out


def table1_segments(model: Model) -> dict[str, int]:
    t1 = model.training.get("table1", {})
    return {p: int(t1.get(p, {}).get("segments", 0)) for p in model.parts}


# -- (b) MSRC-12 ------------------------------------------------------------------------------

TestFile = tuple[str, Recording, list[tuple[float, str]]]


def _name(tag: str) -> str:
    return " ".join(tag.split())  # "G1  lift outstretched arms" -> one space


def _half_width(points: list[float]) -> float:
    gaps = np.diff(sorted(points))
    return float(np.median(gaps)) / 2 if gaps.size else 1.0


def _span_labels(rec: Recording, points: list[tuple[float, str]]) -> tuple[list[Label], float]:
    w = _half_width([t for t, _ in points])
    lo, hi = float(rec.times[0]), float(rec.times[-1])
    return [Label(n, max(lo, t - w), min(hi, t + w)) for t, n in points], w


def _shifted(d: Detection, shift: float) -> Detection:
    return dataclasses.replace(
        d, start=d.start + shift, end=d.end + shift, decided_at=d.decided_at + shift
    )


def _spot(model: Model, test_set: list[TestFile], method: str) -> dict[str, Any]:
    """One method's body detections on every test file, scored per file and pooled.

    The test files are pooled on one clock, each shifted 10 s past the previous one.
    """
    per_file: dict[str, Any] = {}
    other: dict[str, int] = {}
    n_part: dict[str, int] = {}
    pooled_dets: list[Detection] = []
    pooled_points: list[tuple[float, str]] = []
    offset = 0.0
    for name, rec, points in test_set:
        run = _run(model, rec, method)
        per_file[name] = action_point_scores(run.body, points, 0.0, part="body")
        other[name] = sum(1 for d in run.body if d.label != points[0][1])
        n_part[name] = len(run.part)
        shift = offset - float(rec.times[0])
        pooled_dets += [_shifted(d, shift) for d in run.body]
        pooled_points += [(t + shift, n) for t, n in points]
        offset += rec.duration + 10.0
    overall = action_point_scores(pooled_dets, pooled_points, 0.0, part="body")
    n_false = overall["n_detections"] - overall["n_hits"]
    n_other = sum(other.values())
    return {
        "per_file": per_file,
        "overall": overall,
        "false_alarms": {
            "total": n_false,
            "other_gesture": n_other,
            "performed_gesture": n_false - n_other,
            "other_gesture_per_file": other,
        },
        "part_detections_per_file": n_part,
    }


def _score_row(name: str, method: str, sc: dict[str, Any], n_other: int, n_part: int) -> list:
    lat = sc["latency_s"]
    return [
        name,
        method,
        sc["n_points"],
        sc["n_detections"],
        sc["n_hits"],
        f"{sc['precision']:.3f}",
        f"{sc['recall']:.3f}",
        f"{sc['f1']:.3f}",
        "n/a" if lat is None else f"{lat:.2f}",
        n_other,
        n_part,
    ]


def _plan(
    takes: dict[str, list[TestFile]],
) -> tuple[list[tuple[Recording, list[Label]]], list[TestFile], list[list[Any]]]:
    """The training set, the test set and the printed plan, one line per gesture."""
    train_set: list[tuple[Recording, list[Label]]] = []
    test_set: list[TestFile] = []
    plan: list[list[Any]] = []
    for gesture, files in sorted(takes.items(), key=lambda kv: int(kv[0].split()[0][1:])):
        name, rec, points = files[0]
        if len(files) >= 2:
            labels, w = _span_labels(rec, points)
            train_set.append((rec, labels))
            test_set += files[1:]
            tests = ", ".join(f[0] for f in files[1:])
            n_test = sum(len(f[2]) for f in files[1:])
            plan.append([gesture, f"{name} (whole)", len(points), f"{w:.2f}", tests, n_test])
            continue
        ts = sorted(t for t, _ in points)
        k = len(ts) // 2
        t_split = 0.5 * (ts[k - 1] + ts[k])
        cut = int(np.searchsorted(rec.times, t_split))
        first, second = rec.frames(0, cut), rec.frames(cut, rec.n_frames)
        p1 = [(t, n) for t, n in points if t < t_split]
        p2 = [(t, n) for t, n in points if t >= t_split]
        labels, w = _span_labels(first, p1)
        train_set.append((first, labels))
        test_set.append((f"{name} (2nd half)", second, p2))
        plan.append(
            [
                gesture,
                f"{name} < {t_split:.1f} s",
                len(p1),
                f"{w:.2f}",
                f"{name} >= {t_split:.1f} s",
                len(p2),
            ]
        )
    return train_set, test_set, plan


def msrc12(root: Path) -> dict[str, Any]:
    folder = root / "msrc12_subset"
    takes: dict[str, list[TestFile]] = {}
    for path in sorted(folder.glob("*.csv"), key=lambda p: (len(p.stem), p.stem)):
        rec, tags = read_msrc12_take(path)
        points = [(t, _name(n)) for t, n in tags]
        gesture = Counter(n for _, n in points).most_common(1)[0][0]
        takes.setdefault(gesture, []).append((path.stem, rec, points))
    print("\n(b) MSRC-12: spot repetitions, scored against the tagged action points")
    train_set, test_set, plan = _plan(takes)
    print(
        _grid(["gesture", "trained on", "instances", "w (s)", "tested on", "action points"], plan)
    )
    print(
        "    training spans are estimated: [point - w, point + w], w = half the median spacing "
        "between consecutive action points\n    of the training part (the data has one action "
        "point per repetition, no start/end)"
    )
    t0 = time.perf_counter()
    model = train(train_set, TrainOptions())
    body_refs, part_refs = _references(model, "gestures")
    print(
        f"    model: {body_refs},\n           {part_refs}; trained in "
        f"{time.perf_counter() - t0:.1f} s, run with method='body' and with method='parts'\n"
        f"           parts {', '.join(model.parts)}"
    )
    by_method = {m: _spot(model, test_set, m) for m in METHODS}
    rows: list[list[Any]] = []
    for name, _, _ in test_set:
        for m, r in by_method.items():
            fa = r["false_alarms"]["other_gesture_per_file"][name]
            rows.append(
                _score_row(name, m, r["per_file"][name], fa, r["part_detections_per_file"][name])
            )
    for m, r in by_method.items():
        fa = r["false_alarms"]["other_gesture"]
        rows.append(
            _score_row(
                "all test files", m, r["overall"], fa, sum(r["part_detections_per_file"].values())
            )
        )
    print()
    head = ["test file", "method", "points", "detections", "hits", "P", "R", "F1"]
    head += ["latency (s)", "other gesture", "part dets"]
    print(_grid(head, rows))
    few = "-".join(str(n) for n in sorted({int(r[2]) for r in plan if "<" in str(r[1])}))
    print(
        "    scored: each method's body detections, tolerance 0 s; latency = mean over hits of "
        "decision time - action point;\n    'other gesture' = body detections of a gesture "
        "not performed in that file (false alarms); 'part dets' = per-part\n    detections "
        "(the parts method only; not scored)"
    )
    print(
        f"    what limits it: one performer; {few} training instances for G10/G11 (half a "
        "file); training spans guessed from action\n    points, so a reference may begin or end "
        "mid-stroke; Kinect joints at 30 Hz with tracking jitter."
    )
    for m, r in by_method.items():
        fa, sc = r["false_alarms"], r["overall"]
        print(
            f"    {m} method: of its {fa['total']} false alarms, {fa['other_gesture']} name a "
            f"gesture not performed in the file and\n      {fa['performed_gesture']} are extra "
            f"detections of the performed gesture; {sc['n_points'] - sc['n_hits']} misses"
        )
    print(
        "    (an extra detection: a repetition found twice, or a span that misses its action "
        "point; a miss: a repetition that no\n    body event of the method covered)"
    )
    return {
        "plan": plan,
        "model": {
            "body_references": len(model.body_references),
            "references": len(model.references),
            "labels": model.labels,
        },
        "by_method": by_method,
        "per_file": by_method["body"]["per_file"],
        "overall": by_method["body"]["overall"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the shared data folder")
    ap.add_argument("--json", type=Path, help="write the results as JSON to this file")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(f"skipped: no real data at {args.data} (set STREAMREC_SHARED_DATA or --data)")
        return 0
    result: dict[str, Any] = {}
    if (args.data / "msr_action3d_subset" / "real_world_coordinates").is_dir():
        result["msr_action3d"] = msr_action3d(args.data)
    else:
        print(f"(a) skipped: {args.data / 'msr_action3d_subset'} not found")
    if (args.data / "msrc12_subset").is_dir():
        result["msrc12"] = msrc12(args.data)
    else:
        print(f"(b) skipped: {args.data / 'msrc12_subset'} not found")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, allow_nan=False, default=str))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
