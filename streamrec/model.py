"""The trained model: codebooks, reference patterns, thresholds and every parameter.

Saved as one ``.npz`` of plain arrays plus a JSON document (``meta``); never pickle.
A corrupt, foreign or newer file gives a :class:`ModelError` that says which.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .distance import DtwOptions
from .errors import ModelError
from .features import BodyFrameOptions
from .segmenter import SegmenterOptions
from .symbolizer import Codebook, SymbolizerOptions

FORMAT = "streamrec-model"
VERSION = 1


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
    spotter: dict[str, Any] = field(default_factory=dict)
    fusion: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)

    @property
    def labels(self) -> list[str]:
        return sorted({r.label for r in self.references})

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
            "spotter": self.spotter,
            "fusion": self.fusion,
            "training": self.training,
        }
        arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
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
        if meta.get("version") != VERSION:
            raise ModelError(
                f"{path}: model format version {meta.get('version')} is not supported "
                f"(this streamrec reads version {VERSION})"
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
            return cls(
                markers=tuple(meta["markers"]),
                parts=parts,
                fps=float(meta["fps"]),
                body_frame=BodyFrameOptions.from_dict(meta["body_frame"]),
                segmenter=SegmenterOptions(**meta["segmenter"]),
                symbolizer=symbolizer,
                codebooks=codebooks,
                references=refs,
                spotter=dict(meta.get("spotter", {})),
                fusion=dict(meta.get("fusion", {})),
                training=dict(meta.get("training", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: model file is incomplete or inconsistent: {exc!r}") from exc
