"""One contract, checked over every stage (as river's estimator checks are).

A stage takes items with ``update`` (or a block of them at once), ends the stream with
``flush`` and starts afresh with ``reset``. For each stage below, on a real stream of its
own input (made by the stages before it from a synthetic session):

- streaming equals one call (where the stage takes blocks);
- reset equals new;
- copies (deepcopy, pickle) continue identically, and so does the original;
- bad input raises a ``StreamrecError`` naming the fault and leaves the state as it was;
- a second flush returns nothing.

A :class:`Case` says how to drive one stage: its name, how to make it, its input items,
one item's update, the optional one-call block, flush, and bad items with the words their
error must hold.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from streamrec.events import Detection, Symbol
from streamrec.kernels.pose import fastest_speed, project_into
from streamrec.model import Model
from streamrec.model_options import pose_options
from streamrec.recognizer import Recognizer, recognize
from streamrec.spotting.body.method import pose_spotter, segment_decoder
from streamrec.spotting.parts.fusion import Fusion
from streamrec.spotting.parts.spotter import Reference, Spotter
from streamrec.stages.body_frame import BodyFrame
from streamrec.stages.body_states import BodyStates
from streamrec.stages.pose import PoseStates, projection_scale
from streamrec.stages.segmenter import Segmenter
from streamrec.stages.snapping import BoundarySnapper, SpanGuard
from streamrec.stages.symbolizer import Symbolizer
from streamrec.synth import synthesize_session
from streamrec.testing import (
    StageCase,
    check_bad_input,
    check_copies_continue,
    check_reset_equals_new,
    check_second_flush,
    check_stage,
    check_streaming_equals_one_call,
)
from streamrec.training.trainer import TrainOptions, train

EXERCISES = ["jumping_jack", "squat", "left_punch"]


Case = StageCase


def _started(states: BodyStates, origin: float) -> BodyStates:
    """``states`` with its stream begun at ``origin`` (the first frame's time)."""
    states.start(origin)  # (a no-op once begun)
    return states


# --- the stream every case is made from ------------------------------------------------
@pytest.fixture(scope="module")
def model() -> Model:
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 2)) for s in range(2)]
    return train(takes, TrainOptions(methods=("pose", "body", "parts")))


@pytest.fixture(scope="module")
def cases(model: Model) -> dict[str, Case]:
    rec, _ = synthesize_session(60, exercises=EXERCISES, reps=(2, 2))
    whole = rec.select(model.markers)
    rec = whole.frames(0, 1800)
    pos, t = rec.positions, rec.times
    m = model
    n = len(t)
    h = n // 2
    frames = [(pos[i : i + 1], t[i : i + 1]) for i in range(n)]
    out: dict[str, Case] = {}

    out["BodyFrame"] = Case(
        "BodyFrame",
        lambda: BodyFrame(m.canonical, m.parts, m.fps, m.body_frame),
        frames,
        lambda s, p, tt: list(s.update_block(p, tt)),
        lambda s: list(s.flush()),
        [
            ((np.zeros((1, 5, 3)), t[h : h + 1]), "expected"),
            ((pos[h : h + 2], t[h : h + 1]), "times has shape"),
        ],
        block=lambda s: list(s.update_block(pos, t)),
    )

    feats = BodyFrame(m.canonical, m.parts, m.fps, m.body_frame).update_block(pos, t)
    feat_items = [(feats[i : i + 1], t[i : i + 1]) for i in range(n)]
    inf = feats[h : h + 1].copy()
    inf[0, 0, 0] = np.inf
    out["Segmenter"] = Case(
        "Segmenter",
        lambda: Segmenter(m.parts, m.fps, m.segmenter),
        feat_items,
        lambda s, p, tt: s.update_block(p, tt),
        lambda s: s.flush(),
        [
            ((feats[h - 10 : h - 9], t[h - 10 : h - 9]), "increase"),
            ((inf, t[h : h + 1]), "infinity"),
            ((feats[h : h + 1, :2], t[h : h + 1]), "expected"),
        ],
        block=lambda s: s.update_block(feats, t),
    )

    seg = Segmenter(m.parts, m.fps, m.segmenter)
    segments = seg.update_block(feats, t) + seg.flush()
    assert len(segments) > 20
    out["Symbolizer"] = Case(
        "Symbolizer",
        lambda: Symbolizer(m.codebooks, m.symbolizer.still_m),
        [(s,) for s in segments],
        lambda s, x: s.update(x),
        lambda s: s.flush(),
        [((dataclasses.replace(segments[0], part="tail"),), "no codebook")],
    )

    symbols = [Symbolizer(m.codebooks, m.symbolizer.still_m).symbol(s) for s in segments]
    lag = m.segmenter.min_latency_frames(m.fps)
    by_frame: dict[int, list[Symbol]] = {}
    for sym in symbols:
        by_frame.setdefault(min(sym.decided_frame, n - 1), []).append(sym)
    rest = {p: m.body.rest for p in m.parts}
    out["BodyStates"] = Case(
        "BodyStates",
        lambda: BodyStates(m.parts, rest, m.body.options.step_s),
        [
            (tuple(by_frame.get(f, ())), float(t[f - lag]) if f >= lag else -np.inf)
            for f in range(n)
        ],
        lambda s, syms, known: _started(s, float(t[0])).update(syms, known),
        lambda s: _started(s, float(t[0])).flush(float(t[-1])),
        [
            ((("a symbol",), float(t[h])), "take Symbol events"),
            (((), float("nan")), "rest_known must be a time"),
        ],
        block=lambda s: _started(s, float(t[0])).update(symbols, float(t[n - 1 - lag])),
    )

    pose_bf = BodyFrame(m.canonical, m.pose.parts, m.fps, m.body_frame)
    body_pos = pose_bf.update_block(pos, t)
    grid = pose_options(m.pose.options)
    out["PoseStates"] = Case(
        "PoseStates",
        lambda: PoseStates(len(m.pose.parts), grid),
        [(body_pos[i : i + 1], t[i : i + 1]) for i in range(n)],
        lambda s, p, tt: s.update_block(p, tt),
        lambda s: s.flush(),
        [
            ((body_pos[h - 10 : h - 9], t[h - 10 : h - 9]), "decrease"),
            ((body_pos[h : h + 1, :3], t[h : h + 1]), "shape"),
        ],
        block=lambda s: s.update_block(body_pos, t),
        key=lambda st: (st.index, st.pose),  # (st.frame: the frame of the block fed)
    )

    states = PoseStates(len(m.pose.parts), grid)
    steps = states.update_block(body_pos, t) + states.flush()
    assert m.pose.projection is not None
    mean, basis = m.pose.projection
    scale = projection_scale(basis)
    still = m.pose.options.still_speed
    spot_items = []
    for k, st in enumerate(steps):
        x = np.empty(basis.shape[1])
        project_into(st.pose, mean, basis, scale, x)
        speed = fastest_speed(st.pose, len(m.pose.parts), grid.velocity_weight, 0.0)
        spot_items.append((x, 0.1 * k, bool(speed >= still)))
    dims = basis.shape[1]
    out["BodySpotter"] = Case(
        "BodySpotter",
        lambda: pose_spotter(m.pose.references, m.pose.options, candidates=True),
        spot_items,
        lambda s, x, d, mv: s.update(x, d, moving=mv),
        lambda s: s.flush(0.1 * len(spot_items)),
        [
            ((np.zeros(dims + 1), 0.1 * h, True), "shape"),
            ((np.full(dims, np.nan), 0.1 * h, True), "NaN"),
        ],
    )

    out["SegmentDecoder"] = Case(
        "SegmentDecoder",
        lambda: segment_decoder(m.pose.references, m.pose.options, candidates=True),
        spot_items,
        lambda s, x, d, mv: s.update(x, d, moving=mv),
        lambda s: s.flush(0.1 * len(spot_items)),
        [
            ((np.zeros(dims + 1), 0.1 * h, True), "shape"),
            ((np.full(dims, np.nan), 0.1 * h, True), "NaN"),
        ],
    )

    part, label = m.per_part.references[0].part, m.per_part.references[0].label
    refs = [Reference(r.label, r.symbols, r.threshold) for r in m.per_part.references
            if r.part == part and r.label == label]  # fmt: skip
    timeout = max(1, round(0.6 * m.fps))
    out["Spotter"] = Case(
        "Spotter",
        lambda: Spotter(part, refs, mode="spotting", horizon=2, timeout_frames=timeout, fps=m.fps),
        [(s,) for s in symbols if s.part == part],
        lambda s, x: s.update(x),
        lambda s: s.flush(),
        [(("a symbol",), "expected a Symbol")],
    )

    votes = [e for e in recognize(m, pos, t, method="parts", parts_events=True)
             if isinstance(e, Detection) and e.part != "body"]  # fmt: skip
    assert len(votes) > 5
    opts = m.per_part.fusion.fusion_kwargs()
    out["Fusion"] = Case(
        "Fusion",
        lambda: Fusion(list(m.parts), **opts),
        [(d,) for d in votes],
        lambda s, d: s.update(d) + s.tick(d.decided_at),
        lambda s: s.flush(),
        [
            ((dataclasses.replace(votes[0], part="tail"),), "fusion takes the parts"),
            ((dataclasses.replace(votes[0], score=np.nan),), "not finite"),
        ],
    )

    body_events = recognize(m, whole.positions, whole.times, method="body")
    snap_items = [(e,) for e in body_events if isinstance(e, Symbol | Detection)]
    assert any(isinstance(e, Detection) for (e,) in snap_items)
    window = m.body.options.snap_s
    out["BoundarySnapper"] = Case(
        "BoundarySnapper",
        lambda: BoundarySnapper(window, 20.0),
        snap_items,
        lambda s, e: s.update(e),
        lambda s: s.flush(),
        [(("a detection",), "takes symbols and detections")],
    )
    # each body motion, and two later copies of it that overlap it (trimmed or merged)
    guard_items = sorted(
        ((dataclasses.replace(d, start=d.start + f * (d.end - d.start),
                              end=d.end + f * (d.end - d.start),
                              decided_at=d.decided_at + f * (d.end - d.start)),)
         for d in body_events if isinstance(d, Detection) for f in (0.0, 0.3, 0.6)),
        key=lambda item: item[0].decided_at,
    )  # fmt: skip
    out["SpanGuard"] = Case(
        "SpanGuard",
        lambda: SpanGuard(float(whole.times[0])),
        guard_items,
        lambda s, d: s.update(d),
        lambda s: s.flush(),
        [((symbols[0],), "takes detections")],
    )

    turned = pos[h] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0, 0, 1]])
    bad_frames = [
        ((turned, float(t[h - 10])), "does not increase"),
        ((np.full_like(pos[h], np.inf), float(t[h])), "infinite"),
        ((pos[h, :5], float(t[h])), "expected"),
    ]
    for method in ("pose", "body", "parts"):
        out[f"Recognizer[{method}]"] = Case(
            f"Recognizer[{method}]",
            lambda method=method: Recognizer(m, method=method, candidates=method != "parts"),
            [(pos[i], float(t[i])) for i in range(n)],
            lambda s, p, tt: s.update(p, tt),
            lambda s: s.flush(),
            bad_frames,
            block=lambda s: s.update_block(pos, t),
        )
    return out


NAMES = [
    "BodyFrame", "Segmenter", "Symbolizer", "BodyStates", "PoseStates", "BodySpotter",
    "SegmentDecoder", "BoundarySnapper", "SpanGuard", "Spotter", "Fusion",
    "Recognizer[pose]", "Recognizer[body]", "Recognizer[parts]",
]  # fmt: skip


@pytest.fixture(params=NAMES)
def case(request: pytest.FixtureRequest, cases: dict[str, Case]) -> Case:
    return cases[request.param]


def test_a_stream_has_outputs(case: Case) -> None:
    assert len(case.items) > 10
    assert len(case.whole()) > 0  # (so that the checks below compare something)


#: The stages that take a block of items in one call (the others take one at a time).
BLOCK_NAMES = ["BodyFrame", "Segmenter", "BodyStates", "PoseStates",
               "Recognizer[pose]", "Recognizer[body]", "Recognizer[parts]"]  # fmt: skip


def test_the_block_stages_are_those_listed(cases: dict[str, Case]) -> None:
    assert sorted(n for n, c in cases.items() if c.block is not None) == sorted(BLOCK_NAMES)


@pytest.mark.parametrize("name", BLOCK_NAMES)
def test_streaming_equals_one_call(name: str, cases: dict[str, Case]) -> None:
    check_streaming_equals_one_call(cases[name])


def test_reset_equals_new(case: Case) -> None:
    check_reset_equals_new(case)


def test_copies_continue_identically(case: Case) -> None:
    check_copies_continue(case)


def test_bad_input_names_the_fault_and_changes_nothing(case: Case) -> None:
    check_bad_input(case)


def test_a_second_flush_returns_nothing(case: Case) -> None:
    check_second_flush(case)


def test_every_symbol_and_detection_type_is_seen(cases: dict[str, Case]) -> None:
    """The recognizer cases emit symbols and detections (the checks compare both)."""
    c = cases["Recognizer[pose]"]
    s = c.make()
    events = c.run(s, c.items) + list(c.flush(s))
    assert any(isinstance(e, Symbol) for e in events)
    assert any(isinstance(e, Detection) for e in events)


def test_the_checks_fail_a_stage_that_breaks_the_contract(cases: dict[str, Case]) -> None:
    """check_stage names the check a faulty stage fails: one whose reset forgets to clear
    its state, one whose second flush repeats its outputs."""
    good = cases["PoseStates"]
    check_stage(good)

    class NoReset:
        def __init__(self) -> None:
            self.inner = good.make()

        def reset(self) -> None:  # (keeps the state)
            pass

    bad = dataclasses.replace(
        good, name="NoReset", make=NoReset, block=None,
        update=lambda s, *item: good.update(s.inner, *item), flush=lambda s: good.flush(s.inner),
    )  # fmt: skip
    with pytest.raises(AssertionError, match="NoReset: reset equals new"):
        check_stage(bad)
    twice = dataclasses.replace(good, name="Twice", flush=lambda s: ["again"])
    with pytest.raises(AssertionError, match="Twice: a second flush"):
        check_second_flush(twice)
