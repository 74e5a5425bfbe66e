"""Training of the pose spotter's decisions: the cost of leaving movement unexplained,
chosen by spotting the training takes themselves.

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
from streamrec.evaluation.matching import event_scores
from streamrec.events import Cancel, Candidate, Detection
from streamrec.model_options import PoseMethodOptions
from streamrec.recording import Label
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.method import pose_spotter
from streamrec.spotting.body.spotter import BodyReference, BodySpotter

#: The factors tried besides the given ``unexplained_factor`` (default 2.5).
FACTORS = (0.7, 1.0, 1.5)
#: At most this many steps of training takes are spotted per factor (about 10 s in all
#: on the machine of the README's figures): 100 minutes of takes at 0.1 s steps.
MAX_STEPS = 60_000


class UnexplainedFit(NamedTuple):
    """What :func:`fit_unexplained` found: the chosen factor and the event F1 of each."""

    factor: float
    f1: dict[float, float]
    #: how many takes were spotted, of how many (:data:`MAX_STEPS`)
    spotted: tuple[int, int] = (0, 0)

    def summary(self) -> str:
        scores = ", ".join(f"{f:g}: {v:.3f}" for f, v in sorted(self.f1.items()))
        done, total = self.spotted
        which = "each training take" if done == total else f"{done} of the {total} training takes"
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
    spotter: BodySpotter, poses: np.ndarray, moving: np.ndarray, origin: float, step_s: float
) -> list[Detection]:
    """The motion events of one take's steps, fed one by one as a live stream feeds them."""
    spotter.reset(origin)
    out: list[Detection | Candidate | Cancel] = []
    x = np.ascontiguousarray(poses, dtype=np.float64)
    for k, flag in enumerate(moving.tolist()):
        out.extend(spotter.update(x[k], origin + k * step_s, checked=False, moving=bool(flag)))
    out.extend(spotter.flush(origin + (len(x) - 1) * step_s))
    return [e for e in out if isinstance(e, Detection)]
