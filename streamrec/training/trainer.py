"""Labelled recordings -> model: primitive motions, reference patterns, thresholds.

ALGORITHM.md sections 3-5. Every labelled span of a training recording is a reference:
per body part, the symbols of the segments whose midpoint lies in the span. Each
reference's rejection threshold is calibrated on the training data itself: between the
scores it gets on the *other* performances of its own motion and the scores it gets on
everything else (other motions and unlabelled time).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from streamrec.errors import ConfigError
from streamrec.events import Segment, Symbol
from streamrec.model import METHODS, BodyModel, Model, PartsModel, PoseModel, ReferencePattern
from streamrec.model_options import (
    POSE_CALIBRATION,
    BodyMethodOptions,
    FusionOptions,
    PoseMethodOptions,
    SpotterOptions,
    ThresholdOptions,
    check_pose_options,
    pose_options,
    rate_grid,
    section,
    settable,
)
from streamrec.recording import Label, Recording
from streamrec.skeleton import SkeletonMap, detect_skeleton, load_skeleton
from streamrec.spotting.body.cdp import BodyCdp
from streamrec.spotting.body.spotter import BodyReference
from streamrec.stages.body_frame import BodyFrame, BodyFrameOptions
from streamrec.stages.segmenter import Segmenter, SegmenterOptions
from streamrec.stages.symbolizer import Codebook, SymbolizerOptions, is_still
from streamrec.training.body import body_references, recording_states, symbol_distances
from streamrec.training.decisions import fit_filler, fit_unexplained
from streamrec.training.parts import (
    calibrated_patterns,
    calibration_scores,
    parts_in_use,
    symbols_inside,
)
from streamrec.training.pose import pose_references, tempo_variants

#: Body parts used when none are given, in order of preference (the paper's wrists,
#: elbows, knees and feet; then the Kinect v1 joint names).
DEFAULT_PARTS = (
    ("l_wrist", "r_wrist", "l_elbow", "r_elbow", "l_knee", "r_knee", "l_ankle", "r_ankle"),
    (
        "WristLeft",
        "WristRight",
        "ElbowLeft",
        "ElbowRight",
        "KneeLeft",
        "KneeRight",
        "AnkleLeft",
        "AnkleRight",
    ),
)


@dataclass(frozen=True)
class TrainOptions:
    """How a model is trained. ``parts=None`` picks :data:`DEFAULT_PARTS` when the markers
    have them, else every marker; ``body_frame=None`` detects a known skeleton."""

    parts: tuple[str, ...] | None = None
    #: The marker set (:mod:`streamrec.skeleton`): ``"auto"`` detects a preset from the
    #: markers (not when ``parts`` or ``body_frame`` name markers themselves), ``"none"``
    #: takes the markers as they are, else a preset name or a TOML file.
    skeleton: str = "auto"
    body_frame: BodyFrameOptions | None = None
    segmenter: SegmenterOptions = field(default_factory=SegmenterOptions)
    symbolizer: SymbolizerOptions = field(default_factory=SymbolizerOptions)
    #: The paper's per-part spotters, the fusion of their votes, and the calibration of
    #: their thresholds.
    spotter: SpotterOptions = field(default_factory=SpotterOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    threshold: ThresholdOptions = field(default_factory=ThresholdOptions)
    #: The method the recognizer uses by default (``pose``, ``body`` or the paper's
    #: per-part ``parts``); always among those trained.
    method: str = "pose"
    #: The whole-body spotter (:mod:`streamrec.training.body`) and the pose method
    #: (:mod:`streamrec.training.pose`): the options one sets (what these sections hold
    #: of what training learns is replaced by what it learns).
    body: BodyMethodOptions = field(default_factory=BodyMethodOptions)
    pose: PoseMethodOptions = field(default_factory=PoseMethodOptions)
    #: The methods whose references are built (``pose``, ``body``, ``parts``): ``None``,
    #: the default method alone (``method``); the default is always among them.
    #: A model recognizes with a method it was trained for (``Recognizer(method=...)``).
    methods: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for name, cls in (("spotter", SpotterOptions), ("fusion", FusionOptions),
                          ("threshold", ThresholdOptions), ("body", BodyMethodOptions),
                          ("pose", PoseMethodOptions)):  # fmt: skip
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise ConfigError(
                    f"TrainOptions.{name} must be a {cls.__name__} (as "
                    f"{cls.__name__}(key=value)), got {type(value).__name__}"
                )


def choose_skeleton(markers: Sequence[str], opts: TrainOptions) -> SkeletonMap | None:
    """The marker set's map to canonical points (see :attr:`TrainOptions.skeleton`)."""
    if opts.skeleton == "none":
        return None
    if opts.skeleton == "auto":
        if opts.parts is not None or opts.body_frame is not None:
            return None  # the caller named markers themselves
        found, _ = detect_skeleton(tuple(markers))
        return None if found is None else found.bind(tuple(markers))
    return load_skeleton(opts.skeleton).bind(tuple(markers))


def to_points(rec: Recording, skeleton: SkeletonMap | None) -> Recording:
    """``rec`` as frames of the skeleton's canonical points."""
    if skeleton is None or skeleton.identity:
        return rec
    pos = skeleton.apply(rec.positions)
    return Recording(pos, rec.times, skeleton.outputs, rec.fps, "m", rec.name)


def choose_parts(markers: Sequence[str], parts: Sequence[str] | None) -> tuple[str, ...]:
    if parts:
        missing = [p for p in parts if p not in markers]
        if missing:
            raise ConfigError(f"body parts {missing} are not among the markers {list(markers)}")
        return tuple(parts)
    for preset in DEFAULT_PARTS:
        if set(preset) <= set(markers):
            return preset
    return tuple(markers)


def part_segments(
    recording: Recording,
    parts: Sequence[str],
    body_frame: BodyFrameOptions,
    segmenter: SegmenterOptions,
    fps: float,
) -> list[Segment]:
    """Segments of ``parts`` in body coordinates, in the order they are confirmed."""
    bf = BodyFrame(recording.markers, parts, fps, body_frame)
    feats = bf.update_block(recording.positions, recording.times)
    seg = Segmenter(parts, fps, segmenter)
    return seg.update_block(feats, recording.times) + seg.flush()


def symbols_by_part(symbols: Sequence[Symbol], parts: Sequence[str]) -> dict[str, list[Symbol]]:
    out: dict[str, list[Symbol]] = {p: [] for p in parts}
    for s in symbols:
        out[s.part].append(s)
    return out


def train(
    takes: Sequence[tuple[Recording, Sequence[Label]]],
    options: TrainOptions | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Model:
    """Train a model on labelled recordings (``(recording, labels)`` pairs)."""
    opts = options if options is not None else TrainOptions()
    if not takes:
        raise ConfigError("training needs at least one labelled recording")
    methods = trained_methods(opts)
    first = takes[0][0]
    fps = first.fps
    skeleton = choose_skeleton(first.markers, opts)
    inputs = first.markers if skeleton is None else skeleton.inputs
    recs = []
    for rec, labels in takes:
        if rec.missing(inputs):
            raise ConfigError(
                f"recording {rec.name!r} lacks markers {rec.why_missing(inputs)} of {first.name!r}"
            )
        if not labels:
            raise ConfigError(f"recording {rec.name!r} has no labels to train on")
        rec = rec.select(inputs) if rec.markers != inputs else rec
        recs.append((to_points(rec, skeleton), list(labels)))
    markers = recs[0][0].markers
    parts = choose_parts(markers, opts.parts)
    body_frame = opts.body_frame
    if body_frame is None:
        body_frame = BodyFrameOptions.detect(markers)
        if skeleton is not None:  # the points' vertical is the marker set's
            body_frame = replace(body_frame, up=skeleton.up_axis)

    # 1. segments, 2. primitive motions (clusters learned in time order)
    books = {p: Codebook(p, opts.symbolizer) for p in parts}
    streams: list[dict[str, list[Symbol]]] = []
    body_streams: list[list[Symbol]] = []
    for n, (rec, _) in enumerate(recs):
        if progress:
            progress("segment+cluster", n, len(recs))
        segs = part_segments(rec, parts, body_frame, opts.segmenter, fps)
        segs.sort(key=lambda s: (s.start, s.part))
        syms = []
        for s in segs:
            symbol = books[s.part].learn(s.positions)
            syms.append(
                Symbol(
                    s.part,
                    symbol,
                    s.start_frame,
                    s.end_frame,
                    s.start,
                    s.end,
                    0.0,
                    is_still(s, opts.symbolizer.still_m),
                    s.decided_frame,
                    s.end_kind,
                )
            )
        body_streams.append(syms)
        if opts.spotter.skip_still:
            syms = [s for s in syms if not s.rest]
        streams.append(symbols_by_part(syms, parts))
    if progress:
        progress("segment+cluster", len(recs), len(recs))

    # 3-6. each method's part of the model (TRAINERS); the others' at their defaults
    shared = _Shared.of(recs, markers, parts, fps, body_frame, books, streams, body_streams,
                        opts, progress)  # fmt: skip
    done = {m: TRAINERS[m](shared) for m in METHODS if m in methods}  # (parts, body, pose)
    dropped = {m: done[m].dropped if m in done else 0 for m in METHODS}
    per_part = done["parts"].part if "parts" in done else _untrained_parts(shared)
    assert isinstance(per_part, PartsModel)
    training = {
        "recordings": [rec.name for rec, _ in recs],
        "n_labels": sum(len(labels) for _, labels in recs),
        "references_dropped": dropped["parts"],
        "body_references_dropped": dropped["body"],
        "pose_references_dropped": dropped["pose"],
        "table1": {
            p: {
                "segments": sum(len(s[p]) for s in streams),
                "clusters": books[p].n_clusters,
                "references": sum(1 for r in per_part.references if r.part == p),
            }
            for p in parts
        },
    }
    training["methods"] = list(methods)
    for m in METHODS:
        if m in done:
            training.update(done[m].training)
    if skeleton is not None:
        training["skeleton"] = skeleton.name
    kinds = sorted({lab.label for _, labels in recs for lab in labels})
    training["label_ids"] = {label: i for i, label in enumerate(kinds)}
    body = done["body"].part if "body" in done else BodyModel()
    pose = done["pose"].part if "pose" in done else PoseModel()
    assert isinstance(body, BodyModel) and isinstance(pose, PoseModel)
    return Model(
        markers=tuple(inputs),
        parts=parts,
        fps=fps,
        body_frame=body_frame,
        segmenter=opts.segmenter,
        symbolizer=opts.symbolizer,
        codebooks=books,
        # (a method not trained keeps its options as given)
        pose=replace(pose, options=section(PoseMethodOptions, shared.pose, "pose")),
        body=replace(body, options=section(BodyMethodOptions, shared.body, "body")),
        per_part=per_part,
        default_method=opts.method,
        training=training,
        skeleton=None if skeleton is None else skeleton.to_dict(),
    )


@dataclass
class _Shared:
    """What every method's trainer reads: the takes on the points, the parts, the body
    frame, the codebooks and each take's symbols (by part; and all, in time order); and
    the pose and body sections, which the trainers complete with what they learn."""

    recs: list[tuple[Recording, list[Label]]]
    markers: tuple[str, ...]
    parts: tuple[str, ...]
    fps: float
    body_frame: BodyFrameOptions
    books: dict[str, Codebook]
    streams: list[dict[str, list[Symbol]]]
    body_streams: list[list[Symbol]]
    opts: TrainOptions
    progress: Callable[[str, int, int], None] | None
    body: dict[str, Any] = field(default_factory=dict)
    pose: dict[str, Any] = field(default_factory=dict)
    grid: str = ""  # the pose grid's summary (training["pose_grid"], where pose is trained)

    @classmethod
    def of(cls, *args: Any) -> _Shared:
        """The trainers' inputs, with every method's section as the options give it (a
        model keeps all three)."""
        c = cls(*args)
        pose, c.grid = rate_grid(settable(c.opts.pose), c.fps)
        check_pose_options(pose)
        pose["parts"] = list(choose_parts(c.markers, pose["parts"]) if pose["parts"]
                             else c.markers)  # fmt: skip
        # no root marker (an unknown marker set): positions relative to the parts' mean
        pose["center"] = c.body_frame.root is None
        c.pose, c.body = pose, settable(c.opts.body)
        return c


@dataclass
class Trained:
    """A method's part of the model as its trainer made it, how many labelled spans it
    dropped, and the ``training`` entries it reports."""

    part: PoseModel | BodyModel | PartsModel
    dropped: int = 0
    training: dict[str, Any] = field(default_factory=dict)


def _untrained_parts(c: _Shared) -> PartsModel:
    return PartsModel(spotter=c.opts.spotter, fusion=c.opts.fusion)


def _train_parts(c: _Shared) -> Trained:
    """3, 4. the paper's reference patterns: every labelled span, per part where it moved."""
    refs, dropped, need, active = _part_references(c.recs, c.parts, c.streams, c.opts, c.progress)
    fusion = replace(c.opts.fusion, min_parts_by_label=need, active_parts=active)
    return Trained(PartsModel(refs, c.opts.spotter, fusion), dropped)


def _train_body(c: _Shared) -> Trained:
    """5. the whole-body spotter: references as body states, calibrated the same way."""
    tables, refs, dropped = _body_references(
        c.recs, c.parts, c.books, c.body_streams, c.body, c.opts, c.progress
    )
    return Trained(BodyModel(references=refs, tables=tables), dropped)


def _train_pose(c: _Shared) -> Trained:
    """6. the pose method: references of body-frame poses, calibrated the same way, then
    its decision costs fitted to the takes."""
    pose, recs = c.pose, c.recs
    training: dict[str, Any] = {"pose_grid": c.grid}
    learned = pose_references(
        recs,
        pose["parts"],
        c.body_frame,
        c.fps,
        pose_options(pose),
        {**c.body, **{k: pose[k] for k in POSE_CALIBRATION}},
        c.progress,
    )
    tempo, steps = float(pose["tempo_variant"]), int(pose["tempo_steps"])
    pose_refs = tempo_variants(learned.references, tempo, int(pose["variants_up_to"]), steps)
    if len(pose_refs) > len(learned.references):
        made = len(pose_refs) - len(learned.references)
        speeds = " and ".join(f"{tempo**k:g}x" for k in range(1, steps + 1))
        training["pose_tempo_variants"] = (
            f"pose: {made} tempo variants ({speeds} as fast and as slow) of the examples of "
            f"the motions with {int(pose['variants_up_to'])} or fewer (--pose tempo_variant=1 "
            f"makes none)"
        )
    out = Trained(PoseModel(references=pose_refs, projection=learned.projection),
                  learned.dropped, training)  # fmt: skip
    pose["start_offset_s"], pose["end_offset_s"] = learned.offsets
    if learned.metric is not None and (summary := learned.metric.summary()):
        training["pose_metric"] = summary
    if not pose_refs:
        return out
    # a step left unexplained costs about what a passable match costs
    median = float(np.median([r.threshold for r in pose_refs]))
    # (what both fits decode: the takes' steps, origins and labels, with the examples'
    # references, not their tempo variants: another take's variants would make a held-out
    # take look nearer than a new person is)
    fit_refs = learned.references
    decoded = (
        learned.take_of, learned.poses, learned.moving,
        [float(rec.times[0]) for rec, _ in recs], [labels for _, labels in recs],
    )  # fmt: skip
    factor = float(pose["unexplained_factor"])
    if pose["decoder"] == "spotter" and pose["fit_unexplained"] and len(recs) > 1:
        fit = fit_unexplained(
            fit_refs,
            *decoded,
            section(PoseMethodOptions, {**pose, "unexplained": factor * median}, "pose"),
            factor,
            c.progress,
        )
        factor = fit.factor
        training["pose_unexplained"] = fit.summary()
        training["pose_unexplained_f1"] = {f"{f:g}": v for f, v in sorted(fit.f1.items())}
    pose["unexplained"] = factor * median
    if pose["decoder"] == "segments" and pose["fit_filler"]:
        filled = fit_filler(fit_refs, *decoded, section(PoseMethodOptions, pose, "pose"),
                            c.progress)  # fmt: skip
        pose["filler"], pose["segment_cost"] = filled.filler, filled.segment_cost
        pose["segment_start_offset_s"], pose["segment_end_offset_s"] = filled.offsets
        pose["runs"] = list(filled.runs)
        training["pose_filler"] = filled.summary()
        training["pose_filler_f1"] = {
            f"{f:g},{cost:g}": v for (f, cost), v in sorted(filled.f1.items())
        }
    return out


#: method -> its trainer, which makes the method's part of the model (:class:`Trained`),
#: keyed as :data:`~streamrec.model.METHOD_PARTS`; run in that order
TRAINERS: dict[str, Callable[[_Shared], Trained]] = {
    "parts": _train_parts,
    "body": _train_body,
    "pose": _train_pose,
}


def trained_methods(opts: TrainOptions) -> tuple[str, ...]:
    """The methods ``opts`` trains, the default (``method``) first."""
    default = opts.method
    chosen = (default,) if opts.methods is None else (default, *opts.methods)
    bad = sorted({m for m in chosen if m not in METHODS}, key=str)
    if bad:
        raise ConfigError(f"training methods must be among {METHODS}, got {bad}")
    return tuple(dict.fromkeys(chosen))


def _part_references(
    recs: Sequence[tuple[Recording, list[Label]]],
    parts: Sequence[str],
    streams: Sequence[dict[str, list[Symbol]]],
    opts: TrainOptions,
    progress: Callable[[str, int, int], None] | None,
) -> tuple[list[ReferencePattern], int, dict[str, int], dict[str, list[str]]]:
    """The paper's per-part references, their thresholds (from the scores each gets on
    the training streams) and the parts each motion needs (steps 3 and 4)."""
    raw: list[tuple[str, str, tuple[int, ...], int, Label]] = []
    for n, (_, labels) in enumerate(recs):
        for lab in labels:
            for p in parts:
                idx = symbols_inside(streams[n][p], lab)
                if idx and not all(streams[n][p][i].rest for i in idx):
                    symbols = tuple(streams[n][p][i].symbol for i in idx)
                    raw.append((lab.label, p, symbols, n, lab))
    if not raw:
        raise ConfigError("no labelled span holds any movement of the chosen body parts")
    scored = []
    for p in parts:
        mine = [r for r in raw if r[1] == p]
        if not mine:
            continue
        if progress:
            progress(f"calibrate {p}", 0, 1)
        own, idle, others = calibration_scores(
            mine, [s[p] for s in streams], [lab for _, lab in recs]
        )
        for k, ref in enumerate(mine):
            scored.append((ref, own[k], idle[k], others[k]))
    references, dropped = calibrated_patterns(scored, opts.threshold, [rec.name for rec, _ in recs])
    references, need, active = parts_in_use(references, recs, parts, opts.fusion)
    return references, dropped, need, active


def _body_references(
    recs: Sequence[tuple[Recording, list[Label]]],
    parts: Sequence[str],
    books: dict[str, Codebook],
    body_streams: Sequence[list[Symbol]],
    body: dict[str, Any],
    opts: TrainOptions,
    progress: Callable[[str, int, int], None] | None,
) -> tuple[np.ndarray, list[BodyReference], int]:
    """The body method's symbol distance tables and references (step 5); its span
    offsets go into ``body``."""
    tables, rest = symbol_distances(books, parts, opts.symbolizer.dtw, float(body["scale"]))
    states = [
        recording_states(syms, parts, rest, float(body["step_s"]), rec.times)
        for syms, (rec, _) in zip(body_streams, recs, strict=True)
    ]
    body_refs, body_dropped, (start_offset, end_offset), _ = body_references(
        states,
        [float(rec.times[0]) for rec, _ in recs],
        [labels for _, labels in recs],
        [rec.name for rec, _ in recs],
        lambda seqs: BodyCdp(seqs, tables, np.full(tables.shape[0], rest, np.int64)),
        body,
        progress,
    )
    body["start_offset_s"], body["end_offset_s"] = start_offset, end_offset
    return tables, body_refs, body_dropped
