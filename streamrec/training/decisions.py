"""Training of the pose method's decisions, chosen by recognizing the training takes
themselves with the other takes' references: the segment decoder's filler and segment
costs and span offsets (:func:`fit_filler`), and the spotter's cost of leaving movement
unexplained (:func:`fit_unexplained`).

**The decoder's costs.** A moving step no reference explains costs ``filler`` (times the
median threshold), a segment ``segment_cost``. Where every movement of the training
takes is a labelled motion (a dataset's clips), the filler should cost much (a motion is
explained whole, never left to the filler); where performers move between motions (into
a start pose, walking to their spot) it should cost little, or that movement is reported
as some motion. The unlabelled moving time of the training takes is what tells: each
take is decoded with the other takes' references for every pair of :data:`FILLERS` x
:data:`SEGMENT_COSTS` (and the given one), each pair's span offsets (the median start
and end differences of its matched segments against the labels) applied, and the pair
of the best event F1 is kept, the one nearest the given among equals.

**The spotter's unexplained cost** (``decoder=spotter``):

A step of movement that no match covers costs ``unexplained`` (``unexplained_factor``
times the median threshold) when the spotter weighs matches against each other: a
whole-activity match against the shorter matches inside it, a composite motion against
the motion it starts with. How much that should cost depends on the data: where every
movement of the training takes is a labelled motion (a dataset's clips, one motion each),
an activity is best explained whole; where performers move between motions (into a
start pose, a shift of weight), a poor match over such movement is worse than none.

:func:`fit_unexplained` spots each training take with the references of the *other*
takes (and the take's own ones only for motions no other take has), for each factor of
:data:`FACTORS` and the one given, and keeps the factor of the best event F1 (same
label, IoU >= 0.5, one-to-one, as :mod:`streamrec.evaluation` scores), the one nearest
the given factor among equals. With one take there is nothing to hold out: the given
factor stays.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from streamrec.evaluation.conventions import prf
from streamrec.evaluation.matching import event_scores, match_events
from streamrec.events import Cancel, Candidate, Detection
from streamrec.model_options import PoseMethodOptions
from streamrec.recording import Label
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.decoder import SegmentDecoder, shifted_span
from streamrec.spotting.body.method import pose_spotter
from streamrec.spotting.body.spotter import BodyReference, BodySpotter

#: The factors tried besides the given ``unexplained_factor`` (default 2.5).
FACTORS = (0.7, 1.0, 1.5)
#: The decoder's filler and segment costs tried besides the given ones (x the median
#: threshold).
FILLERS = (1.5, 2.0, 3.0, 4.0)
SEGMENT_COSTS = (3.0, 5.0, 8.0)
#: A label is a run of repetitions where at least this share of its spans decode as
#: pieces of it back to back (:func:`_run_labels`).
RUN_SHARE = 0.25
#: At most this many steps of training takes are spotted per factor (about 10 s in all
#: on the machine of the README's figures): 100 minutes of takes at 0.1 s steps.
MAX_STEPS = 60_000


def _which_takes(spotted: tuple[int, int]) -> str:
    """``"each training take"``, or how many of them a fit decoded (:data:`MAX_STEPS`)."""
    done, total = spotted
    return "each training take" if done == total else f"{done} of the {total} training takes"


class UnexplainedFit(NamedTuple):
    """What :func:`fit_unexplained` found: the chosen factor and the event F1 of each."""

    factor: float
    f1: dict[float, float]
    #: how many takes were spotted, of how many (:data:`MAX_STEPS`)
    spotted: tuple[int, int] = (0, 0)

    def summary(self) -> str:
        scores = ", ".join(f"{f:g}: {v:.3f}" for f, v in sorted(self.f1.items()))
        which = _which_takes(self.spotted)
        return (
            f"pose: movement left unexplained costs {self.factor:g} x the median threshold, "
            f"chosen by spotting {which} with the other takes' references "
            f"(event F1 by factor {scores})"
        )


def fit_unexplained(
    references: Sequence[BodyReference],
    take_of: Sequence[int],
    poses: Sequence[np.ndarray],
    moving: Sequence[np.ndarray],
    origins: Sequence[float],
    labels: Sequence[Sequence[Label]],
    options: PoseMethodOptions,
    given: float,
    progress: Callable[[str, int, int], None] | None = None,
    max_steps: int = MAX_STEPS,
) -> UnexplainedFit:
    """The factor of :data:`FACTORS` and ``given`` whose spotting of the training takes
    scores best (module docstring). ``poses`` and ``moving`` are per take its steps on
    the references' axes and whether the body moves at each; ``options`` the pose
    section being trained (its ``unexplained`` is replaced per factor). Takes beyond
    ``max_steps`` steps in all are left out, spread evenly (:func:`spotted_takes`)."""
    factors = sorted({*FACTORS, float(given)})
    if len(poses) < 2 or not references:
        return UnexplainedFit(float(given), {})
    median = float(np.median([r.threshold for r in references]))
    counts = {f: np.zeros(3, dtype=np.int64) for f in factors}  # matched, detected, labelled
    takes = spotted_takes([len(p) for p in poses], max_steps)
    for i, n in enumerate(takes):
        if progress:
            progress("fit unexplained", i, len(takes))
        if len(poses[n]) == 0 or not labels[n]:
            continue
        mine = _held_out(references, take_of, n)
        cdp = PoseCdp([references[r].states for r in mine])
        subset = [references[r] for r in mine]
        for f in factors:
            o = dataclasses.replace(options, unexplained=f * median)
            spotter = pose_spotter(subset, o, cdp=copy.copy(cdp))
            dets = _spot(spotter, poses[n], moving[n], origins[n], o.step_s)
            sc = event_scores(dets, labels[n], 0.5)
            counts[f] += (sc["n_matched"], sc["n_detections"], sc["n_labels"])
    if progress:
        progress("fit unexplained", len(takes), len(takes))
    f1 = {f: prf(*c.tolist())[2] for f, c in counts.items()}
    return UnexplainedFit(choose_factor(f1, given), f1, (len(takes), len(poses)))


class FillerFit(NamedTuple):
    """What :func:`fit_filler` found: the chosen costs, the span offsets (seconds) that go
    with them, and the event F1 of each pair of costs tried."""

    filler: float
    segment_cost: float
    offsets: tuple[float, float]
    f1: dict[tuple[float, float], float]
    spotted: tuple[int, int] = (0, 0)
    #: labels whose pieces back to back are one event: those whose training takes were
    #: decoded better so (a run of repetitions labelled as one motion)
    runs: tuple[str, ...] = ()

    def summary(self) -> str:
        which = _which_takes(self.spotted)
        best = self.f1.get((self.filler, self.segment_cost))
        return (
            f"pose: the decoder's filler costs {self.filler:g} and a segment "
            f"{self.segment_cost:g} x the median threshold, spans shifted "
            f"{self.offsets[0]:+.2f} / {self.offsets[1]:+.2f} s, chosen by decoding {which} "
            f"with the other takes' references (event F1 "
            + (f"{best:.3f}" if best is not None else "-")
            + f" of {len(self.f1)} pairs tried)"
            + (f"; one event per run of {', '.join(self.runs)}" if self.runs else "")
        )


def fit_filler(
    references: Sequence[BodyReference],
    take_of: Sequence[int],
    poses: Sequence[np.ndarray],
    moving: Sequence[np.ndarray],
    origins: Sequence[float],
    labels: Sequence[Sequence[Label]],
    options: PoseMethodOptions,
    progress: Callable[[str, int, int], None] | None = None,
    max_steps: int = MAX_STEPS,
) -> FillerFit:
    """The decoder's filler and segment costs (and their span offsets) that decode the
    training takes best (module docstring); the arguments as :func:`fit_unexplained`'s.
    A motion no other take has is decoded with the take's own references (with one take,
    all of them: its labelled spans are then found, and what it tells is how much of its
    unlabelled movement the references would take). Every other take is also decoded as
    an untaught motion, with the references of the other motions alone (where any are
    left): every event there counts as a false one, so that a model of isolated clips
    learns to leave what it was not taught to the filler. With no take labelled, the
    given costs stay (with no offsets)."""
    from streamrec.spotting.body.method import segment_decoder

    given = (float(options.filler), float(options.segment_cost))
    pairs = sorted({*((f, c) for f in FILLERS for c in SEGMENT_COSTS), given})
    if not references:
        return FillerFit(*given, (0.0, 0.0), {})
    found: dict[tuple[float, float], list[tuple[list[Detection], Sequence[Label]]]] = {
        p: [] for p in pairs
    }
    untaught: dict[tuple[float, float], float] = dict.fromkeys(pairs, 0.0)
    weight = float(options.untaught_weight)
    takes = spotted_takes([len(p) for p in poses], max_steps)
    plain = dataclasses.replace(options, segment_start_offset_s=0.0, segment_end_offset_s=0.0)

    def decode(n: int, subset: list[BodyReference]) -> dict[tuple[float, float], list[Detection]]:
        cdp = PoseCdp([r.states for r in subset])
        out = {}
        for f, c in pairs:
            o = dataclasses.replace(plain, filler=f, segment_cost=c)
            decoder = segment_decoder(subset, o, cdp=cdp)
            out[(f, c)] = _spot(decoder, poses[n], moving[n], origins[n], o.step_s)
        return out

    for i, n in enumerate(takes):
        if progress:
            progress("fit filler", i, len(takes))
        if len(poses[n]) == 0 or not labels[n]:
            continue
        for pair, dets in decode(
            n, [references[r] for r in _held_out(references, take_of, n)]
        ).items():
            found[pair].append((dets, labels[n]))
        if i % 2 and weight > 0:  # every other take also as untaught: its labels' references out
            own = {lab.label for lab in labels[n]}
            others = [r for r, t in zip(references, take_of, strict=True)
                      if t != n and r.label not in own]  # fmt: skip
            if others:
                for pair, dets in decode(n, others).items():
                    untaught[pair] += weight * len(dets)  # (every event there is a false one)
    if progress:
        progress("fit filler", len(takes), len(takes))
    f1: dict[tuple[float, float], float] = {}
    offsets: dict[tuple[float, float], tuple[float, float]] = {}
    for pair, runs in found.items():
        offsets[pair] = _span_offsets(runs)
        counts = np.array([0.0, untaught[pair], 0.0])
        for dets, labs in runs:
            sc = event_scores(_shifted(dets, offsets[pair]), labs, 0.5)
            counts += (sc["n_matched"], sc["n_detections"], sc["n_labels"])
        matched, detected, labelled = counts.tolist()
        f1[pair] = 2 * matched / (detected + labelled) if detected + labelled else 1.0
    if not any(runs for runs in found.values()):
        return FillerFit(*given, (0.0, 0.0), {})
    best = max(f1.values())
    chosen = min((p for p, v in f1.items() if v == best), key=lambda p: _apart(p, given))
    gap = options.tolerance_s + options.step_s + 1e-9
    joined = _run_labels([(_shifted(d, offsets[chosen]), labs) for d, labs in found[chosen]], gap)
    return FillerFit(chosen[0], chosen[1], offsets[chosen], f1, (len(takes), len(poses)), joined)


def _run_labels(
    runs: Sequence[tuple[list[Detection], Sequence[Label]]], gap: float
) -> tuple[str, ...]:
    """The labels of runs of repetitions: those whose labelled spans the decoder cut into
    pieces of their label back to back (within ``gap`` seconds) again and again (at least
    :data:`RUN_SHARE` of their spans, and two), and whose detections score better joined
    so (per label: matched, detections and labels of it). A chance split of one or two
    spans does not make a run of a motion that a performer may well do twice in a row."""
    labels = sorted({lab.label for _, labs in runs for lab in labs})
    out = []
    for name in labels:
        plain = np.zeros(3, dtype=np.int64)
        joined = np.zeros(3, dtype=np.int64)
        cut = spans = 0
        for dets, labs in runs:
            mine = [d for d in dets if d.label == name]
            truth = [lab for lab in labs if lab.label == name]
            spans += len(truth)
            for lab in truth:  # a span holding two pieces or more of its label
                inside = [d for d in mine if lab.start <= 0.5 * (d.start + d.end) <= lab.end]
                cut += len(inside) >= 2
            for counts, ds in ((plain, mine), (joined, join_runs(mine, gap))):
                sc = event_scores(ds, truth, 0.5)
                counts += (sc["n_matched"], sc["n_detections"], sc["n_labels"])
        often = cut >= max(2, RUN_SHARE * spans)
        if often and prf(*joined.tolist())[2] > prf(*plain.tolist())[2]:
            out.append(name)
    return tuple(out)


def join_runs(dets: Sequence[Detection], gap: float) -> list[Detection]:
    """Detections (of one label, in order) joined where one begins within ``gap`` seconds
    of the previous one's end."""
    out: list[Detection] = []
    for d in dets:
        if out and d.start - out[-1].end <= gap:
            last = out[-1]
            out[-1] = dataclasses.replace(last, end=d.end, decided_at=d.decided_at)
        else:
            out.append(d)
    return out


def _apart(p: tuple[float, float], q: tuple[float, float]) -> float:
    """How far two pairs of costs are apart, by ratio."""
    return sum(abs(math.log(max(a, 1e-9) / max(b, 1e-9))) for a, b in zip(p, q, strict=True))


def _span_offsets(runs: Sequence[tuple[list[Detection], Sequence[Label]]]) -> tuple[float, float]:
    """The median start and end differences (label minus detection) of the detections
    matched to labels of their motion (IoU >= 0.3)."""
    starts, ends = [], []
    for dets, labs in runs:
        for m in match_events(dets, labs, 0.3):
            starts.append(m.label.start - m.detection.start)
            ends.append(m.label.end - m.detection.end)
    if not starts:
        return (0.0, 0.0)
    return (float(np.median(starts)), float(np.median(ends)))


def _shifted(dets: Sequence[Detection], offsets: tuple[float, float]) -> list[Detection]:
    out = []
    for d in dets:
        start, end = shifted_span(d.start, d.end, offsets)
        out.append(dataclasses.replace(d, start=start, end=end))
    return out


def spotted_takes(steps: Sequence[int], max_steps: int) -> list[int]:
    """The takes the fit spots: all of them where their ``steps`` add up to at most
    ``max_steps``; else as many as fit, spread evenly over the list (every k-th, at least
    two)."""
    n = len(steps)
    if sum(steps) <= max_steps:
        return list(range(n))
    for k in range(2, n + 1):
        chosen = list(range(0, n, k))
        if sum(steps[i] for i in chosen) <= max_steps or len(chosen) <= 2:
            return chosen
    return [0]


def choose_factor(f1: dict[float, float], given: float) -> float:
    """The factor of the best F1; among equals, the one nearest ``given`` (by ratio)."""
    if not f1:
        return float(given)
    best = max(f1.values())
    return min((f for f, v in f1.items() if v == best), key=lambda f: abs(math.log(f / given)))


def _held_out(references: Sequence[BodyReference], take_of: Sequence[int], n: int) -> list[int]:
    """The references take ``n`` is spotted with: every other take's, and its own only
    for the motions no other take has."""
    elsewhere = {r.label for r, t in zip(references, take_of, strict=True) if t != n}
    return [
        k
        for k, (r, t) in enumerate(zip(references, take_of, strict=True))
        if t != n or r.label not in elsewhere
    ]


def _spot(
    spotter: BodySpotter | SegmentDecoder,
    poses: np.ndarray,
    moving: np.ndarray,
    origin: float,
    step_s: float,
) -> list[Detection]:
    """The motion events of one take's steps, fed one by one as a live stream feeds them."""
    spotter.reset(origin)
    out: list[Detection | Candidate | Cancel] = []
    x = np.ascontiguousarray(poses, dtype=np.float64)
    for k, flag in enumerate(moving.tolist()):
        out.extend(spotter.update(x[k], origin + k * step_s, checked=False, moving=bool(flag)))
    out.extend(spotter.flush(origin + (len(x) - 1) * step_s))
    return [e for e in out if isinstance(e, Detection)]
