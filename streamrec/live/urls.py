"""Source and sink URLs (``streamrec run --source URL --sink URL``) and what they build.

Sources (frames in)::

    osc://HOST:PORT?layout=flat|markers|qtm|wekinator|kinectv2osc|osceleton[&address=/streamrec/frame][&queue=N]
        [&qtm=QTMHOST[:22225]]: with layout=qtm, ask QTM to stream here (its handshake)
    mqtt://[USER@]HOST[:PORT][/TOPIC_FILTER][?payload=auto|json|binary][&qos=0|1|2][&queue=N]
    mqtts://[USER@]HOST[:8883][/TOPIC_FILTER][?ca=FILE][&cert=FILE&key=FILE][&...as mqtt]
    (osc and mqtt also [&max_payload=BYTES]: longer payloads are refused before parsing;
    mqtt also [&connect_timeout=S], default 30: a broker that never answers ends the run)
    file:PATH[?rate=R][&loop=1][&session=NAME][&units=m|cm|mm]
    lsl://NAME[?type=MoCap][&session=NAME][&units=m|cm|mm][&timeout=10]  (pip install pylsl)
    qtm://HOST[:22223][?session=NAME][&connect_timeout=10][&queue=4096]  (pip install qtm-rt)
    natnet://HOST[:1510][?multicast=239.255.42.99|off][&data_port=1511][&local=IP]
        [&session=MARKERSET][&units=m|cm|mm][&connect_timeout=10][&queue=4096]
        OptiTrack Motive (pip install natnet); each marker set is a session
    nats://HOST[:4222][,HOST2:PORT...]/mocap.*.frame[?payload=auto|json|binary][&partition=K/N]
        [&connect_timeout=30][&queue=4096]  (pip install nats-py)
        or, for a fleet that moves a gone worker's sessions, [&group=NAME][&heartbeat=0.25]
        [&timeout=1][&window=10][&events=streamrec] (streamrec.live.fleet); with the server's
        partition mapping, a subject with two '*' (partition, session) and [&partitions=P]

``osc``: UDP on ``HOST:PORT`` (port 0: a free one), layout ``flat`` by default.
``mqtt``: a broker (port 1883), topic filter ``mocap/+/frame`` by default (its ``+`` level
names the session), payload ``auto``. ``file``: a ``.c3d`` / ``.csv`` / ``.npz`` recording
replayed at ``rate`` times real time (default 1; ``0`` or ``fast``: as fast as the
pipeline takes frames), ``loop=1`` forever; the stream ends with the file. ``queue`` is
the number of frames a network source holds for the pipeline (default 4096).

Sinks (events out)::

    jsonl:-              JSON lines on stdout           jsonl:PATH[?append=1]
    osc://HOST:PORT[?prefix=/ADDRESS][&events=motion,candidate,cancel,segment][&layout=compact|full]
    mqtt://HOST[:PORT][?prefix=streamrec]
    (every sink also [?events=KIND,...]: the kinds it sends, of motion, segment, candidate,
    cancel; default every kind, for osc motion,candidate,cancel. Segments are made only
    where some sink wants them: without, the recognizers skip the symbol chain)
    record:PATH.npz|PATH.csv   the frames as received (streamrec.live.sinks.record), not events
    mqtts://[USER@]HOST[:8883][?ca=FILE][&cert=FILE&key=FILE][&prefix=...]

MQTT logins and TLS (sources and sinks): ``USER@`` logs in with the password from
``$STREAMREC_MQTT_PASSWORD`` or ``?password_env=NAME``; see :mod:`streamrec.live.mqtt_security`.

Every sink is told the session of each event: JSON lines carry a ``"session"`` key; OSC
addresses are ``[PREFIX][/SESSION]/streamrec/motion`` (no session part for the session
``default``), see :mod:`streamrec.live.sinks.osc`; MQTT topics ``PREFIX/SESSION/motion``, see
:mod:`streamrec.live.sinks.mqtt`.

A bad URL raises :class:`~streamrec.errors.ConfigError` naming the URL and the part of it
that is wrong.

This module builds the sources and sinks (:func:`make_source`, :func:`make_sink`); the URLs
are parsed by :mod:`streamrec.live.url_parsing`, their options checked by
:mod:`streamrec.live.url_options`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from streamrec.errors import ConfigError, StreamrecError
from streamrec.limits import (
    BACK_GAP_S,
    MAX_BUNDLE_DEPTH,
    MAX_BUNDLE_ELEMENTS,
    MAX_GAP_S,
)
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.sinks.osc import DEFAULT_EVENTS, SessionOscSink
from streamrec.live.url_options import QTM_OSC_PORT as QTM_OSC_PORT  # (re-exported)
from streamrec.live.url_options import partition_of, qtm_address
from streamrec.live.url_parsing import (
    SinkUrl,
    SourceUrl,
    parse_sink,
    parse_source,
)

__all__ = [
    "SinkUrl",
    "SourceUrl",
    "make_sink",
    "make_source",
    "parse_sink",
    "parse_source",
]


# -- building -----------------------------------------------------------------------------


def make_source(
    url: str | SourceUrl,
    markers: Sequence[str],
    *,
    max_gap: float = MAX_GAP_S,
    back_gap: float = BACK_GAP_S,
) -> Any:
    """The (not yet started) source a URL names, delivering frames of ``markers``;
    ``max_gap`` and ``back_gap``: see :class:`~streamrec.live.sources.base.QueueSource`."""
    spec = parse_source(url) if isinstance(url, str) else url
    try:
        return SOURCE_BUILDERS[spec.scheme](spec, tuple(markers), max_gap, back_gap)
    except StreamrecError as exc:
        raise type(exc)(f"source {spec.url!r}: {exc}") from exc


def _osc_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.live.sources.osc import OscSource

    o = spec.options
    return OscSource(
        markers,
        spec.host,
        spec.port,
        o["layout"],
        o["address"],
        int(o["queue"]),
        max_gap=max_gap,
        back_gap=back_gap,
        max_payload=int(o["max_payload"]),
        qtm=qtm_address(o["qtm"]) if "qtm" in o else None,
        max_bundle_depth=int(o.get("max_bundle_depth", MAX_BUNDLE_DEPTH)),
        max_bundle_elements=int(o.get("max_bundle_elements", MAX_BUNDLE_ELEMENTS)),
    )


def _mqtt_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.live.sources.mqtt import MqttSource

    o = spec.options
    return MqttSource(
        markers,
        spec.host,
        spec.port,
        spec.path,
        o["payload"],  # type: ignore[arg-type]
        int(o["queue"]),
        qos=int(o["qos"]),
        max_gap=max_gap,
        back_gap=back_gap,
        max_payload=int(o["max_payload"]),
        security=spec.security,
        connect_timeout=float(o.get("connect_timeout", 30.0)),
    )


def _nats_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.live.sources.nats import NatsSource

    o = spec.options
    return NatsSource(
        markers,
        list(spec.servers),
        spec.path,
        o["payload"],
        int(o["queue"]),
        partition=partition_of(o["partition"]) if "partition" in o else None,
        group=o.get("group"),
        partitions=int(o["partitions"]) if "partitions" in o else None,
        heartbeat=float(o.get("heartbeat", 0.25)),
        timeout=float(o.get("timeout", 1.0)),
        window=float(o.get("window", 10.0)),
        events=o.get("events", "streamrec"),
        connect_timeout=float(o["connect_timeout"]),
        max_gap=max_gap,
        back_gap=back_gap,
        max_payload=int(o["max_payload"]),
    )


def _qtm_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.live.sources.qtm import QtmSource

    o = spec.options
    return QtmSource(
        markers,
        spec.host,
        spec.port,
        session=o.get("session"),
        connect_timeout=float(o["connect_timeout"]),
        queue_size=int(o["queue"]),
        max_gap=max_gap,
        back_gap=back_gap,
        reconnect=o["reconnect"] == "1",
    )


def _natnet_source(
    spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float
) -> Any:
    from streamrec.live.sources.natnet import NatNetSource

    o = spec.options
    return NatNetSource(
        markers,
        spec.host,
        spec.port,
        data_port=int(o["data_port"]),
        multicast=None if o["multicast"] == "off" else o["multicast"],
        local=o["local"],
        session=o.get("session"),
        units=o["units"],
        connect_timeout=float(o["connect_timeout"]),
        queue_size=int(o["queue"]),
        max_gap=max_gap,
        back_gap=back_gap,
    )


def _lsl_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.live.sources.lsl import LslSource

    o = spec.options
    return LslSource(
        markers,
        spec.path or None,
        stream_type=o.get("type"),
        session=o.get("session"),
        units=o.get("units"),
        resolve_timeout=float(o["timeout"]),
        queue_size=int(o["queue"]),
        max_gap=max_gap,
        back_gap=back_gap,
    )


def _file_source(spec: SourceUrl, markers: tuple[str, ...], max_gap: float, back_gap: float) -> Any:
    from streamrec.formats import read_recording
    from streamrec.live.sources.replay import ReplaySource, sidecar_labels

    o = spec.options
    rate = None if o["rate"] in ("fast", "0") or float(o["rate"]) == 0 else float(o["rate"])
    recording = read_recording(spec.path, units=o.get("units"))
    if recording.units_note:
        logging.getLogger("streamrec.live").warning("%s: %s", spec.path, recording.units_note)
    return ReplaySource(
        recording, rate, o["session"], o["loop"] == "1", markers=markers,
        labels=sidecar_labels(spec.path),
    )  # fmt: skip


#: scheme -> what builds its source from a parsed URL (its parser:
#: :data:`~streamrec.live.url_parsing.SOURCE_PARSERS`)
SOURCE_BUILDERS: dict[str, Callable[[SourceUrl, tuple[str, ...], float, float], Any]] = {
    "osc": _osc_source,
    "mqtt": _mqtt_source,
    "mqtts": _mqtt_source,
    "nats": _nats_source,
    "qtm": _qtm_source,
    "natnet": _natnet_source,
    "lsl": _lsl_source,
    "file": _file_source,
}


def make_sink(
    url: str | SinkUrl,
    *,
    symbol_names: dict[int, str] | None = None,
    label_ids: Mapping[str, int] | None = None,
    markers: Sequence[str] | None = None,
    fps: float | None = None,
) -> Any:
    """The (not yet opened) session-aware sink a URL names (``label_ids``: the model's,
    for the OSC ``full`` layout; ``markers`` and ``fps``: the frames a ``record:`` sink
    writes)."""
    spec = parse_sink(url) if isinstance(url, str) else url
    context = _SinkContext(symbol_names, label_ids, markers, fps)
    try:
        return SINK_BUILDERS[spec.scheme](spec, context)
    except StreamrecError as exc:
        if spec.scheme in ("mqtt", "mqtts"):  # (the others' errors name their URL)
            raise type(exc)(f"sink {spec.url!r}: {exc}") from exc
        raise


@dataclass(frozen=True)
class _SinkContext:
    """What a sink may need beside its URL: the model's symbol names and label ids, and
    the frames' markers and rate (a ``record:`` sink)."""

    symbol_names: dict[int, str] | None
    label_ids: Mapping[str, int] | None
    markers: Sequence[str] | None
    fps: float | None


def _events(spec: SinkUrl) -> tuple[str, ...] | None:
    o = spec.options
    return tuple(o["events"].split(",")) if "events" in o else None


def _record_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    from streamrec.live.sinks.record import RecordSink

    if c.markers is None or c.fps is None:
        raise ConfigError(f"sink URL {spec.url!r}: a record sink needs the model's markers")
    return RecordSink(spec.path, c.markers, c.fps)


def _jsonl_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    return SessionJsonlSink(spec.path, append=spec.options["append"] == "1",
                            symbol_names=c.symbol_names, events=_events(spec))  # fmt: skip


def _osc_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    o = spec.options
    kinds = _events(spec) or (("motion",) if o["layout"] == "wekinator" else DEFAULT_EVENTS)
    return SessionOscSink(
        spec.host,
        spec.port,
        o["prefix"],
        symbol_names=c.symbol_names,
        layout=o["layout"],
        events=kinds,
        label_ids=c.label_ids,
    )


def _lsl_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    from streamrec.live.sinks.lsl import LslSink

    o = spec.options
    return LslSink(spec.path, stream_type=o["type"], source_id=o.get("source_id"),
                   symbol_names=c.symbol_names, events=_events(spec))  # fmt: skip


def _nats_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    from streamrec.live.sinks.nats import NatsSink

    o = spec.options
    return NatsSink(
        list(spec.servers),
        o["prefix"],
        symbol_names=c.symbol_names,
        connect_timeout=float(o.get("connect_timeout", 30.0)),
        events=_events(spec),
    )


def _mqtt_sink(spec: SinkUrl, c: _SinkContext) -> Any:
    from streamrec.live.sinks.mqtt import MqttSink

    o = spec.options
    return MqttSink(
        spec.host,
        spec.port,
        topic_prefix=o["prefix"],
        symbol_names=c.symbol_names,
        security=spec.security,
        connect_timeout=float(o.get("connect_timeout", 30.0)),
        events=_events(spec),
    )


#: scheme -> what builds its sink from a parsed URL (its parser:
#: :data:`~streamrec.live.url_parsing.SINK_PARSERS`)
SINK_BUILDERS: dict[str, Callable[[SinkUrl, _SinkContext], Any]] = {
    "jsonl": _jsonl_sink,
    "record": _record_sink,
    "osc": _osc_sink,
    "mqtt": _mqtt_sink,
    "mqtts": _mqtt_sink,
    "nats": _nats_sink,
    "lsl": _lsl_sink,
}
