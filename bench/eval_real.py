"""Evaluation on real Kinect skeletons: MSR Action3D clips and MSRC-12 gesture sequences.

Run ``python bench/eval_real.py [--data DIR] [--json OUT]``. ``DIR`` defaults to
``$STREAMREC_SHARED_DATA`` or ``/work/shared/data``; without it the script says so and
exits 0. Every model is trained with default :class:`streamrec.train.TrainOptions`; nothing
is tuned per file, subject or gesture.

(a) MSR Action3D (``msr_action3d_subset/real_world_coordinates``: subjects 1-3, 20
    actions, about 3 repetitions each, 20 joints at a nominal 15 fps). Each clip is one
    motion spanning the whole clip, so its training label is ``Label(action, t_first,
    t_last)``. For each training subject (1, 2, 3) a model is trained on that subject's
    clips and classifies every clip of the other two subjects: the clip's prediction is the
    label of its best-scoring (lowest score) detection. Three choices of detection:
    ``body`` (fused whole-body detections only), ``part`` (the best per-part detection)
    and ``body|part`` (body, falling back to the best per-part detection when the body
    has none). A clip with no detection counts as wrong. Chance is 1/20.
(b) MSRC-12 (``msrc12_subset``: one person, gestures G1, G10, G11, G12, about 10
    repetitions per file, tagged with one action point per repetition). One model is
    trained on one file per gesture: G1 and G12 have two files (train on the first,
    test on the other); G10 and G11 have one each, split in halves by time between the
    middle two action points (train on the first half's instances, test on the second
    half). Training spans are estimated from the action points as ``[point - w, point +
    w]`` with ``w`` = half the median spacing between consecutive points of the training
    part. Spotted repetitions (body detections) are scored against the test action
    points with :func:`streamrec.metrics.action_point_scores` (a detection hits a point of
    its gesture that lies in its span, tolerance 0 s, one-to-one).
"""

from __future__ import annotations

import argparse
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
CHOICES = ("body", "part", "body|part")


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


# -- (a) MSR Action3D -----------------------------------------------------------------------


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
        " prediction: the label of the best-scoring detection (none = wrong)"
    )
    out: dict[str, Any] = {"n_clips": len(clips), "by_training_subject": {}}
    pooled = {c: [0, 0] for c in CHOICES}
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
            "references": len(model.references),
            "labels_with_references": len(model.labels),
            "train_segments_per_clip": {p: n / len(takes) for p, n in t1.items()},
            "per_subject": {},
        }
        test_n_sym: list[int] = []
        no_body = no_any = 0
        confusions: Counter[tuple[str, str]] = Counter()
        for test_subject in subjects:
            if test_subject == train_subject:
                continue
            counts = {c: [0, 0] for c in CHOICES}
            for a, s, _, rec in clips:
                if s != test_subject:
                    continue
                truth = MSR_ACTION3D_ACTIONS[a]
                events = run_recognizer(model, rec)
                body = [e for e in events if isinstance(e, Detection) and e.part == "body"]
                part = [e for e in events if isinstance(e, Detection) and e.part != "body"]
                test_n_sym.append(sum(1 for e in events if isinstance(e, Symbol)))
                no_body += not body
                no_any += not body and not part
                guess = {"body": _best(body), "part": _best(part)}
                guess["body|part"] = guess["body"] or guess["part"]
                if guess["body|part"] and guess["body|part"] != truth:
                    confusions[(truth, guess["body|part"])] += 1
                for c in CHOICES:
                    counts[c][0] += guess[c] == truth
                    counts[c][1] += 1
            res["per_subject"][str(test_subject)] = {
                c: {"correct": k, "clips": n, "accuracy": k / n if n else None}
                for c, (k, n) in counts.items()
            }
            for c in CHOICES:
                pooled[c][0] += counts[c][0]
                pooled[c][1] += counts[c][1]
            rows.append(
                [
                    f"train s{train_subject:02d} -> test s{test_subject:02d}",
                    counts["body"][1],
                    *(_pct(counts[c][0] / counts[c][1]) for c in CHOICES),
                ]
            )
        n_test = len(test_n_sym)
        overall = {}
        for c in CHOICES:
            k = sum(v[c]["correct"] for v in res["per_subject"].values())
            n = sum(v[c]["clips"] for v in res["per_subject"].values())
            overall[c] = {"correct": k, "clips": n, "accuracy": k / n if n else None}
        res["overall"] = overall
        res["test_clips_without_body_detection"] = no_body
        res["test_clips_without_any_detection"] = no_any
        res["test_symbols_per_clip_median"] = statistics.median(test_n_sym) if test_n_sym else 0
        res["top_confusions"] = [
            {"truth": t, "predicted": g, "clips": k} for (t, g), k in confusions.most_common(5)
        ]
        res["train_seconds"] = t_train
        out["by_training_subject"][str(train_subject)] = res
        rows.append(
            [
                f"train s{train_subject:02d} -> both others",
                overall["body"]["clips"],
                *(_pct(overall[c]["accuracy"]) for c in CHOICES),
            ]
        )
        n_frames = sum(rec.n_frames for rec, _ in takes)
        per_clip = statistics.mean(t1.values()) / len(takes)
        res["train_frames_per_segment"] = n_frames * len(t1) / max(1, sum(t1.values()))
        limits[str(train_subject)] = (
            f"    s{train_subject:02d}: {len(model.references)} references for "
            f"{len(model.labels)}/20 actions ({model.training.get('references_dropped', 0)} "
            f"dropped in calibration); training: {per_clip:.1f} segments per clip and part, "
            f"{res['train_frames_per_segment']:.1f} frames per segment\n"
            f"          test clips: {no_body}/{n_test} without a body detection, "
            f"{no_any}/{n_test} without any detection"
        )
    out["overall"] = {
        c: {"correct": k, "clips": n, "accuracy": k / n if n else None}
        for c, (k, n) in pooled.items()
    }
    rows.append(
        [
            "all train/test pairs",
            pooled["body"][1],
            *(_pct(k / n if n else None) for k, n in pooled.values()),
        ]
    )
    print()
    print(_grid(["training -> test subject", "clips", *CHOICES], rows))
    print("\n    what limits it:")
    for text in limits.values():
        print(text)
    sample = out["by_training_subject"].get("1", {}).get("top_confusions", [])
    if sample:
        print(
            "    most frequent confusions (train s01, body|part): "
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


def _name(tag: str) -> str:
    return " ".join(tag.split())  # "G1  lift outstretched arms" -> one space


def _half_width(points: list[float]) -> float:
    gaps = np.diff(sorted(points))
    return float(np.median(gaps)) / 2 if gaps.size else 1.0


def _span_labels(rec: Recording, points: list[tuple[float, str]]) -> tuple[list[Label], float]:
    w = _half_width([t for t, _ in points])
    lo, hi = float(rec.times[0]), float(rec.times[-1])
    return [Label(n, max(lo, t - w), min(hi, t + w)) for t, n in points], w


def msrc12(root: Path) -> dict[str, Any]:
    folder = root / "msrc12_subset"
    takes: dict[str, list[tuple[str, Recording, list[tuple[float, str]]]]] = {}
    for path in sorted(folder.glob("*.csv"), key=lambda p: (len(p.stem), p.stem)):
        rec, tags = read_msrc12_take(path)
        points = [(t, _name(n)) for t, n in tags]
        gesture = Counter(n for _, n in points).most_common(1)[0][0]
        takes.setdefault(gesture, []).append((path.stem, rec, points))
    print("\n(b) MSRC-12: spot repetitions, scored against the tagged action points")
    train_set: list[tuple[Recording, list[Label]]] = []
    test_set: list[tuple[str, Recording, list[tuple[float, str]]]] = []
    plan: list[list[Any]] = []
    for gesture, files in sorted(takes.items(), key=lambda kv: int(kv[0].split()[0][1:])):
        if len(files) >= 2:
            name, rec, points = files[0]
            labels, w = _span_labels(rec, points)
            train_set.append((rec, labels))
            for other in files[1:]:
                test_set.append(other)
            tests = ", ".join(f[0] for f in files[1:])
            n_test = sum(len(f[2]) for f in files[1:])
            plan.append([gesture, f"{name} (whole)", len(points), f"{w:.2f}", tests, n_test])
        else:
            name, rec, points = files[0]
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
    print(
        f"    model: {len(model.references)} references for {len(model.labels)} gestures "
        f"({model.training.get('references_dropped', 0)} dropped), parts "
        f"{', '.join(model.parts)}; trained in {time.perf_counter() - t0:.1f} s"
    )
    rows: list[list[Any]] = []
    all_body: list[Detection] = []
    all_points: list[tuple[float, str]] = []
    out: dict[str, Any] = {"plan": plan, "per_file": {}}
    offset = 0.0  # test files pooled on one clock, each shifted past the previous one
    for name, rec, points in test_set:
        events = run_recognizer(model, rec)
        body = [e for e in events if isinstance(e, Detection) and e.part == "body"]
        n_part = sum(1 for e in events if isinstance(e, Detection) and e.part != "body")
        sc = action_point_scores(body, points, 0.0, part="body")
        out["per_file"][name] = sc
        wrong = Counter(d.label for d in body if d.label != points[0][1])
        rows.append(
            [
                name,
                sc["n_points"],
                sc["n_detections"],
                sc["n_hits"],
                f"{sc['precision']:.3f}",
                f"{sc['recall']:.3f}",
                f"{sc['f1']:.3f}",
                sum(wrong.values()),
                n_part,
            ]
        )
        shift = offset - float(rec.times[0])
        for d in body:
            all_body.append(
                Detection(
                    d.label,
                    d.part,
                    d.start + shift,
                    d.end + shift,
                    d.score,
                    d.decided_at + shift,
                    d.start_frame,
                    d.end_frame,
                )
            )
        all_points.extend((t + shift, n) for t, n in points)
        offset += rec.duration + 10.0
    total = action_point_scores(all_body, all_points, 0.0, part="body")
    out["overall"] = total
    rows.append(
        [
            "all test files",
            total["n_points"],
            total["n_detections"],
            total["n_hits"],
            f"{total['precision']:.3f}",
            f"{total['recall']:.3f}",
            f"{total['f1']:.3f}",
            sum(r[7] for r in rows),
            sum(r[8] for r in rows),
        ]
    )
    print()
    print(
        _grid(
            [
                "test file",
                "points",
                "detections",
                "hits",
                "P",
                "R",
                "F1",
                "other gesture",
                "part dets",
            ],
            rows,
        )
    )
    lat = total["latency_s"]
    few = "-".join(str(n) for n in sorted({int(r[2]) for r in plan if "<" in str(r[1])}))
    print(
        f"    body detections, tolerance 0 s; 'other gesture' = body detections of a gesture "
        f"not performed in that file (false alarms);\n    latency (decision time - action "
        f"point) over hits: {'n/a' if lat is None else f'{lat:.2f} s'}"
    )
    print(
        f"    what limits it: one performer; {few} training instances for G10/G11 (half a "
        "file); training spans guessed from action\n    points, so a reference may begin or end "
        "mid-stroke; Kinect joints at 30 Hz with tracking jitter."
    )
    n_other = sum(int(r[7]) for r in rows[:-1])
    n_false = total["n_detections"] - total["n_hits"]
    print(
        f"    Of the {n_false} false alarms, {n_other} name a gesture not performed in the file "
        f"and {n_false - n_other} are extra detections of the\n    performed gesture (a "
        "repetition found twice, or a span that misses its action point); misses are "
        "repetitions\n    that no body event covered."
    )
    return out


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
