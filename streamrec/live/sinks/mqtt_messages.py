"""What the MQTT sink publishes and counts: topic levels, compact JSON, its statistics."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from streamrec.errors import InputError
from streamrec.live.sinks.base import SinkStats

__all__ = ["MqttSinkStats", "check_topic_level", "compact_json", "package_version"]


@dataclass
class MqttSinkStats(SinkStats):
    """What an :class:`MqttSink` did with the events it was given.

    ``sent``: published and acknowledged by the broker (PUBACK); ``failed``: events
    ``send`` could not encode; ``dropped``: refused by ``send`` because the queue was full;
    ``unsent``: accepted but still queued when the sink closed (the broker stayed away);
    ``reconnects``: successful connections after the first; ``connect_failures``:
    connection attempts that failed and connections that dropped.
    """

    reconnects: int = 0
    connect_failures: int = 0


def package_version() -> str:
    from streamrec import __version__  # at call time: the package root may import the sinks

    return __version__


def check_topic_level(name: object, what: str = "session") -> str:
    """``name`` if it is usable as one MQTT topic level, else :class:`InputError`."""
    if not isinstance(name, str) or not name or any(c in name for c in "/+#\0"):
        raise InputError(
            f"{what} must be a non-empty MQTT topic level without '/', '+', '#' or NUL, "
            f"got {name!r}"
        )
    return name


def compact_json(obj: dict[str, Any]) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)
