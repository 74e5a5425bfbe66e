"""streamrec: live recognition of human motion from motion-capture streams.

The public API, importable from here (each loaded on first use, so ``streamrec --help``
stays quick)::

    from streamrec import Model, train, Recognizer, recognize      # the recognizer
    from streamrec import make_source, make_sink, run_pipeline     # the live pipeline
    from streamrec import Frame, Detection, Candidate, Cancel      # what flows through it

The README's "Embedding streamrec" shows an embedded recognizer and an ``async for`` loop
over a live source.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from streamrec.errors import (
    ConfigError,
    InputError,
    ModelError,
    RecordingError,
    SinkError,
    SourceError,
    StreamrecError,
)

if TYPE_CHECKING:
    from streamrec.events import Cancel, Candidate, Detection, Frame, Segment, Symbol
    from streamrec.live.pipeline import PipelineStats, run_pipeline
    from streamrec.live.urls import make_sink, make_source
    from streamrec.model import Model
    from streamrec.recognizer import Recognizer, recognize
    from streamrec.recording import Label, Recording
    from streamrec.training.trainer import TrainOptions, train

#: name -> the module that defines it (imported on first use: numpy and numba load then)
_LAZY = {
    "Cancel": "events", "Candidate": "events", "Detection": "events", "Frame": "events",
    "Segment": "events", "Symbol": "events", "Label": "recording", "Recording": "recording",
    "Model": "model", "Recognizer": "recognizer", "recognize": "recognizer",
    "TrainOptions": "training.trainer", "train": "training.trainer",
    "PipelineStats": "live.pipeline", "run_pipeline": "live.pipeline", "make_sink": "live.urls",
    "make_source": "live.urls",
}  # fmt: skip


def __getattr__(name: str) -> Any:
    """The public names above on first use: ``import streamrec`` itself needs no numpy."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'streamrec' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value  # (the next lookup is a plain one)
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


try:
    __version__ = version("streamrec")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "Cancel",
    "Candidate",
    "ConfigError",
    "Detection",
    "Frame",
    "InputError",
    "Label",
    "Model",
    "ModelError",
    "PipelineStats",
    "Recognizer",
    "Recording",
    "RecordingError",
    "Segment",
    "SinkError",
    "SourceError",
    "StreamrecError",
    "Symbol",
    "TrainOptions",
    "__version__",
    "make_sink",
    "make_source",
    "recognize",
    "run_pipeline",
    "train",
]
