"""The one exception hierarchy of streamrec."""

from __future__ import annotations


class StreamrecError(Exception):
    """Base class of every error streamrec raises on purpose."""


class ConfigError(StreamrecError, ValueError):
    """A bad option or parameter: the message names it, what was expected and what was found."""


class RecordingError(StreamrecError, ValueError):
    """A recording or label file that is corrupt, empty or of the wrong shape (names the file)."""


class ModelError(StreamrecError, ValueError):
    """A model file that is corrupt, foreign or of an unsupported format version."""


class SourceError(StreamrecError):
    """A live source failed (transport error, broker down): raised ``from`` the cause."""


class SinkError(StreamrecError):
    """A live sink failed (cannot connect, cannot send): raised ``from`` the cause."""


class InputError(StreamrecError, ValueError):
    """Frames fed to a stage that break its contract (wrong shape, time going backwards)."""
