"""streamrec: live recognition of human motion from motion-capture streams."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from .errors import (
    ConfigError,
    InputError,
    ModelError,
    RecordingError,
    SinkError,
    SourceError,
    StreamrecError,
)

if TYPE_CHECKING:
    from .recording import Label, Recording


def __getattr__(name: str) -> Any:
    """``Label`` and ``Recording`` on first use: ``streamrec --help`` needs no numpy."""
    if name in ("Label", "Recording"):
        from . import recording

        return getattr(recording, name)
    raise AttributeError(f"module 'streamrec' has no attribute {name!r}")


try:
    __version__ = version("streamrec")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "ConfigError",
    "InputError",
    "Label",
    "ModelError",
    "Recording",
    "RecordingError",
    "SinkError",
    "SourceError",
    "StreamrecError",
    "__version__",
]
