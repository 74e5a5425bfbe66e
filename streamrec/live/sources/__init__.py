"""Live sources: async context managers and async iterators of :class:`~streamrec.events.Frame`.

* :class:`OscSource` — OSC over UDP (``flat``, ``markers`` or ``qtm`` layout);
* :class:`ReplaySource` — a recording, paced in real time (or faster);
* ``MqttSource`` (:mod:`streamrec.live.sources.mqtt`) — frames from an MQTT broker.

All of them count what they receive and discard in a :class:`SourceStats`, and end the
stream explicitly: ``await source.close()`` stops the iteration.
"""

from __future__ import annotations

from typing import Any

from streamrec.live.logs import RateLimitedLog
from streamrec.live.sources.base import QueueSource
from streamrec.live.sources.osc import OscSource
from streamrec.live.sources.replay import ReplaySource
from streamrec.live.sources.stats import SourceStats

__all__ = ["OscSource", "QueueSource", "RateLimitedLog", "ReplaySource", "SourceStats"]


def __getattr__(name: str) -> Any:
    if name == "MqttSource":  # imported on demand: it pulls in aiomqtt
        from streamrec.live.sources.mqtt import MqttSource

        return MqttSource
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
