"""Recognition on real Kinect skeletons of people the model has never seen, beside a
plain DTW template baseline (``bench/dtw_baseline.py``) on the same splits.

Run ``python bench/eval_real.py [--data DIR] [--json OUT] [--methods pose,body,parts]
[--quick]``. ``DIR`` defaults to ``$STREAMREC_SHARED_DATA`` or ``/work/shared/data``;
without it the script says so and exits 0. Every model is trained with default
:class:`streamrec.training.trainer.TrainOptions`; nothing is tuned per file, subject or motion.

1. **MSR Action3D, cross-subject** (the literature's protocol): train on subjects 1 3 5 7
   9, test on 2 4 6 8 10, all 20 actions, the 557 clips of the CVPR 2012 list. A clip's
   prediction is the label of its lowest-score whole-body detection (none: wrong).
2. **Continuous streams** of the test subjects: per subject, their clips in a seeded
   random order, joined by a 1.0 s rest (the last frame held) and a 0.5 s transition
   (every joint interpolated linearly to the next clip's first frame). The transitions
   are artificial. Truth = each clip's span; event F1 (same label, IoU >= 0.5), decision
   latency (``decided_at`` - true end) p50 / p90 over matched events.
3. **MSRC-12** (person p22, 6 files, 4 gestures): each file split in time between its
   two middle action points; one model trained on every file's first half (spans
   ``point +- w``, ``w`` half the median spacing of points), spotting each second half;
   action-point F1 (a detection hits a point of its gesture inside its span).
   The same streams are also scored with no rest (each clip runs into the next over a
   0.3 s transition), closer to continuous performance; with *no pause* at all (each clip
   cut to its moving part, straight into the next over 0.1 s: ``bench/natural.py``); as
   an *open set with no pause* (each taught clip followed by an untaught one); as an
   *open set*: a model
   taught half the actions (every other one, then the other half) spots streams of all
   20, where an event on an untaught motion is a false one; and with a *small
   vocabulary*: 5 actions taught (every 4th), on streams of those 5 and of all 20.
   *Untaught movement of other people*: the model of all 20 actions on each test clip
   followed at once by a Kinder-Gator adult's trial of a motion MSR lacks (swim, climb a
   ladder, a jumping jack, a letter drawn or made with the body, ...; resampled to 15 Hz,
   put on one spot), where an event on a Kinder-Gator trial is a false one.
   **Kinder-Gator** (``kindergator_adults``, 10 adults, 58 free-form motions, 51 labels):
   cross-person, 5 -> 5 both ways, trial accuracy and stream F1 on each person's trials
   joined in performed order.
4. **Learning curve**: (1)-(2) with 1, 3 and 5 training clips per action (the first of
   the training subjects in subject, repetition order); then trained on one training
   subject at a time (one performer's 2-3 examples of each motion, as on a capture
   stage), each beside the baseline trained on the same clips.
5. **Speed**: ``recognize`` frames/s on one continuous stream, beside the baseline's
   spotter on the same stream in the same run; then the same on a synthetic 24-marker
   120 Hz session (a model of three synthetic performers, a fourth one's session), since
   the baseline's cost grows with the frame rate and ours with the 0.1 s steps.
6. **Robustness** (``bench/robustness.py``): (1)'s clip accuracy, ours and the baseline's,
   with the test clips jittered, joints lost, the left hand never seen, the body 0.8x and
   1.25x, the tempo 0.7x and 1.4x, and resampled to 30 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dtw_baseline import DtwBaseline  # noqa: E402
from natural import chain, load_kindergator, on_spot, person_streams, trial_take  # noqa: E402
from robustness import robustness  # noqa: E402

from streamrec.evaluation.metrics import action_point_scores, event_scores, match_events  # noqa: E402
from streamrec.evaluation.report import run_recognizer  # noqa: E402
from streamrec.events import Detection  # noqa: E402
from streamrec.formats.datasets import (  # noqa: E402
    MSR_ACTION3D_ACTIONS,
    msr_action3d_info,
    read_msr_action3d,
    read_msrc12_take,
)
from streamrec.model import Model  # noqa: E402
from streamrec.recording import Label, Recording  # noqa: E402
from streamrec.training.trainer import TrainOptions, train  # noqa: E402

DEFAULT_DATA = Path(os.environ.get("STREAMREC_SHARED_DATA", "/work/shared/data"))
TRAIN_SUBJECTS = {1, 3, 5, 7, 9}
REST_S, BLEND_S = 1.0, 0.5
NO_REST_BLEND_S = 0.3
UNTAUGHT = "(untaught)"  # the label of an untaught clip in a joined stream: not a truth
Clip = tuple[int, int, int, Recording]  # action, subject, repetition, clip


def load_msr(data: Path) -> list[Clip]:
    used_list = data / "msr_action3d_subset" / "files_used_in_cvpr12_paper.txt"
    used = set(used_list.read_text().split())
    clips = []
    for folder in ("msr_action3d_subset", "msr_action3d_more"):
        for f in sorted((data / folder / "real_world_coordinates").glob("*_skeleton3D.txt")):
            if f.name.removesuffix("_skeleton3D.txt") in used:
                clips.append((*msr_action3d_info(f), read_msr_action3d(f)))
    return clips


def clip_take(a: int, rec: Recording) -> tuple[Recording, list[Label]]:
    return rec, [Label(MSR_ACTION3D_ACTIONS[a], float(rec.times[0]), float(rec.times[-1]))]


def join_clips(
    clips: Sequence[Clip],
    seed: int,
    name: str,
    rest_s: float = REST_S,
    blend_s: float = BLEND_S,
) -> tuple[Recording, list[Label]]:
    """One stream of ``clips`` in a seeded order, with rests and transitions (docstring)."""
    order = np.random.default_rng(seed).permutation(len(clips))
    fps = clips[0][3].fps
    n_rest, n_blend = round(rest_s * fps), round(blend_s * fps)
    pieces: list[np.ndarray] = []
    labels: list[Label] = []
    t = 0
    for i in order.tolist():
        a, _, _, rec = clips[i]
        pos = rec.positions
        first = np.where(np.isnan(pos[0]), 0.0, pos[0])
        if pieces:
            last = pieces[-1][-1]
            pieces.append(np.repeat(last[None], n_rest, axis=0))
            w = np.linspace(0, 1, n_blend + 2)[1:-1, None, None]
            pieces.append((1 - w) * last[None] + w * first[None])
            t += n_rest + n_blend
        clean = pos.copy()
        clean[np.isnan(clean)] = np.take(
            first.ravel(), np.flatnonzero(np.isnan(clean)) % first.size
        )
        pieces.append(clean)
        labels.append(Label(MSR_ACTION3D_ACTIONS[a], t / fps, (t + len(pos) - 1) / fps))
        t += len(pos)
    positions = np.concatenate(pieces)
    times = np.arange(len(positions)) / fps
    return Recording(positions, times, clips[0][3].markers, fps, "m", name), labels


def body_detections(model: Model, rec: Recording, method: str) -> list[Detection]:
    return [e for e in run_recognizer(model, rec, method=method, symbols=False)
            if isinstance(e, Detection) and e.part == "body"]  # fmt: skip


def clip_accuracy(model: Model, clips: Sequence[Clip], method: str) -> float:
    """The share of ``clips`` whose lowest-score detection has their label (none: wrong)."""
    ok = 0
    for a, _, _, rec in clips:
        dets = body_detections(model, rec, method)
        ok += bool(dets) and min(dets, key=lambda d: d.score).label == MSR_ACTION3D_ACTIONS[a]
    return ok / len(clips)


def baseline_accuracy(base: DtwBaseline, clips: Sequence[Clip]) -> float:
    return sum(base.classify(rec) == MSR_ACTION3D_ACTIONS[a] for a, _, _, rec in clips) / len(clips)


def latency(dets: Sequence[Detection], labels: Sequence[Label]) -> list[float]:
    return [m.detection.decided_at - m.label.end for m in match_events(dets, labels)]


def pct(x: float) -> str:
    return f"{100 * x:5.1f} %"


def quantiles(xs: Sequence[float]) -> str:
    if not xs:
        return "n/a"
    p50, p90 = np.quantile(xs, [0.5, 0.9])
    return f"{p50:.2f} / {p90:.2f} s"


def evaluate_msr(
    clips: Sequence[Clip], methods: Sequence[str], per_action: int | None, out: dict[str, Any]
) -> tuple[Model, DtwBaseline]:
    train_clips = [c for c in clips if c[1] in TRAIN_SUBJECTS]
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    if per_action is not None:
        chosen: dict[int, list[Clip]] = {}
        for c in sorted(train_clips, key=lambda c: (c[1], c[2])):
            if len(chosen.setdefault(c[0], [])) < per_action:
                chosen[c[0]].append(c)
        train_clips = [c for cs in chosen.values() for c in cs]
    takes = [clip_take(a, rec) for a, _, _, rec in train_clips]
    tag = "all" if per_action is None else f"{per_action} per action"
    t0 = time.perf_counter()
    model = train(takes, TrainOptions(methods=tuple(methods)))
    t_train = time.perf_counter() - t0
    base = DtwBaseline().fit(takes)
    res: dict[str, Any] = {"train_clips": len(train_clips), "test_clips": len(test_clips),
                           "train_seconds": t_train}  # fmt: skip
    # clips
    acc: dict[str, float] = {}
    for m in methods:
        acc[m] = clip_accuracy(model, test_clips, m)
    acc["dtw baseline"] = baseline_accuracy(base, test_clips)
    res["clip_accuracy"] = acc
    # streams
    streams = test_streams(test_clips, REST_S, BLEND_S)
    spot = spot_streams(model, base, streams, methods)
    res["streams"] = spot
    if "pose" in methods:
        res["candidates"] = candidate_figures(model, streams)
    out[tag] = res
    print(f"\nMSR Action3D cross-subject, training clips: {tag} ({len(train_clips)}), "
          f"test clips {len(test_clips)}, training {t_train:.0f} s")  # fmt: skip
    print(f"  {'method':14s} {'clip acc':>9s}   {'stream P / R / F1':>20s}   latency p50 / p90")
    for m in [*methods, "dtw baseline"]:
        s = spot[m]
        print(f"  {m:14s} {pct(acc[m]):>9s}   {s['precision']:.2f} / {s['recall']:.2f} / "
              f"{s['f1']:.2f}      {s['latency']}")  # fmt: skip
    if "candidates" in res:
        c = res["candidates"]
        print(f"  pose candidates: {c['candidates']} for {c['motions']} motions, "
              f"{pct(c['cancel_rate']).strip()} cancelled; the candidate came "
              f"{c['lead']} before its matched motion's event and "
              f"{c['before_end']} before the motion's true end (p50 / p90)")  # fmt: skip
    if per_action is None:
        speed(model, base, streams[0][0], methods, out, takes)
    return model, base


def test_streams(
    test_clips: Sequence[Clip], rest_s: float, blend_s: float
) -> list[tuple[Recording, list[Label]]]:
    """One stream per test subject (:func:`join_clips`)."""
    return [
        join_clips(
            [c for c in test_clips if c[1] == s],
            seed=s,
            name=f"msr_s{s:02d}_stream",
            rest_s=rest_s,
            blend_s=blend_s,
        )
        for s in sorted({c[1] for c in test_clips})
    ]


def spot_streams(
    model: Model,
    base: DtwBaseline,
    streams: Sequence[tuple[Recording, list[Label]]],
    methods: Sequence[str],
) -> dict[str, Any]:
    """Event P / R / F1 and latency of each method and the baseline over ``streams``."""
    spot: dict[str, Any] = {}
    for m in [*methods, "dtw baseline"]:
        dets_all: list[Detection] = []
        labs_all: list[Label] = []
        lat: list[float] = []
        offset = 0.0
        for rec, labels in streams:
            dets = base.spot(rec) if m == "dtw baseline" else body_detections(model, rec, m)
            lat += latency(dets, labels)
            shift = offset - float(rec.times[0])
            dets_all += [Detection(d.label, d.part, d.start + shift, d.end + shift, d.score,
                                   d.decided_at + shift) for d in dets]  # fmt: skip
            labs_all += [Label(lab.label, lab.start + shift, lab.end + shift) for lab in labels]
            offset += float(rec.times[-1] - rec.times[0]) + 10.0
        sc = event_scores(dets_all, labs_all)
        spot[m] = {"precision": sc["event_precision"], "recall": sc["event_recall"],
                   "f1": sc["event_f1"], "detections": len(dets_all), "truths": len(labs_all),
                   "latency_p50_p90": [float(x) for x in np.quantile(lat, [0.5, 0.9])]
                   if lat else None, "latency": quantiles(lat)}  # fmt: skip
    return spot


def evaluate_no_rest(
    clips: Sequence[Clip], model: Model, base: DtwBaseline, methods: Sequence[str],
    out: dict[str, Any],
) -> None:  # fmt: skip
    """(2) without the rest: each clip runs into the next over a 0.3 s transition, as
    in continuous performance (whole-activity matching then rarely sees an activity
    end between two motions)."""
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    spot = spot_streams(model, base, test_streams(test_clips, 0.0, NO_REST_BLEND_S), methods)
    out["streams_no_rest"] = spot
    print(f"\nthe same test streams without the rest ({NO_REST_BLEND_S} s transitions only)")
    for m in [*methods, "dtw baseline"]:
        r = spot[m]
        print(f"  {m:14s} P / R / F1 {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f}"
              f"   latency {r['latency']}")  # fmt: skip


def chained_streams(test_clips: Sequence[Clip]) -> list[tuple[Recording, list[Label]]]:
    """Per test subject, their clips in a seeded order, each cut to its moving part and
    joined to the next by a 0.1 s blend (:func:`natural.chain`): nobody ever still."""
    out = []
    for s in sorted({c[1] for c in test_clips}):
        mine = [c for c in test_clips if c[1] == s]
        order = np.random.default_rng(s).permutation(len(mine))
        out.append(chain([(MSR_ACTION3D_ACTIONS[mine[i][0]], mine[i][3]) for i in order],
                         f"msr_s{s:02d}_chain"))  # fmt: skip
    return out


def evaluate_no_pause(
    clips: Sequence[Clip], model: Model, base: DtwBaseline, methods: Sequence[str],
    out: dict[str, Any],
) -> None:  # fmt: skip
    """(2) with no pause at all: every clip cut to its moving part (the first to the last
    frame at which the fastest joint moves at 0.4 m/s or more relative to the hip centre,
    positions averaged over 0.2 s), each straight into the next over a 0.1 s blend."""
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    spot = spot_streams(model, base, chained_streams(test_clips), methods)
    out["streams_no_pause"] = spot
    print("\nthe test clips chained with no pause (each cut to its moving part, 0.1 s blends)")
    for m in [*methods, "dtw baseline"]:
        r = spot[m]
        print(f"  {m:14s} P / R / F1 {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f}"
              f"   latency {r['latency']}")  # fmt: skip


def evaluate_open_chain(clips: Sequence[Clip], out: dict[str, Any]) -> None:
    """Untaught movement with no pause: a model taught half the actions (every other id,
    then the other half); per test subject a stream where each taught clip is followed
    by an untaught one, all cut and chained (:func:`chained_streams`' way). An event on
    an untaught clip is a false one; the mean of both halves."""
    train_clips = [c for c in clips if c[1] in TRAIN_SUBJECTS]
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    actions = sorted({c[0] for c in clips})
    runs = []
    for g in range(2):
        taught = set(actions[g::2])
        takes = [clip_take(a, rec) for a, _, _, rec in train_clips if a in taught]
        model = train(takes, TrainOptions(methods=("pose",)))
        base = DtwBaseline().fit(takes)
        streams = []
        for s in sorted({c[1] for c in test_clips}):
            rng = np.random.default_rng(100 + s)
            tc = [c for c in test_clips if c[1] == s and c[0] in taught]
            uc = [c for c in test_clips if c[1] == s and c[0] not in taught]
            tc = [tc[i] for i in rng.permutation(len(tc))]
            uc = [uc[i] for i in rng.permutation(len(uc))]
            seq: list[tuple[str, Recording]] = []
            for i, c in enumerate(tc):
                seq.append((MSR_ACTION3D_ACTIONS[c[0]], c[3]))
                if i < len(uc):
                    seq.append((UNTAUGHT, uc[i][3]))
            rec, labels = chain(seq, f"msr_s{s:02d}_open_chain")
            streams.append((rec, [lab for lab in labels if lab.label != UNTAUGHT]))
        runs.append(spot_streams(model, base, streams, ["pose"]))
    rows = {m: {k: float(np.mean([r[m][k] for r in runs])) for k in ("precision", "recall", "f1")}
            for m in ("pose", "dtw baseline")}  # fmt: skip
    out["open_set_no_pause"] = rows
    print("\nopen set with no pause: half the actions taught, each taught clip followed by an "
          "untaught one (mean of both halves)")  # fmt: skip
    for m, r in rows.items():
        print(f"  {m:14s} P / R / F1 {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f}")


#: Kinder-Gator motions that are, or are near, an MSR action (a wave, a punch, a kick, a
#: throw, a circle or an X drawn, running in place, bending down, a leg or an arm swept
#: sideways): left out of the untaught movement of :func:`evaluate_other_movement`.
MSR_LIKE = ("wave", "punch", "kick", "throw", "draw a circle", "letter x", "run in place",
            "bow", "touch your toes", "lift your leg", "swipe")  # fmt: skip


def evaluate_other_movement(
    data: Path, clips: Sequence[Clip], model: Model, base: DtwBaseline, out: dict[str, Any]
) -> None:
    """(2) Untaught movement of other people, with no pause: per MSR test subject, their
    clips in a seeded order, each followed by a Kinder-Gator adult's trial (drawn without
    repeats) of a motion MSR has not (:data:`MSR_LIKE` left out), each cut to its moving
    part, resampled to 15 Hz and put on one spot (:func:`natural.on_spot`), chained with
    0.1 s blends. The model of all 20 actions; an event on a Kinder-Gator trial is a
    false one (what people do between taught motions, which no example showed)."""
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    markers, fps = test_clips[0][3].markers, test_clips[0][3].fps
    others = [t for t in load_kindergator(data) if not any(k in t[0] for k in MSR_LIKE)]
    moved = [on_spot(t[3], markers, fps) for t in others]
    streams = []
    for s in sorted({c[1] for c in test_clips}):
        rng = np.random.default_rng(200 + s)
        mine = [c for c in test_clips if c[1] == s]
        mine = [mine[i] for i in rng.permutation(len(mine))]
        seq: list[tuple[str, Recording]] = []
        for c, k in zip(mine, rng.choice(len(moved), size=len(mine), replace=False), strict=True):
            seq.append((MSR_ACTION3D_ACTIONS[c[0]], on_spot(c[3], markers, fps)))
            seq.append((UNTAUGHT, moved[k]))
        rec, labels = chain(seq, f"msr_s{s:02d}_other_movement")
        streams.append((rec, [lab for lab in labels if lab.label != UNTAUGHT]))
    spot = spot_streams(model, base, streams, ["pose"])
    out["other_movement"] = spot
    print(f"\nuntaught movement of other people: each MSR test clip followed by a Kinder-Gator "
          f"trial ({len({t[0] for t in others})} motions MSR lacks), no pause")  # fmt: skip
    for m in ("pose", "dtw baseline"):
        r = spot[m]
        print(f"  {m:14s} P / R / F1 {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f}"
              f"   latency {r['latency']}   ({r['detections']} events for "
              f"{r['truths']})")  # fmt: skip


def evaluate_kindergator(data: Path, out: dict[str, Any]) -> None:
    """Kinder-Gator: 10 adults, 58 free-form motions (51 labels: an intense form such as
    "walk in place as fast as you can" shares its base motion's label), one trial each.
    Trained on five people's trials (each labelled over its moving part), tested on the
    other five, both ways: a trial's prediction is its lowest-score detection (none:
    wrong); streams: each tested person's trials cut to their moving parts and joined in
    the order performed (0.1 s blends)."""
    trials = load_kindergator(data)
    people = sorted({t[1] for t in trials})
    rows: dict[str, Any] = {}
    print("\nKinder-Gator adults, 5 people -> the other 5 (both ways), 51 motions")
    print(f"  {'split':10s} {'clips pose':>11s} {'baseline':>9s}   stream P / R / F1 pose"
          f"   baseline   latency p50 / p90")  # fmt: skip
    for i, half in enumerate((people[:5], people[5:])):
        train_trials = [t for t in trials if t[1] in half]
        test_trials = [t for t in trials if t[1] not in half]
        takes = [trial_take(t) for t in train_trials]
        model = train(takes, TrainOptions(methods=("pose",)))
        base = DtwBaseline().fit(takes)
        ok = ok_base = 0
        for label, _, _, rec in test_trials:
            dets = body_detections(model, rec, "pose")
            ok += bool(dets) and min(dets, key=lambda d: d.score).label == label
            ok_base += base.classify(rec) == label
        spot = spot_streams(model, base, person_streams(test_trials), ["pose"])
        r = {"clips": ok / len(test_trials), "clips_baseline": ok_base / len(test_trials),
             "streams": spot}  # fmt: skip
        rows[f"{'-'.join(map(str, half))}"] = r
        p, b = spot["pose"], spot["dtw baseline"]
        print(f"  {i:<10d} {pct(r['clips']):>11s} {pct(r['clips_baseline']):>9s}   "
              f"{p['precision']:.2f} / {p['recall']:.2f} / {p['f1']:.2f}        {b['f1']:.2f}"
              f"   {p['latency']}")  # fmt: skip
    mean = {k: float(np.mean([r[k] for r in rows.values()])) for k in ("clips", "clips_baseline")}
    for k in ("precision", "recall", "f1"):
        mean[k] = float(np.mean([r["streams"]["pose"][k] for r in rows.values()]))
        mean[f"baseline_{k}"] = float(np.mean([r["streams"]["dtw baseline"][k]
                                                for r in rows.values()]))  # fmt: skip
    rows["mean"] = mean
    print(f"  {'mean':10s} {pct(mean['clips']):>11s} {pct(mean['clips_baseline']):>9s}   "
          f"{mean['precision']:.2f} / {mean['recall']:.2f} / {mean['f1']:.2f}        "
          f"{mean['baseline_f1']:.2f}")  # fmt: skip
    out["kindergator"] = rows


def evaluate_one_subject(clips: Sequence[Clip], out: dict[str, Any]) -> None:
    """(1)-(2) trained on ONE training subject's clips at a time (a capture stage's one
    performer, 2-3 examples of each motion), tested on the same five test subjects."""
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    streams = test_streams(test_clips, REST_S, BLEND_S)
    rows: dict[str, Any] = {}
    print("\nMSR Action3D, trained on one subject at a time, tested on 2 4 6 8 10")
    print(
        f"  {'subject':8s} {'clips':>6s} {'pose':>7s} {'baseline':>9s}   stream F1 pose / baseline"
    )
    for subject in sorted(TRAIN_SUBJECTS):
        takes = [clip_take(a, rec) for a, s, _, rec in clips if s == subject]
        model = train(takes, TrainOptions(methods=("pose",)))
        base = DtwBaseline().fit(takes)
        spot = spot_streams(model, base, streams, ["pose"])
        r = {
            "train_clips": len(takes),
            "pose": clip_accuracy(model, test_clips, "pose"),
            "dtw baseline": baseline_accuracy(base, test_clips),
            "f1": spot["pose"]["f1"],
            "baseline_f1": spot["dtw baseline"]["f1"],
        }
        rows[str(subject)] = r
        print(f"  {subject:<8d} {len(takes):>6d} {pct(r['pose']):>7s} {pct(r['dtw baseline']):>9s}"
              f"   {r['f1']:.2f} / {r['baseline_f1']:.2f}")  # fmt: skip
    mean = {k: float(np.mean([r[k] for r in rows.values()]))
            for k in ("pose", "dtw baseline", "f1", "baseline_f1")}  # fmt: skip
    rows["mean"] = mean
    print(f"  {'mean':8s} {'':>6s} {pct(mean['pose']):>7s} {pct(mean['dtw baseline']):>9s}"
          f"   {mean['f1']:.2f} / {mean['baseline_f1']:.2f}")  # fmt: skip
    out["one_subject"] = rows


def evaluate_open_set(clips: Sequence[Clip], out: dict[str, Any]) -> None:
    """(2) with half the actions taught (every other action id, then the other half): the
    streams hold all 20, so the untaught ones test whether the model stays silent on
    motions it does not know (their events count as false); the mean of both halves."""
    rows = taught_subsets(clips, 2, closed=False)["open"]
    out["open_set"] = rows
    print("\nopen set: half the actions taught, the test streams hold all 20 (mean of both halves)")
    for m, r in rows.items():
        print(f"  {m:14s} P / R / F1 {r['precision']:.2f} / {r['recall']:.2f} / {r['f1']:.2f}")


def evaluate_small_vocabulary(clips: Sequence[Clip], out: dict[str, Any]) -> None:
    """A few gestures, as a game or an installation teaches: 5 actions taught (every 4th
    action id, four such groups), spotting streams of the taught actions alone (closed)
    and the streams of all 20 (open: the performer does other things too)."""
    rows = taught_subsets(clips, 4, closed=True)
    out["small_vocabulary"] = rows
    print("\nsmall vocabulary: 5 actions taught (mean of 4 groups); streams of those 5 (closed) "
          "and of all 20 (open)")  # fmt: skip
    for m in ("pose", "dtw baseline"):
        c, o = rows["closed"][m], rows["open"][m]
        print(f"  {m:14s} closed P / R / F1 {c['precision']:.2f} / {c['recall']:.2f} / "
              f"{c['f1']:.2f}   open {o['precision']:.2f} / {o['recall']:.2f} / "
              f"{o['f1']:.2f}")  # fmt: skip


def taught_subsets(clips: Sequence[Clip], groups: int, closed: bool) -> dict[str, dict[str, Any]]:
    """Models taught every ``groups``-th action (each of the ``groups`` offsets in turn):
    the mean P / R / F1, ours and the baseline's, on the streams of all actions (``open``;
    the untaught ones' events count as false) and, with ``closed``, on streams of the
    taught actions alone (``closed``)."""
    train_clips = [c for c in clips if c[1] in TRAIN_SUBJECTS]
    test_clips = [c for c in clips if c[1] not in TRAIN_SUBJECTS]
    actions = sorted({c[0] for c in clips})
    streams = test_streams(test_clips, REST_S, BLEND_S)
    runs: dict[str, list[dict[str, Any]]] = {"closed": [], "open": []}
    for g in range(groups):
        taught_ids = actions[g::groups]
        taught = {MSR_ACTION3D_ACTIONS[a] for a in taught_ids}
        takes = [clip_take(a, rec) for a, _, _, rec in train_clips if a in taught_ids]
        model = train(takes, TrainOptions(methods=("pose",)))
        base = DtwBaseline().fit(takes)
        kept = [(rec, [lab for lab in labels if lab.label in taught]) for rec, labels in streams]
        runs["open"].append(spot_streams(model, base, kept, ["pose"]))
        if closed:
            mine = test_streams([c for c in test_clips if c[0] in taught_ids], REST_S, BLEND_S)
            runs["closed"].append(spot_streams(model, base, mine, ["pose"]))
    return {
        kind: {
            m: {k: float(np.mean([h[m][k] for h in rs])) for k in ("precision", "recall", "f1")}
            for m in ("pose", "dtw baseline")
        }
        for kind, rs in runs.items()
        if rs
    }


def candidate_figures(
    model: Model, streams: Sequence[tuple[Recording, list[Label]]]
) -> dict[str, Any]:
    """How early candidates come (before the matched motion's event, before its true end)
    and how many are cancelled."""
    from streamrec.events import Cancel, Candidate
    from streamrec.recognizer import Recognizer

    n_cand = n_cancel = n_motion = 0
    lead: list[float] = []
    before_end: list[float] = []
    for rec, labels in streams:
        r = Recognizer(model, candidates=True, symbols=False)
        rec = rec.select(model.markers)
        events = r.update_block(rec.positions, rec.times) + r.flush()
        last: dict[str, Candidate] = {}
        ended_by: dict[int, Candidate] = {}  # motion index -> its candidate
        dets: list[Detection] = []
        for e in events:
            if isinstance(e, Candidate):
                last[e.label] = e
                n_cand += 1
            elif isinstance(e, Cancel):
                last.pop(e.label, None)
                n_cancel += 1
            elif isinstance(e, Detection):
                if e.label in last:
                    ended_by[len(dets)] = last.pop(e.label)
                dets.append(e)
        n_motion += len(dets)
        index = {id(d): i for i, d in enumerate(dets)}
        for m in match_events(dets, labels):
            c = ended_by.get(index[id(m.detection)])
            if c is not None:
                lead.append(m.detection.decided_at - c.decided_at)
                before_end.append(m.label.end - c.decided_at)
    return {"candidates": n_cand, "cancelled": n_cancel, "motions": n_motion,
            "cancel_rate": n_cancel / n_cand if n_cand else 0.0,
            "lead": quantiles(lead), "before_end": quantiles(before_end)}  # fmt: skip


#: Rounds of the speed comparison (:func:`speed`).
SPEED_ROUNDS = 5


def speed(
    model: Model, base: DtwBaseline, rec: Recording, methods: Sequence[str], out: dict[str, Any],
    takes: Sequence[tuple[Recording, Sequence[Label]]] | None = None,
) -> None:  # fmt: skip
    """``recognize`` frames/s of each method beside the baseline's spotter on ``rec`` (the
    best of :data:`SPEED_ROUNDS` rounds, each round running every one once in turn, so a
    slow minute of a shared machine slows them all alike); with ``takes``, also the
    baseline with every training example a template (as many references as the pose
    method has)."""
    every = DtwBaseline(every_example=True).fit(takes) if takes else None
    print(f"\nrecognize speed on {rec.name} ({rec.n_frames} frames, {len(model.pose.references)} "
          f"pose references; baseline {len(base.templates)} templates"
          + (f", or {len(every.templates)}" if every else "") + ")")  # fmt: skip
    runs = [*methods, "dtw baseline", *(["dtw baseline, every example"] if every else [])]
    best = dict.fromkeys(runs, np.inf)
    for _ in range(SPEED_ROUNDS):
        for m in runs:
            t0 = time.perf_counter()
            if m == "dtw baseline":
                base.spot(rec)
            elif every is not None and m == "dtw baseline, every example":
                every.spot(rec)
            else:
                run_recognizer(model, rec, method=m, symbols=False)
            best[m] = min(best[m], time.perf_counter() - t0)
    res = {m: rec.n_frames / t for m, t in best.items()}
    for m, fps in res.items():
        ratio = f"{fps / res['dtw baseline']:.2f}x the baseline"
        if every is not None:
            ratio += f", {fps / res['dtw baseline, every example']:.2f}x every example's"
        print(f"  {m:27s} {fps:10.0f} frames/s  {1e6 / fps:8.1f} us/frame  {ratio}")
    out.setdefault("speed_frames_per_s", {})[rec.name] = res


def speed_synthetic(methods: Sequence[str], out: dict[str, Any]) -> None:
    from streamrec.synth import synthesize_session

    takes = [synthesize_session(s) for s in range(3)]
    model = train(takes, TrainOptions(methods=tuple(methods)))
    base = DtwBaseline().fit(takes)
    rec, labels = synthesize_session(100)
    dets = body_detections(model, rec, "pose")
    sc = event_scores(dets, labels)
    c = candidate_figures(model, [(rec, labels)])
    print(f"\nsynthetic (3 performers -> synth-100): pose F1 {sc['event_f1']:.2f}, latency "
          f"p50 / p90 {quantiles(latency(dets, labels))}; candidates {c['candidates']}, "
          f"{pct(c['cancel_rate']).strip()} cancelled, {c['lead']} before the motion's "
          f"event, {c['before_end']} before its true end")  # fmt: skip
    out["synthetic_candidates"] = c
    speed(model, base, rec, methods, out, takes)


def evaluate_msrc12(data: Path, methods: Sequence[str], out: dict[str, Any]) -> None:
    files = sorted((data / "msrc12_subset").glob("*.csv"))
    train_takes: list[tuple[Recording, list[Label]]] = []
    tests: list[tuple[Recording, list[tuple[float, str]]]] = []
    for f in files:
        rec, tags = read_msrc12_take(f)
        tags = sorted(tags)
        mid = len(tags) // 2
        cut_t = 0.5 * (tags[mid - 1][0] + tags[mid][0])
        cut = int(np.searchsorted(rec.times, cut_t))
        first, second = tags[:mid], tags[mid:]
        w = 0.5 * float(np.median(np.diff([t for t, _ in first])))
        labels = [Label(g, max(0.0, t - w), min(cut_t, t + w)) for t, g in first]
        train_takes.append((rec.frames(0, cut), labels))
        tests.append((rec.frames(cut, rec.n_frames), second))
    model = train(train_takes, TrainOptions(methods=tuple(methods)))
    base = DtwBaseline().fit(train_takes)
    n_points = sum(len(p) for _, p in tests)
    print(f"\nMSRC-12 p22: trained on the first half of {len(files)} files, "
          f"spotting the second halves ({n_points} action points)")  # fmt: skip
    res = {}
    for m in [*methods, "dtw baseline"]:
        hits = n_det = n_pts = 0
        for rec, points in tests:
            dets = base.spot(rec) if m == "dtw baseline" else body_detections(model, rec, m)
            sc = action_point_scores(dets, points)
            hits += sc["n_hits"] if "n_hits" in sc else round(sc["recall"] * len(points))
            n_det += len(dets)
            n_pts += len(points)
        p = hits / n_det if n_det else 1.0
        r = hits / n_pts
        f1 = 2 * p * r / (p + r) if p + r else 0.0
        res[m] = {"precision": p, "recall": r, "f1": f1, "detections": n_det, "points": n_pts}
        print(f"  {m:14s} P {p:.2f}  R {r:.2f}  F1 {f1:.2f}  ({n_det} detections)")
    out["msrc12"] = res


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--methods", default="pose,body,parts")
    ap.add_argument("--quick", action="store_true", help="skip the learning curve")
    args = ap.parse_args(argv)
    if not (args.data / "msr_action3d_subset").is_dir():
        print(f"no shared data at {args.data} (set STREAMREC_SHARED_DATA); nothing to do")
        return 0
    methods = [m for m in args.methods.split(",") if m]
    out: dict[str, Any] = {"msr_action3d": {}}
    clips = load_msr(args.data)
    model, base = evaluate_msr(clips, methods, None, out["msr_action3d"])
    evaluate_no_rest(clips, model, base, methods, out["msr_action3d"])
    evaluate_no_pause(clips, model, base, methods, out["msr_action3d"])
    evaluate_open_set(clips, out["msr_action3d"])
    evaluate_open_chain(clips, out["msr_action3d"])
    evaluate_small_vocabulary(clips, out["msr_action3d"])
    test = [(a, rec) for a, s, _, rec in clips if s not in TRAIN_SUBJECTS]
    robustness(model, base, test, out["msr_action3d"])
    evaluate_msrc12(args.data, methods, out)
    if (args.data / "kindergator_adults").is_dir():
        evaluate_other_movement(args.data, clips, model, base, out["msr_action3d"])
        evaluate_kindergator(args.data, out)
    speed_synthetic(methods, out)
    if not args.quick:
        for n in (1, 3, 5):
            evaluate_msr(clips, ["pose"], n, out["msr_action3d"])
        evaluate_one_subject(clips, out["msr_action3d"])
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
