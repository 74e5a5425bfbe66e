"""Source and sink URLs (``streamrec run --source URL --sink URL``) and what they build.

Sources (frames in)::

    osc://HOST:PORT?layout=flat|markers|qtm[&address=/streamrec/frame][&queue=N]
        [&qtm=QTMHOST[:22225]]: with layout=qtm, ask QTM to stream here (its handshake)
    mqtt://[USER@]HOST[:PORT][/TOPIC_FILTER][?payload=auto|json|binary][&qos=0|1|2][&queue=N]
    mqtts://[USER@]HOST[:8883][/TOPIC_FILTER][?ca=FILE][&cert=FILE&key=FILE][&...as mqtt]
    (osc and mqtt also [&max_payload=BYTES]: longer payloads are refused before parsing;
    mqtt also [&connect_timeout=S], default 30: a broker that never answers ends the run)
    file:PATH[?rate=R][&loop=1][&session=NAME][&units=m|cm|mm]
    lsl://NAME[?type=MoCap][&session=NAME][&units=m|cm|mm][&timeout=10]  (pip install pylsl)
    qtm://HOST[:22223][?session=NAME][&connect_timeout=10][&queue=4096]  (pip install qtm-rt)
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
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from streamrec.errors import ConfigError, StreamrecError
from streamrec.limits import (
    BACK_GAP_S,
    MAX_BUNDLE_DEPTH,
    MAX_BUNDLE_ELEMENTS,
    MAX_GAP_S,
    MAX_PAYLOAD_BYTES,
)
from streamrec.live.codecs.osc import DEFAULT_SESSION, LAYOUTS, check_address, check_session
from streamrec.live.fleet import group_problem
from streamrec.live.mqtt_security import PASSWORD_ENV, MqttSecurity
from streamrec.live.sessions import SESSION_RULE
from streamrec.live.sinks.jsonl import SessionJsonlSink
from streamrec.live.sinks.osc import DEFAULT_EVENTS, EVENT_KINDS, SessionOscSink
from streamrec.recording import UNIT_SCALE

__all__ = [
    "SinkUrl",
    "SourceUrl",
    "make_sink",
    "make_source",
    "parse_sink",
    "parse_source",
]

log = logging.getLogger(__name__)

_FLAG = ("0", "1")


@dataclass(frozen=True)
class SourceUrl:
    """A parsed ``--source`` URL: ``scheme`` ``osc``/``mqtt``/``file``; ``path`` is the file
    or the MQTT topic filter; ``options`` the checked query, defaults filled in."""

    url: str
    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    options: Mapping[str, str] = field(default_factory=dict)
    security: MqttSecurity | None = None


@dataclass(frozen=True)
class SinkUrl:
    """A parsed ``--sink`` URL: ``scheme`` ``jsonl``/``osc``/``mqtt``; ``path`` is the JSONL
    file (``-`` for stdout)."""

    url: str
    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    options: Mapping[str, str] = field(default_factory=dict)
    security: MqttSecurity | None = None


#: QTM's OSC port: its base port (22222) + 3.
QTM_OSC_PORT = 22225


def _qtm_address(value: str) -> tuple[str, int] | None:
    host, sep, port = value.rpartition(":")
    if not sep:
        host, port = value, str(QTM_OSC_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host, int(port)


def _positive_int(value: str) -> str | None:
    return None if value.isdigit() and int(value) > 0 else "a positive integer"


def _rate(value: str) -> str | None:
    if value == "fast":
        return None
    try:
        r = float(value)
    except ValueError:
        return "a number >= 0 or 'fast'"
    return None if math.isfinite(r) and r >= 0 else "a number >= 0 or 'fast'"


def _session(value: str) -> str | None:
    try:
        check_session(value)
    except ConfigError:
        return f"a session name ({SESSION_RULE})"
    return None


def _address(value: str) -> str | None:
    try:
        check_address(value)
    except ConfigError:
        return "a literal OSC address like /streamrec/frame"
    return None


def _osc_prefix(value: str) -> str | None:
    return None if value == "" else _address(value)


def _osc_events(value: str) -> str | None:
    kinds = value.split(",")
    if not value or not set(kinds) <= set(EVENT_KINDS):
        return f"a comma-separated list of {', '.join(EVENT_KINDS)}"
    return None


def _mqtt_prefix(value: str) -> str | None:
    levels = value.split("/")
    if not value or any(not lvl or any(c in lvl for c in "+#\0") for lvl in levels):
        return "MQTT topic levels without '+', '#' or empty levels"
    return None


Check = tuple[str, ...] | Callable[[str], str | None] | None


def _seconds(value: str) -> str | None:
    try:
        x = float(value)
    except ValueError:
        return "a number of seconds > 0"
    return None if math.isfinite(x) and x > 0 else "a number of seconds > 0"


_SOURCE_OPTIONS: dict[str, dict[str, Check]] = {
    "osc": {
        "layout": LAYOUTS,
        "address": _address,
        "queue": _positive_int,
        "max_payload": _positive_int,
        "qtm": lambda v: None if _qtm_address(v) else "QTMHOST[:PORT] (QTM's OSC port, 22225)",
        "max_bundle_depth": _positive_int,
        "max_bundle_elements": _positive_int,
    },
    "mqtt": {
        "payload": ("auto", "json", "binary"),
        "qos": ("0", "1", "2"),
        "queue": _positive_int,
        "max_payload": _positive_int,
    },
    "file": {"rate": _rate, "loop": _FLAG, "session": _session, "units": tuple(UNIT_SCALE)},
    "qtm": {"session": _session, "connect_timeout": _seconds, "queue": _positive_int},
    "nats": {
        "payload": ("auto", "json", "binary"),
        "partition": lambda v: None if _partition(v) else "K/N with 0 <= K < N",
        "group": group_problem,
        "partitions": _positive_int,
        "heartbeat": _seconds,
        "timeout": _seconds,
        "window": _seconds,
        "events": lambda v: None if _subject_prefix(v) else "a subject prefix, e.g. streamrec",
        "connect_timeout": _seconds,
        "queue": _positive_int,
        "max_payload": _positive_int,
    },
    "lsl": {
        "type": None,
        "session": _session,
        "units": tuple(UNIT_SCALE),
        "timeout": _seconds,
        "queue": _positive_int,
    },
}


_LOGIN: dict[str, Check] = {"password_env": None, "connect_timeout": _seconds}
_TLS: dict[str, Check] = {"ca": None, "cert": None, "key": None}
_SOURCE_OPTIONS["mqtt"].update(_LOGIN | _TLS)  # (TLS ones refused with a hint: mqtts://)
_SOURCE_OPTIONS["mqtts"] = _SOURCE_OPTIONS["mqtt"]
_SOURCE_DEFAULTS = {
    "osc": {
        "layout": "flat",
        "address": "/streamrec/frame",
        "queue": "4096",
        "max_payload": str(MAX_PAYLOAD_BYTES),
    },
    "mqtt": {"payload": "auto", "qos": "0", "queue": "4096", "max_payload": str(MAX_PAYLOAD_BYTES)},
    "file": {"rate": "1", "loop": "0", "session": DEFAULT_SESSION},
}
_SINK_OPTIONS: dict[str, dict[str, Check]] = {
    "osc": {"prefix": _osc_prefix, "events": _osc_events, "layout": ("compact", "full")},
    "mqtt": {"prefix": _mqtt_prefix},
    "jsonl": {"append": _FLAG},
    "record": {},
}
_SINK_OPTIONS["mqtt"].update(_LOGIN | _TLS)
_SINK_OPTIONS["mqtts"] = _SINK_OPTIONS["mqtt"]
_SINK_DEFAULTS = {
    "osc": {"prefix": "", "events": ",".join(DEFAULT_EVENTS), "layout": "compact"},
    "mqtt": {"prefix": "streamrec"},
    "jsonl": {"append": "0"},
    "record": {},
}
_SOURCE_DEFAULTS["mqtts"] = _SOURCE_DEFAULTS["mqtt"]
_SOURCE_DEFAULTS["lsl"] = {"timeout": "10", "queue": "4096"}
_SOURCE_DEFAULTS["qtm"] = {"connect_timeout": "10", "queue": "4096"}
_SOURCE_DEFAULTS["nats"] = {"payload": "auto", "connect_timeout": "30", "queue": "4096",
                            "max_payload": str(MAX_PAYLOAD_BYTES)}  # fmt: skip
_SINK_OPTIONS["nats"] = {"prefix": None, "connect_timeout": _seconds}
_SINK_DEFAULTS["nats"] = {"prefix": "streamrec"}
_SINK_DEFAULTS["mqtts"] = _SINK_DEFAULTS["mqtt"]
_MQTT = ("mqtt", "mqtts")
_MQTT_PORTS = {"mqtt": 1883, "mqtts": 8883}

_SOURCE_FORMS = (
    "osc://HOST:PORT?layout=flat|markers|qtm, mqtt://HOST:PORT/mocap/+/frame, lsl://NAME, "
    "qtm://HOST, nats://HOST/mocap.*.frame or file:PATH?rate=1"
)
_SINK_FORMS = (
    "jsonl:-, jsonl:PATH, record:PATH.npz, osc://HOST:PORT, mqtt://HOST:PORT or nats://HOST"
)


def _options(
    role: str, url: str, scheme: str, query: str, table: dict[str, Check], defaults: dict[str, str]
) -> dict[str, str]:
    options = dict(defaults)
    # '+' is a character here (MQTT topics), not a form-encoded space
    for key, values in parse_qs(query.replace("+", "%2B"), keep_blank_values=True).items():
        if key not in table:
            known = ", ".join(table) or "none"
            raise ConfigError(
                f"{role} URL {url!r}: unknown option {key!r} for {scheme}: (known: {known})"
            )
        if len(values) != 1:
            raise ConfigError(f"{role} URL {url!r}: option {key!r} given {len(values)} times")
        value, check = values[0], table[key]
        if isinstance(check, tuple):
            if value not in check:
                raise ConfigError(
                    f"{role} URL {url!r}: {key}={value!r} is not one of {', '.join(check)}"
                )
        elif check is not None and (expected := check(value)) is not None:
            raise ConfigError(f"{role} URL {url!r}: {key}={value!r} is not {expected}")
        options[key] = value
    return options


def _host_port(role: str, url: str, default_port: int | None, allow_zero: bool) -> tuple[str, int]:
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if not parts.hostname:
        raise ConfigError(f"{role} URL {url!r}: no host (e.g. {scheme}://127.0.0.1:9000)")
    lowest = 0 if allow_zero else 1
    try:
        port = parts.port
    except ValueError:
        port_text = parts.netloc.rpartition(":")[2]
        raise ConfigError(
            f"{role} URL {url!r}: port {port_text!r} is not a number in {lowest}..65535"
        ) from None
    if port is None:
        if default_port is None:
            raise ConfigError(f"{role} URL {url!r}: needs a port ({scheme}://HOST:PORT)")
        port = default_port
    if port < lowest:
        raise ConfigError(f"{role} URL {url!r}: port {port} is not a number in {lowest}..65535")
    return parts.hostname, port


def _file_path(role: str, url: str, scheme: str) -> tuple[str, str]:
    """``PATH`` and the query of ``scheme:PATH[?query]`` (``scheme:///abs`` too)."""
    rest = url[len(scheme) + 1 :]
    path, _, query = rest.partition("?")
    if path.startswith("//"):
        host, _, tail = path[2:].partition("/")
        if host not in ("", "localhost"):
            relative = f"{host}/{tail}" if tail else host
            raise ConfigError(
                f"{role} URL {url!r}: {host!r} would be a host; write {scheme}:{relative} for a "
                f"relative path or {scheme}:///ABSOLUTE/PATH"
            )
        path = "/" + tail
    if not path:
        example = "take.csv" if scheme == "file" else "events.jsonl"
        raise ConfigError(f"{role} URL {url!r}: no file (e.g. {scheme}:{example})")
    return path, query


def parse_source(url: str) -> SourceUrl:
    """Check a ``--source`` URL; :class:`ConfigError` says which part is wrong."""
    role = "source"
    scheme = url.partition(":")[0].lower() if ":" in url else ""
    if scheme == "file":
        path, query = _file_path(role, url, "file")
        options = _options(
            role, url, scheme, query, _SOURCE_OPTIONS[scheme], _SOURCE_DEFAULTS[scheme]
        )
        return SourceUrl(url, scheme, path=path, options=options)
    if scheme == "lsl":
        rest = url[len("lsl:") :].removeprefix("//")
        name, _, query = rest.partition("?")
        options = _options(
            role, url, scheme, query, _SOURCE_OPTIONS["lsl"], _SOURCE_DEFAULTS["lsl"]
        )
        if not unquote(name) and "type" not in options:
            raise ConfigError(f"{role} URL {url!r}: name the stream (lsl://NAME) or give ?type=")
        return SourceUrl(url, scheme, path=unquote(name), options=options)
    if scheme == "nats":
        servers, subject, query = _nats_parts(role, url)
        options = _options(
            role, url, scheme, query, _SOURCE_OPTIONS["nats"], _SOURCE_DEFAULTS["nats"]
        )
        return SourceUrl(url, scheme, servers[0], 0, subject or "mocap.*.frame", options)
    if scheme == "qtm":
        parts = urlsplit(url)
        options = _options(
            role, url, scheme, parts.query, _SOURCE_OPTIONS["qtm"], _SOURCE_DEFAULTS["qtm"]
        )
        if parts.path not in ("", "/"):
            raise ConfigError(f"{role} URL {url!r}: a QTM URL has no path {parts.path!r}")
        host, port = _host_port(role, url, 22223, allow_zero=False)
        return SourceUrl(url, scheme, host, port, options=options)
    if scheme not in ("osc", *_MQTT):
        raise ConfigError(
            f"{role} URL {url!r}: unknown scheme {scheme or '(none)'!r}; use {_SOURCE_FORMS}"
        )
    user = password = None
    if scheme in _MQTT:
        url, user, password = _mqtt_login(role, url)
    # '#' is MQTT's multi-level wildcard here, not the start of a URL fragment
    parts = urlsplit(url.replace("#", "%23") if scheme in _MQTT else url)
    options = _options(
        role, url, scheme, parts.query, _SOURCE_OPTIONS[scheme], _SOURCE_DEFAULTS[scheme]
    )
    if scheme == "osc":
        host, port = _host_port(role, url, None, allow_zero=True)
        if parts.path not in ("", "/"):
            raise ConfigError(
                f"{role} URL {url!r}: an OSC URL has no path {parts.path!r}; use "
                "?address=/streamrec/frame for the frame address"
            )
        if options["layout"] == "qtm" and "address=" in parts.query:
            raise ConfigError(f"{role} URL {url!r}: the qtm layout has fixed /qtm/... addresses")
        if "qtm" in options and options["layout"] != "qtm":
            raise ConfigError(f"{role} URL {url!r}: qtm= (the QTM handshake) needs layout=qtm")
        return SourceUrl(url, scheme, host, port, options=options)
    host, port = _host_port(role, url, _MQTT_PORTS[scheme], allow_zero=False)
    topic = unquote(parts.path[1:] if parts.path.startswith("/") else parts.path)
    topic = topic or "mocap/+/frame"
    problem = _topic_filter_problem(topic)
    if problem:
        raise ConfigError(f"{role} URL {url!r}: topic filter {topic!r}: {problem}")
    security = _security(role, url, scheme, user, password, options)
    return SourceUrl(url, scheme, host, port, topic, options, security)


def _subject_prefix(value: str) -> bool:
    return bool(value) and all(t and t not in ("*", ">") for t in value.split("."))


def _partition(value: str) -> tuple[int, int] | None:
    """``(K, N)`` of ``"K/N"`` with ``0 <= K < N``, else None."""
    k, _, n = value.partition("/")
    if not (k.isdigit() and n.isdigit()) or not 0 <= int(k) < int(n):
        return None
    return int(k), int(n)


def _nats_parts(role: str, url: str) -> tuple[list[str], str, str]:
    """``(servers as nats://HOST:PORT, subject, query)`` of ``nats://H[:P][,H2[:P2]]/S?Q``."""
    rest = url[len("nats://") :] if url.lower().startswith("nats://") else ""
    netloc, _, tail = rest.partition("/")
    if "?" in netloc:
        netloc, _, q = netloc.partition("?")
        tail = "?" + q
    subject, _, query = tail.partition("?")
    servers = []
    for item in netloc.split(","):
        host, _, port = item.rpartition(":") if ":" in item else (item, "", "4222")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(
                f"{role} URL {url!r}: servers are HOST[:PORT] separated by commas, got {item!r}"
            )
        servers.append(f"nats://{host}:{port}")
    return servers, unquote(subject), query


def _mqtt_login(role: str, url: str) -> tuple[str, str | None, str | None]:
    """``(url with its password hidden, user, password)`` of ``mqtt://USER[:PASS]@HOST``."""
    parts = urlsplit(url.replace("#", "%23"))
    if "@" not in parts.netloc:
        return url, None, None
    userinfo, _, hostport = parts.netloc.rpartition("@")
    user, sep, password = userinfo.partition(":")
    if not user:
        raise ConfigError(f"{role} URL: no user name before '@' (mqtt://USER@HOST)")
    shown = f"{user}:***@{hostport}" if sep else f"{user}@{hostport}"
    shown_url = url.replace(parts.netloc, shown, 1)
    if sep:
        log.warning(
            "%s URL %s: a password in a URL is visible to every user of this machine (ps); "
            "set %s (or ?password_env=NAME) instead",
            role,
            shown_url,
            PASSWORD_ENV,
        )
    return shown_url, unquote(user), unquote(password) if sep else None


def _security(
    role: str, url: str, scheme: str, user: str | None, password: str | None,
    options: dict[str, str],
) -> MqttSecurity:  # fmt: skip
    """The login and TLS settings; their options leave ``options``."""
    env = options.pop("password_env", None)
    tls = {k: options.pop(k) for k in ("ca", "cert", "key") if k in options}
    try:
        return MqttSecurity.from_env(user, password, env, tls=scheme == "mqtts", **tls)
    except ConfigError as exc:
        raise ConfigError(f"{role} URL {url!r}: {exc}") from None


def _topic_filter_problem(topic: str) -> str | None:
    levels = topic.split("/")
    for i, level in enumerate(levels):
        if "#" in level and (level != "#" or i != len(levels) - 1):
            return "'#' must be a whole level, the last one"
        if "+" in level and level != "+":
            return "'+' must be a whole level"
        if "\0" in level:
            return "NUL in a topic"
    return None


def parse_sink(url: str) -> SinkUrl:
    """Check a ``--sink`` URL; :class:`ConfigError` says which part is wrong."""
    role = "sink"
    scheme = url.partition(":")[0].lower() if ":" in url else ""
    if scheme in ("jsonl", "record"):
        path, query = _file_path(role, url, scheme)
        options = _options(role, url, scheme, query, _SINK_OPTIONS[scheme], _SINK_DEFAULTS[scheme])
        if scheme == "record" and Path(path).suffix.lower() not in (".npz", ".csv"):
            raise ConfigError(f"{role} URL {url!r}: record:PATH must end in .npz or .csv")
        return SinkUrl(url, scheme, path=path, options=options)
    if scheme == "nats":
        servers, subject, query = _nats_parts(role, url)
        if subject:
            raise ConfigError(f"{role} URL {url!r}: a nats sink URL has no path; use ?prefix=...")
        options = _options(role, url, scheme, query, _SINK_OPTIONS["nats"], _SINK_DEFAULTS["nats"])
        return SinkUrl(url, scheme, servers[0], 0, options=options)
    if scheme not in ("osc", *_MQTT):
        raise ConfigError(
            f"{role} URL {url!r}: unknown scheme {scheme or '(none)'!r}; use {_SINK_FORMS}"
        )
    user = password = None
    if scheme in _MQTT:
        url, user, password = _mqtt_login(role, url)
    parts = urlsplit(url)
    options = _options(
        role, url, scheme, parts.query, _SINK_OPTIONS[scheme], _SINK_DEFAULTS[scheme]
    )
    if parts.path not in ("", "/"):
        raise ConfigError(
            f"{role} URL {url!r}: a {scheme} sink URL has no path {parts.path!r}; use ?prefix=..."
        )
    if scheme == "osc":
        host, port = _host_port(role, url, None, allow_zero=False)
        return SinkUrl(url, scheme, host, port, options=options)
    host, port = _host_port(role, url, _MQTT_PORTS[scheme], allow_zero=False)
    security = _security(role, url, scheme, user, password, options)
    return SinkUrl(url, scheme, host, port, options=options, security=security)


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
    o = spec.options
    try:
        if spec.scheme == "osc":
            from streamrec.live.sources.osc import OscSource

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
                qtm=_qtm_address(o["qtm"]) if "qtm" in o else None,
                max_bundle_depth=int(o.get("max_bundle_depth", MAX_BUNDLE_DEPTH)),
                max_bundle_elements=int(o.get("max_bundle_elements", MAX_BUNDLE_ELEMENTS)),
            )
        if spec.scheme in _MQTT:
            from streamrec.live.sources.mqtt import MqttSource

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
        if spec.scheme == "nats":
            from streamrec.live.sources.nats import NatsSource

            servers, _, _ = _nats_parts("source", spec.url)
            return NatsSource(
                markers,
                servers,
                spec.path,
                o["payload"],
                int(o["queue"]),
                partition=_partition(o["partition"]) if "partition" in o else None,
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
        if spec.scheme == "qtm":
            from streamrec.live.sources.qtm import QtmSource

            return QtmSource(
                markers,
                spec.host,
                spec.port,
                session=o.get("session"),
                connect_timeout=float(o["connect_timeout"]),
                queue_size=int(o["queue"]),
                max_gap=max_gap,
                back_gap=back_gap,
            )
        if spec.scheme == "lsl":
            from streamrec.live.sources.lsl import LslSource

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
        from streamrec.formats import read_recording
        from streamrec.live.sources.replay import ReplaySource

        rate = None if o["rate"] in ("fast", "0") or float(o["rate"]) == 0 else float(o["rate"])
        recording = read_recording(spec.path, units=o.get("units"))
        return ReplaySource(recording, rate, o["session"], o["loop"] == "1", markers=markers)
    except StreamrecError as exc:
        raise type(exc)(f"source {spec.url!r}: {exc}") from exc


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
    o = spec.options
    if spec.scheme == "record":
        from streamrec.live.sinks.record import RecordSink

        if markers is None or fps is None:
            raise ConfigError(f"sink URL {spec.url!r}: a record sink needs the model's markers")
        return RecordSink(spec.path, markers, fps)
    if spec.scheme == "jsonl":
        return SessionJsonlSink(spec.path, append=o["append"] == "1", symbol_names=symbol_names)
    if spec.scheme == "osc":
        return SessionOscSink(
            spec.host,
            spec.port,
            o["prefix"],
            symbol_names=symbol_names,
            layout=o["layout"],
            events=tuple(o["events"].split(",")),
            label_ids=label_ids,
        )
    if spec.scheme == "nats":
        from streamrec.live.sinks.nats import NatsSink

        servers, _, _ = _nats_parts("sink", spec.url)
        return NatsSink(
            servers,
            o["prefix"],
            symbol_names=symbol_names,
            connect_timeout=float(o.get("connect_timeout", 30.0)),
        )
    from streamrec.live.sinks.mqtt import MqttSink

    try:
        return MqttSink(
            spec.host,
            spec.port,
            topic_prefix=o["prefix"],
            symbol_names=symbol_names,
            security=spec.security,
            connect_timeout=float(o.get("connect_timeout", 30.0)),
        )
    except StreamrecError as exc:
        raise type(exc)(f"sink {spec.url!r}: {exc}") from exc
