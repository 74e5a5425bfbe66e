"""The trained model: what every method shares (markers, parts, body frame, segmenter,
codebooks) and one part per recognition method (:data:`METHOD_PARTS`), each owning its
references, options and what its recognizers share.

Saved as one ``.npz`` of plain arrays plus a JSON document (``meta``); never pickle.
A corrupt, foreign or newer file gives a :class:`ModelError` that says which.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, TypeVar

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
VERSION = 4
#: Versions :meth:`Model.load` reads. 4 keeps each method's part in a section of its own
#: (``meta["methods"]``) and the default method beside them; 3 had the parts' sections
#: side by side, and the default method in the body section; 2 had untyped sections, and
#: the recognizer filled the keys a section lacked with
#: :data:`~streamrec.model_options.V2_MISSING`. A version-3 file written before a key
#: existed gets :data:`~streamrec.model_options.V3_MISSING`.
READS = (2, 3, 4)

T = TypeVar("T")


@dataclass(frozen=True)
class ReferencePattern:
    """One labelled training motion as seen by one body part."""

    label: str
    part: str
    symbols: tuple[int, ...]
    threshold: float
    source: str = ""  # recording and time it came from


class _Labelled(Protocol):
    @property
    def label(self) -> str: ...
    @property
    def threshold(self) -> float: ...


class MethodPart(Protocol):
    """What the model keeps for one recognition method."""

    #: the method's name (:data:`METHODS`), and the model's attribute that holds it
    method: ClassVar[str]
    attribute: ClassVar[str]

    @property
    def references(self) -> Sequence[_Labelled]: ...

    @property
    def trained(self) -> bool:
        """Whether the method can recognize with this part."""
        ...

    def meta(self) -> dict[str, Any]:
        """The part's section of the file's JSON document."""
        ...

    def arrays(self) -> dict[str, np.ndarray]:
        """The part's arrays in the file (names start with its method's name)."""
        ...

    def check(self, model: Model) -> None:
        """Its cross-references to the model hold, else :class:`ModelError`."""
        ...


@dataclass
class PoseModel:
    """The pose method: its options (:data:`streamrec.model_options.POSE_DEFAULTS`, with
    ``parts`` and what training learned), references of pose vectors ``(N, d)`` on the
    axes ``projection`` = ``(mean (D,), basis (D, d))``, ``D = 6 * len(parts)``."""

    method: ClassVar[str] = "pose"
    attribute: ClassVar[str] = "pose"

    options: PoseMethodOptions = field(default_factory=PoseMethodOptions)
    references: list[BodyReference] = field(default_factory=list)
    projection: tuple[np.ndarray, np.ndarray] | None = None
    #: what the recognizers of this model build once and share while they run (the
    #: references' CDP template: :func:`~streamrec.spotting.body.method.pose_cdp`); not
    #: saved, not compared
    runtime: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def trained(self) -> bool:
        return bool(self.references) and self.projection is not None

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(self.options.parts or ())

    def meta(self) -> dict[str, Any]:
        return {
            "options": self.options.to_dict(),
            "references": [
                {"label": r.label, "threshold": r.threshold, "source": r.source,
                 "moving": r.moving, "whole": r.whole, "pause": r.pause}
                for r in self.references
            ],
        }  # fmt: skip

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.references:
            return {}
        if self.projection is None:
            raise ModelError("pose references need their projection")
        poses = [np.asarray(r.states, np.float64) for r in self.references]
        return {
            "pose_states": np.concatenate(poses),
            "pose_offsets": np.cumsum([0] + [len(q) for q in poses]).astype(np.int64),
            "pose_mean": self.projection[0],
            "pose_basis": self.projection[1],
        }

    @classmethod
    def read(
        cls, meta: Mapping[str, Any], files: Mapping[str, np.ndarray], missing: Mapping[str, Any]
    ) -> PoseModel:
        options = section(PoseMethodOptions, meta.get("options", {}), "pose", **missing)
        refs = []
        projection = None
        if meta.get("references"):
            poses, offsets = files["pose_states"], files["pose_offsets"]
            if len(offsets) != len(meta["references"]) + 1:
                raise ModelError("pose reference arrays do not match the metadata")
            _check_offsets("pose", offsets, len(poses))
            mean = np.asarray(files["pose_mean"], np.float64)
            basis = np.asarray(files["pose_basis"], np.float64)
            full = 6 * len(options.parts or ())
            if mean.shape != (full,) or basis.ndim != 2 or basis.shape[0] != full:
                raise ModelError(
                    f"pose projection has shapes {mean.shape}, {basis.shape} for {full} values"
                )
            projection = (mean, basis)
            dims = basis.shape[1]
            for i, r in enumerate(meta["references"]):
                seq = np.ascontiguousarray(poses[offsets[i] : offsets[i + 1]], np.float64)
                if seq.ndim != 2 or seq.shape[0] == 0 or seq.shape[1] != dims:
                    raise ModelError(f"pose reference {i} has shape {seq.shape}, want (N, {dims})")
                if not np.all(np.isfinite(seq)):
                    raise ModelError(f"pose reference {i} holds NaN or infinite values")
                share = float(r.get("moving", 1.0))
                if not 0.0 <= share <= 1.0:
                    raise ModelError(f"pose reference {i} has a moving share of {share}")
                pause = r.get("pause", -1)  # (models before it: not known)
                if not isinstance(pause, int) or pause < -1:
                    raise ModelError(f"pose reference {i} has a pause of {pause!r} steps")
                refs.append(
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
        return cls(options, refs, projection)

    def check(self, model: Model) -> None:
        unknown = [p for p in self.parts if p not in model.canonical]
        if unknown:
            raise ModelError(
                f"pose parts {unknown} are not among the points {list(model.canonical)}"
            )
        if self.references and not self.parts:
            raise ModelError("pose references but no pose parts")
        _check_labelled("pose ", self.references)


@dataclass
class BodyModel:
    """The body method: its options, references of body states (a symbol per part per
    step) and symbol distance tables ``(P, K + 1, K + 1)``, rest symbol ``K``."""

    method: ClassVar[str] = "body"
    attribute: ClassVar[str] = "body"

    options: BodyMethodOptions = field(default_factory=BodyMethodOptions)
    references: list[BodyReference] = field(default_factory=list)
    tables: np.ndarray | None = None

    @property
    def trained(self) -> bool:
        return bool(self.references)

    @property
    def rest(self) -> int:
        """The rest symbol of the distance tables."""
        return -1 if self.tables is None else self.tables.shape[1] - 1

    def meta(self) -> dict[str, Any]:
        return {
            "options": self.options.to_dict(),
            "references": [
                {"label": r.label, "threshold": r.threshold, "source": r.source}
                for r in self.references
            ],
        }

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.references or self.tables is None:
            return {}
        seqs = [np.asarray(r.states, np.int64) for r in self.references]
        return {
            "body_states": np.concatenate(seqs),
            "body_offsets": np.cumsum([0] + [len(q) for q in seqs]).astype(np.int64),
            "body_tables": self.tables,
        }

    @classmethod
    def read(
        cls, meta: Mapping[str, Any], files: Mapping[str, np.ndarray], missing: Mapping[str, Any],
        n_parts: int,
    ) -> BodyModel:  # fmt: skip
        options = section(BodyMethodOptions, meta.get("options", {}), "body", **missing)
        tables = files.get("body_tables")
        refs = []
        if meta.get("references"):
            states, offsets = files["body_states"], files["body_offsets"]
            if len(offsets) != len(meta["references"]) + 1 or tables is None:
                raise ModelError("body reference arrays do not match the metadata")
            _check_offsets("body", offsets, len(states))
            for i, r in enumerate(meta["references"]):
                seq = np.ascontiguousarray(states[offsets[i] : offsets[i + 1]], np.int64)
                if seq.ndim != 2 or seq.shape[0] == 0 or seq.shape[1] != n_parts:
                    raise ModelError(f"body reference {i} has states of shape {seq.shape}")
                if seq.min() < 0 or seq.max() >= tables.shape[1]:
                    raise ModelError(f"body reference {i} holds symbols outside the tables")
                refs.append(
                    BodyReference(r["label"], seq, float(r["threshold"]), r.get("source", ""))
                )
        return cls(options, refs, None if tables is None else np.asarray(tables, np.float64))

    def check(self, model: Model) -> None:
        if self.references:
            for part, book in model.codebooks.items():  # every symbol must have a table row
                if book.n_clusters > self.rest:
                    raise ModelError(
                        f"codebook {part!r} has {book.n_clusters} symbols but the body "
                        f"tables only {self.rest}"
                    )
        _check_labelled("body ", self.references)


@dataclass
class PartsModel:
    """The paper's method: per-part reference patterns (symbol strings), the per-part
    spotters' options and the fusion of their votes."""

    method: ClassVar[str] = "parts"
    attribute: ClassVar[str] = "per_part"

    references: list[ReferencePattern] = field(default_factory=list)
    spotter: SpotterOptions = field(default_factory=SpotterOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)

    @property
    def trained(self) -> bool:
        return bool(self.references)

    def meta(self) -> dict[str, Any]:
        return {
            "spotter": self.spotter.to_dict(),
            "fusion": self.fusion.to_dict(),
            "references": [{**asdict(r), "symbols": list(r.symbols)} for r in self.references],
        }

    def arrays(self) -> dict[str, np.ndarray]:
        return {}

    @classmethod
    def read(cls, meta: Mapping[str, Any], missing: Mapping[str, Mapping[str, Any]]) -> PartsModel:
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
        return cls(
            refs,
            section(SpotterOptions, meta.get("spotter", {}), "spotter",
                    **missing.get("spotter", {})),
            section(FusionOptions, meta.get("fusion", {}), "fusion", **missing.get("fusion", {})),
        )  # fmt: skip

    def check(self, model: Model) -> None:
        for i, r in enumerate(self.references):
            if r.part not in model.codebooks:
                raise ModelError(
                    f"reference {i} ({r.label!r}) is of part {r.part!r}, which has no codebook"
                )
            k = model.codebooks[r.part].n_clusters
            if not r.symbols or min(r.symbols) < 0 or max(r.symbols) >= k:
                raise ModelError(
                    f"reference {i} ({r.label!r}, {r.part}) holds symbols outside 0..{k - 1}"
                )
        _check_labelled("", self.references)


#: Recognition methods, each with its part of the model: CDP over body-frame poses, the
#: whole-body spotter over symbol states, the paper's per-part spotting + votes. The
#: recognizer's :data:`~streamrec.recognizer.METHOD_REGISTRY` (how each recognizes) and
#: the trainer's :data:`~streamrec.training.trainer.TRAINERS` (how each is trained) are
#: keyed by these names.
METHOD_PARTS: dict[str, type[PoseModel] | type[BodyModel] | type[PartsModel]] = {
    "pose": PoseModel,
    "body": BodyModel,
    "parts": PartsModel,
}
METHODS = tuple(METHOD_PARTS)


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
    pose: PoseModel = field(default_factory=PoseModel)
    body: BodyModel = field(default_factory=BodyModel)
    per_part: PartsModel = field(default_factory=PartsModel)
    #: the method the recognizer uses unless told (where the model has it: :attr:`method`)
    default_method: str = "pose"
    training: dict[str, Any] = field(default_factory=dict)
    #: the marker set (:class:`~streamrec.skeleton.SkeletonMap` as a dict): frames of
    #: ``markers`` become frames of its canonical points first; None: markers as they are
    skeleton: dict[str, Any] | None = None

    def part(self, method: str) -> MethodPart:
        """The model's part for ``method`` (one of :data:`METHODS`)."""
        if method not in METHOD_PARTS:
            raise ConfigError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
        part: MethodPart = getattr(self, METHOD_PARTS[method].attribute)
        return part

    @property
    def method_parts(self) -> dict[str, MethodPart]:
        """Every method's part, by method name (in :data:`METHODS` order)."""
        return {m: self.part(m) for m in METHODS}

    def skeleton_map(self) -> SkeletonMap | None:
        return None if self.skeleton is None else SkeletonMap.from_dict(self.skeleton)

    @property
    def canonical(self) -> tuple[str, ...]:
        """The points the recognizer works on: the skeleton's, else the markers."""
        sk = self.skeleton_map()
        return self.markers if sk is None else sk.outputs

    @property
    def labels(self) -> list[str]:
        return sorted({r.label for p in self.method_parts.values() for r in p.references})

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
        """The default recognition method (:attr:`default_method`), where the model has its
        references; else ``"body"`` or ``"parts"``."""
        wanted = self.default_method
        if wanted == "pose" and self.pose.references:
            return "pose"
        return "body" if wanted != "parts" and self.body.references else "parts"

    def references_text(self) -> str:
        """The references of each method the model has, the default first (``"160 pose
        references (default), 1015 per-part"``)."""
        names = {"pose": "pose", "body": "body", "parts": "per-part"}
        order = [self.method, *(m for m in METHODS if m != self.method)]
        found = [f"{len(self.part(m).references)} {names[m]}" for m in order
                 if self.part(m).references]  # fmt: skip
        if not found:
            return "no references"
        return f"{found[0]} references (the default method)" + "".join(f", {x}" for x in found[1:])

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
            "training": self.training,
            "skeleton": self.skeleton,
            "method": self.default_method,
            "methods": {m: p.meta() for m, p in self.method_parts.items()},
        }
        arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
        for p in self.method_parts.values():
            arrays.update(p.arrays())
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
            model = _read(meta, files, version)
            check_model(model)
        except (ModelError, ConfigError) as exc:
            raise ModelError(f"{path}: model file is inconsistent: {exc}") from None
        except (KeyError, IndexError) as exc:
            raise ModelError(f"{path}: model file is incomplete: no {exc}") from exc
        except (TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise ModelError(f"{path}: model file is inconsistent: {exc}") from exc
        return model


def _read(meta: dict[str, Any], files: Mapping[str, np.ndarray], version: int) -> Model:
    """The model of a file's ``meta`` and arrays (any version of :data:`READS`)."""
    missing: dict[str, dict[str, Any]] = {2: V2_MISSING, 3: V3_MISSING}.get(version, {})
    if version < 4:
        meta = as_version4(meta, missing)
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
        arrays = {k: files[f"codebook{i}_{k}"] for k in ("data", "offsets", "cluster", "sizes")}
        codebooks[part] = Codebook.from_arrays(part, arrays, symbolizer)
    sections = meta["methods"]
    if not isinstance(sections, dict) or set(sections) != set(METHODS):
        raise ModelError(f"model methods must be {list(METHODS)}, got {list(sections)!r}")
    method = meta.get("method", "pose")
    if method not in METHODS:
        raise ModelError(f"default method {method!r} is not one of {', '.join(METHODS)}")
    return Model(
        markers=tuple(meta["markers"]),
        parts=parts,
        fps=float(meta["fps"]),
        body_frame=BodyFrameOptions.from_dict(meta["body_frame"]),
        segmenter=SegmenterOptions(**meta["segmenter"]),
        symbolizer=symbolizer,
        codebooks=codebooks,
        pose=PoseModel.read(sections["pose"], files, missing.get("pose", {})),
        body=BodyModel.read(sections["body"], files, missing.get("body", {}), len(parts)),
        per_part=PartsModel.read(sections["parts"], missing),
        default_method=method,
        training=dict(meta.get("training", {})),
        skeleton=meta.get("skeleton"),
    )


def as_version4(
    meta: Mapping[str, Any], missing: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """A version-2 or -3 file's ``meta`` laid out as version 4's: each method's sections
    and references under ``methods``, the default method (in the body section then; a
    version-2 file without it meant ``body``) beside them."""
    body = dict(meta.get("body", {}))
    method = body.pop("method", missing.get("body", {}).get("method", "pose"))
    out = {k: v for k, v in meta.items()
           if k not in ("pose", "body", "spotter", "fusion", "references", "pose_references",
                        "body_references")}  # fmt: skip
    out["method"] = method
    out["methods"] = {
        "pose": {"options": meta.get("pose", {}), "references": meta.get("pose_references", [])},
        "body": {"options": body, "references": meta.get("body_references", [])},
        "parts": {"spotter": meta.get("spotter", {}), "fusion": meta.get("fusion", {}),
                  "references": meta["references"]},
    }  # fmt: skip
    return out


def _check_offsets(kind: str, offsets: np.ndarray, n: int) -> None:
    if (
        offsets.ndim != 1
        or offsets.dtype.kind not in "iu"
        or offsets[0] != 0
        or offsets[-1] != n
        or np.any(np.diff(offsets) < 1)
    ):
        raise ModelError(f"{kind} reference offsets do not index its {n} states")


def _check_labelled(kind: str, refs: Sequence[_Labelled]) -> None:
    for i, r in enumerate(refs):
        if not isinstance(r.label, str) or not r.label:
            raise ModelError(f"{kind}reference {i} has no label")
        if not (np.isfinite(r.threshold) and r.threshold >= 0):
            raise ModelError(f"{kind}reference {i} ({r.label!r}) has threshold {r.threshold!r}")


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
    unknown = [p for p in m.parts if p not in m.canonical]
    if unknown:
        fail(f"parts {unknown} are not among the points {list(m.canonical)}")
    if set(m.codebooks) != set(m.parts):
        fail("there is not one codebook per part")
    if m.default_method not in METHODS:
        fail(f"default method {m.default_method!r} is not one of {', '.join(METHODS)}")
    for part in m.method_parts.values():
        part.check(m)
