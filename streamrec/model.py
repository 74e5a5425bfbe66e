"""The trained model: codebooks, reference patterns, thresholds and every parameter.

Saved as one ``.npz`` of plain arrays plus a JSON document (``meta``); never pickle.
A corrupt, foreign or newer file gives a :class:`ModelError` that says which.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from streamrec.errors import ConfigError, ModelError
from streamrec.model_options import (
    V2_MISSING,
    V3_MISSING,
    BodyMethodOptions,
    FusionOptions,
    PoseMethodOptions,
    SpotterOptions,
    section,
)
from streamrec.skeleton import SkeletonMap
from streamrec.spotting.body.spotter import BodyReference
from streamrec.stages.body_frame import BodyFrameOptions
from streamrec.stages.distance import DtwOptions
from streamrec.stages.segmenter import SegmenterOptions
from streamrec.stages.symbolizer import Codebook, SymbolizerOptions

FORMAT = "streamrec-model"
VERSION = 3
#: Versions :meth:`Model.load` reads: 2 had untyped sections, and the recognizer filled
#: the keys a section lacked with :data:`~streamrec.model_options.V2_MISSING`; a version-3
#: file written before a key existed gets :data:`~streamrec.model_options.V3_MISSING`.
READS = (2, 3)

#: Recognition methods: CDP over body-frame poses, the whole-body spotter over symbol
#: states, or the paper's per-part spotting + votes.
METHODS = ("pose", "body", "parts")

T = TypeVar("T")


@dataclass(frozen=True)
class ReferencePattern:
    """One labelled training motion as seen by one body part."""

    label: str
    part: str
    symbols: tuple[int, ...]
    threshold: float
    source: str = ""  # recording and time it came from


@dataclass
class Model:
    """Everything :class:`~streamrec.recognizer.Recognizer` needs, and how it was made."""

    markers: tuple[str, ...]
    parts: tuple[str, ...]
    fps: float
    body_frame: BodyFrameOptions
    segmenter: SegmenterOptions
    symbolizer: SymbolizerOptions
    codebooks: dict[str, Codebook]
    references: list[ReferencePattern]
    spotter: SpotterOptions = field(default_factory=SpotterOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    training: dict[str, Any] = field(default_factory=dict)
    #: the whole-body spotter: options (``method`` is the default recognition method),
    #: references and symbol distance tables ``(P, K + 1, K + 1)``, rest symbol ``K``
    body: BodyMethodOptions = field(default_factory=BodyMethodOptions)
    body_references: list[BodyReference] = field(default_factory=list)
    body_tables: np.ndarray | None = None
    #: the pose method: options (:data:`streamrec.model_options.POSE_DEFAULTS`, with ``parts``
    #: and the learned offsets) and references of pose vectors ``(N, 6 * len(parts))``
    pose: PoseMethodOptions = field(default_factory=PoseMethodOptions)
    pose_references: list[BodyReference] = field(default_factory=list)
    #: the axes pose references are on: ``mean (D,)``, ``basis (D, d)``
    pose_projection: tuple[np.ndarray, np.ndarray] | None = None
    #: the marker set (:class:`~streamrec.skeleton.SkeletonMap` as a dict): frames of
    #: ``markers`` become frames of its canonical points first; None: markers as they are
    skeleton: dict[str, Any] | None = None
    #: what the recognizers of this model build once and share while they run (the pose
    #: references' CDP template: :func:`~streamrec.spotting.body.method.pose_cdp`); not
    #: saved, not compared
    runtime: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def skeleton_map(self) -> SkeletonMap | None:
        return None if self.skeleton is None else SkeletonMap.from_dict(self.skeleton)

    @property
    def canonical(self) -> tuple[str, ...]:
        """The points the recognizer works on: the skeleton's, else the markers."""
        sk = self.skeleton_map()
        return self.markers if sk is None else sk.outputs

    @property
    def labels(self) -> list[str]:
        return sorted(
            {r.label for r in self.references}
            | {r.label for r in self.body_references}
            | {r.label for r in self.pose_references}
        )

    @property
    def label_ids(self) -> dict[str, int]:
        """A stable integer per label (``streamrec labels MODEL``): the one training gave,
        else the label's place in :attr:`labels`."""
        given = self.training.get("label_ids")
        if isinstance(given, dict) and given:
            return {str(k): int(v) for k, v in given.items()}
        return {label: i for i, label in enumerate(self.labels)}

    @property
    def method(self) -> str:
        """The default recognition method (``body["method"]``), where the model has its
        references; else ``"body"`` or ``"parts"``."""
        wanted = self.body.method
        if wanted == "pose" and self.pose_references:
            return "pose"
        return "body" if wanted != "parts" and self.body_references else "parts"

    def references_text(self) -> str:
        """The references of each method the model has, the default first (``"160 pose
        references (default), 1015 per-part"``)."""
        have: dict[str, Sequence[object]] = {
            "pose": self.pose_references, "body": self.body_references, "parts": self.references,
        }  # fmt: skip
        names = {"pose": "pose", "body": "body", "parts": "per-part"}
        order = [self.method, *(m for m in have if m != self.method)]
        found = [f"{len(have[m])} {names[m]}" for m in order if have[m]]
        if not found:
            return "no references"
        return f"{found[0]} references (the default method)" + "".join(f", {x}" for x in found[1:])

    @property
    def pose_parts(self) -> tuple[str, ...]:
        return tuple(self.pose.parts or ())

    @property
    def body_rest(self) -> int:
        """The rest symbol of the body distance tables."""
        return -1 if self.body_tables is None else self.body_tables.shape[1] - 1

    def save(self, path: str | Path) -> None:
        path = Path(path)
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "markers": list(self.markers),
            "parts": list(self.parts),
            "fps": self.fps,
            "body_frame": self.body_frame.to_dict(),
            "segmenter": asdict(self.segmenter),
            "symbolizer": {
                "theta": self.symbolizer.theta,
                "max_members": self.symbolizer.max_members,
                "still_m": self.symbolizer.still_m,
                "points": self.symbolizer.points,
                "dtw": asdict(self.symbolizer.dtw),
            },
            "references": [{**asdict(r), "symbols": list(r.symbols)} for r in self.references],
            "spotter": self.spotter.to_dict(),
            "fusion": self.fusion.to_dict(),
            "training": self.training,
            "body": self.body.to_dict(),
            "body_references": [
                {"label": r.label, "threshold": r.threshold, "source": r.source}
                for r in self.body_references
            ],
            "pose": self.pose.to_dict(),
            "skeleton": self.skeleton,
            "pose_references": [
                {
                    "label": r.label,
                    "threshold": r.threshold,
                    "source": r.source,
                    "moving": r.moving,
                    "whole": r.whole,
                    "pause": r.pause,
                }
                for r in self.pose_references
            ],
        }
        arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
        if self.body_references and self.body_tables is not None:
            seqs = [np.asarray(r.states, np.int64) for r in self.body_references]
            arrays["body_states"] = np.concatenate(seqs)
            arrays["body_offsets"] = np.cumsum([0] + [len(q) for q in seqs]).astype(np.int64)
            arrays["body_tables"] = self.body_tables
        if self.pose_references:
            poses = [np.asarray(r.states, np.float64) for r in self.pose_references]
            arrays["pose_states"] = np.concatenate(poses)
            arrays["pose_offsets"] = np.cumsum([0] + [len(q) for q in poses]).astype(np.int64)
            if self.pose_projection is None:
                raise ModelError("pose references need their projection")
            arrays["pose_mean"], arrays["pose_basis"] = self.pose_projection
        for i, part in enumerate(self.parts):
            for key, value in self.codebooks[part].to_arrays().items():
                arrays[f"codebook{i}_{key}"] = value
        with path.open("wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> Model:
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: no such model file")
        with path.open("rb") as fh:
            magic = fh.read(4)
        if magic != b"PK\x03\x04":
            raise ModelError(
                f"{path}: not a streamrec model (not an .npz file: it starts with {magic!r}; "
                "make one with `streamrec train`)"
            )
        try:
            with np.load(path, allow_pickle=False) as z:
                files = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise ModelError(
                f"{path}: not a streamrec model (corrupt or not an npz file: {exc})"
            ) from exc
        if "meta" not in files:
            raise ModelError(f"{path}: not a streamrec model (no 'meta' entry)")
        try:
            meta = json.loads(str(files["meta"]))
        except json.JSONDecodeError as exc:
            raise ModelError(f"{path}: model metadata is not valid JSON: {exc}") from exc
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ModelError(f"{path}: not a streamrec model (format {meta.get('format')!r})")
        version = meta.get("version")
        if version not in READS:
            raise ModelError(
                f"{path}: model format version {version} is not supported "
                f"(this streamrec reads versions {', '.join(map(str, READS))})"
            )
        try:
            sym = meta["symbolizer"]
            symbolizer = SymbolizerOptions(
                theta=sym["theta"],
                max_members=sym["max_members"],
                still_m=sym.get("still_m", 0.0),
                points=sym.get("points", 0),
                dtw=DtwOptions(**sym["dtw"]),
            )
            parts = tuple(meta["parts"])
            codebooks = {}
            for i, part in enumerate(parts):
                arrays = {
                    k: files[f"codebook{i}_{k}"] for k in ("data", "offsets", "cluster", "sizes")
                }
                codebooks[part] = Codebook.from_arrays(part, arrays, symbolizer)
            refs = [
                ReferencePattern(
                    r["label"],
                    r["part"],
                    tuple(int(s) for s in r["symbols"]),
                    float(r["threshold"]),
                    r.get("source", ""),
                )
                for r in meta["references"]
            ]
            body_refs = []
            tables = files.get("body_tables")
            if meta.get("body_references"):
                states, offsets = files["body_states"], files["body_offsets"]
                if len(offsets) != len(meta["body_references"]) + 1 or tables is None:
                    raise ModelError("body reference arrays do not match the metadata")
                _check_offsets("body", offsets, len(states))
                for i, r in enumerate(meta["body_references"]):
                    seq = np.ascontiguousarray(states[offsets[i] : offsets[i + 1]], np.int64)
                    if seq.ndim != 2 or seq.shape[0] == 0 or seq.shape[1] != len(parts):
                        raise ModelError(f"body reference {i} has states of shape {seq.shape}")
                    if seq.min() < 0 or seq.max() >= tables.shape[1]:
                        raise ModelError(f"body reference {i} holds symbols outside the tables")
                    body_refs.append(
                        BodyReference(r["label"], seq, float(r["threshold"]), r.get("source", ""))
                    )
                rest = tables.shape[1] - 1  # every codebook symbol must have a table row
                for part, book in codebooks.items():
                    if book.n_clusters > rest:
                        raise ModelError(
                            f"codebook {part!r} has {book.n_clusters} symbols but the body "
                            f"tables only {rest}"
                        )
            missing = V2_MISSING if version == 2 else V3_MISSING

            def read(cls: type[T], key: str) -> T:
                return section(cls, meta.get(key, {}), key, **missing.get(key, {}))

            pose = read(PoseMethodOptions, "pose")
            pose_refs = []
            projection = None
            if meta.get("pose_references"):
                poses, offsets = files["pose_states"], files["pose_offsets"]
                if len(offsets) != len(meta["pose_references"]) + 1:
                    raise ModelError("pose reference arrays do not match the metadata")
                _check_offsets("pose", offsets, len(poses))
                mean = np.asarray(files["pose_mean"], np.float64)
                basis = np.asarray(files["pose_basis"], np.float64)
                full = 6 * len(pose.parts or ())
                if mean.shape != (full,) or basis.ndim != 2 or basis.shape[0] != full:
                    raise ModelError(
                        f"pose projection has shapes {mean.shape}, {basis.shape} for {full} values"
                    )
                projection = (mean, basis)
                dims = basis.shape[1]
                for i, r in enumerate(meta["pose_references"]):
                    seq = np.ascontiguousarray(poses[offsets[i] : offsets[i + 1]], np.float64)
                    if seq.ndim != 2 or seq.shape[0] == 0 or seq.shape[1] != dims:
                        raise ModelError(
                            f"pose reference {i} has shape {seq.shape}, want (N, {dims})"
                        )
                    if not np.all(np.isfinite(seq)):
                        raise ModelError(f"pose reference {i} holds NaN or infinite values")
                    share = float(r.get("moving", 1.0))
                    if not 0.0 <= share <= 1.0:
                        raise ModelError(f"pose reference {i} has a moving share of {share}")
                    pause = r.get("pause", -1)  # (models before it: not known)
                    if not isinstance(pause, int) or pause < -1:
                        raise ModelError(f"pose reference {i} has a pause of {pause!r} steps")
                    pose_refs.append(
                        BodyReference(
                            r["label"],
                            seq,
                            float(r["threshold"]),
                            r.get("source", ""),
                            share,
                            bool(r.get("whole", False)),
                            pause,
                        )
                    )
            model = cls(
                markers=tuple(meta["markers"]),
                parts=parts,
                fps=float(meta["fps"]),
                body_frame=BodyFrameOptions.from_dict(meta["body_frame"]),
                segmenter=SegmenterOptions(**meta["segmenter"]),
                symbolizer=symbolizer,
                codebooks=codebooks,
                references=refs,
                spotter=read(SpotterOptions, "spotter"),
                fusion=read(FusionOptions, "fusion"),
                training=dict(meta.get("training", {})),
                body=read(BodyMethodOptions, "body"),
                body_references=body_refs,
                body_tables=None if tables is None else np.asarray(tables, np.float64),
                pose=pose,
                pose_references=pose_refs,
                pose_projection=projection,
                skeleton=meta.get("skeleton"),
            )
            check_model(model)
        except (ModelError, ConfigError) as exc:
            raise ModelError(f"{path}: model file is inconsistent: {exc}") from None
        except (KeyError, IndexError) as exc:
            raise ModelError(f"{path}: model file is incomplete: no {exc}") from exc
        except (TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise ModelError(f"{path}: model file is inconsistent: {exc}") from exc
        return model


def _check_offsets(kind: str, offsets: np.ndarray, n: int) -> None:
    if (
        offsets.ndim != 1
        or offsets.dtype.kind not in "iu"
        or offsets[0] != 0
        or offsets[-1] != n
        or np.any(np.diff(offsets) < 1)
    ):
        raise ModelError(f"{kind} reference offsets do not index its {n} states")


def check_model(m: Model) -> None:
    """Every cross-reference of a model holds, else :class:`ModelError` naming the first
    that does not (what :meth:`Model.load` checks after reading the arrays)."""

    def fail(why: str) -> None:
        raise ModelError(why)

    if not m.markers or not all(isinstance(x, str) and x for x in m.markers):
        fail(f"markers must be non-empty names, got {list(m.markers)!r}")
    if len(set(m.markers)) != len(m.markers):
        fail("markers are not distinct")
    if not (np.isfinite(m.fps) and m.fps > 0):
        fail(f"frame rate {m.fps!r} is not a positive number")
    if m.skeleton is not None:
        try:
            sk = SkeletonMap.from_dict(m.skeleton)
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            fail(f"its skeleton does not read: {exc}")
        if sk.inputs != tuple(m.markers):
            fail("its skeleton's markers are not the model's")
    unknown = [p for p in (*m.parts, *m.pose_parts) if p not in m.canonical]
    if unknown:
        fail(f"parts {unknown} are not among the points {list(m.canonical)}")
    if set(m.codebooks) != set(m.parts):
        fail("there is not one codebook per part")
    for i, r in enumerate(m.references):
        if r.part not in m.codebooks:
            fail(f"reference {i} ({r.label!r}) is of part {r.part!r}, which has no codebook")
        k = m.codebooks[r.part].n_clusters
        if not r.symbols or min(r.symbols) < 0 or max(r.symbols) >= k:
            fail(f"reference {i} ({r.label!r}, {r.part}) holds symbols outside 0..{k - 1}")
    kinds = {
        "": [(r.label, r.threshold) for r in m.references],
        "body ": [(r.label, r.threshold) for r in m.body_references],
        "pose ": [(r.label, r.threshold) for r in m.pose_references],
    }
    for kind, named in kinds.items():
        for i, (label, threshold) in enumerate(named):
            if not isinstance(label, str) or not label:
                fail(f"{kind}reference {i} has no label")
            if not (np.isfinite(threshold) and threshold >= 0):
                fail(f"{kind}reference {i} ({label!r}) has threshold {threshold!r}")
    if m.pose_references and not m.pose_parts:
        fail("pose references but no pose parts")
    if m.method not in METHODS:  # pragma: no cover - the property picks among them
        fail(f"unknown method {m.method!r}")
