"""Sinks: where recognized events go. Each has ``async send(event[, session])`` and
``aclose()``; ``streamrec.make_sink(URL)`` builds the session-aware ones.

* :class:`JsonlSink` / :class:`SessionJsonlSink` — JSON lines to a file or stdout (the
  latter with each event's ``"session"``);
* :class:`OscSink` / :class:`SessionOscSink` — OSC messages over UDP (at most four
  arguments each; the latter at ``[prefix][/SESSION]/streamrec/...``);
* ``MqttSink`` (:mod:`streamrec.live.sinks.mqtt`) — MQTT topics, reconnecting;
* ``NatsSink`` (:mod:`streamrec.live.sinks.nats`),
  ``RecordSink`` (:mod:`streamrec.live.sinks.record`).
"""

from __future__ import annotations

from typing import Any

from streamrec.live.sinks.base import Event, Sink, SinkStats, event_json
from streamrec.live.sinks.jsonl import JsonlSink, SessionJsonlSink
from streamrec.live.sinks.osc import OscSink, SessionOscSink

__all__ = [
    "Event",
    "JsonlSink",
    "OscSink",
    "SessionJsonlSink",
    "SessionOscSink",
    "Sink",
    "SinkStats",
    "event_json",
]


def __getattr__(name: str) -> Any:
    if name == "MqttSink":  # imported on demand: it pulls in aiomqtt
        from streamrec.live.sinks.mqtt import MqttSink

        return MqttSink
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
