"""Sinks: where recognized events go. Each has ``async send(event)`` and ``aclose()``.

* :class:`JsonlSink` — JSON lines to a file or stdout;
* :class:`OscSink` — OSC messages over UDP (at most four arguments each);
* ``MqttSink`` (:mod:`streamrec.sinks.mqtt`) — MQTT topics, reconnecting.
"""

from __future__ import annotations

from typing import Any

from .base import Event, Sink, SinkStats, event_json
from .jsonl import JsonlSink
from .osc import OscSink

__all__ = ["Event", "JsonlSink", "OscSink", "Sink", "SinkStats", "event_json"]


def __getattr__(name: str) -> Any:
    if name == "MqttSink":  # imported on demand: it pulls in aiomqtt
        from .mqtt import MqttSink

        return MqttSink
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
