"""streamrec: live recognition of human motion from motion-capture streams."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .errors import (
    ConfigError,
    InputError,
    ModelError,
    RecordingError,
    SourceError,
    StreamrecError,
)
from .recording import Label, Recording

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
    "SourceError",
    "StreamrecError",
    "__version__",
]
