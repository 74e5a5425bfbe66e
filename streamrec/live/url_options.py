"""The options of source and sink URLs: each scheme's option table (their checks) and
defaults, and :func:`checked_options`, which checks a URL's query against them.

:func:`~streamrec.live.url_parsing.parse_source` and
:func:`~streamrec.live.url_parsing.parse_sink` use them; the URLs themselves are described in
:mod:`streamrec.live.urls`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from urllib.parse import parse_qs

from streamrec.errors import ConfigError
from streamrec.limits import MAX_PAYLOAD_BYTES
from streamrec.live.codecs.osc import DEFAULT_SESSION, LAYOUTS, check_address, check_session
from streamrec.live.fleet import group_problem
from streamrec.live.sessions import SESSION_RULE
from streamrec.live.sinks.base import EVENT_KINDS
from streamrec.recording import UNIT_SCALE

_FLAG = ("0", "1")

#: QTM's OSC port: its base port (22222) + 3.
QTM_OSC_PORT = 22225


def qtm_address(value: str) -> tuple[str, int] | None:
    host, sep, port = value.rpartition(":")
    if not sep:
        host, port = value, str(QTM_OSC_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host, int(port)


def _port(value: str) -> str | None:
    return None if value.isdigit() and 0 < int(value) < 65536 else "a port, 1-65535"


def _ipv4(value: str) -> bool:
    parts = value.split(".")
    return len(parts) == 4 and all(p.isdigit() and int(p) < 256 for p in parts)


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


def _events(value: str) -> str | None:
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


SOURCE_OPTIONS: dict[str, dict[str, Check]] = {
    "osc": {
        "layout": LAYOUTS,
        "address": _address,
        "queue": _positive_int,
        "max_payload": _positive_int,
        "qtm": lambda v: None if qtm_address(v) else "QTMHOST[:PORT] (QTM's OSC port, 22225)",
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
    "qtm": {
        "session": _session,
        "connect_timeout": _seconds,
        "queue": _positive_int,
        "reconnect": _FLAG,
    },
    "nats": {
        "payload": ("auto", "json", "binary"),
        "partition": lambda v: None if partition_of(v) else "K/N with 0 <= K < N",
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
SOURCE_OPTIONS["mqtt"].update(_LOGIN | _TLS)  # (TLS ones refused with a hint: mqtts://)
SOURCE_OPTIONS["mqtts"] = SOURCE_OPTIONS["mqtt"]
SOURCE_DEFAULTS = {
    "osc": {
        "layout": "flat",
        "address": "/streamrec/frame",
        "queue": "4096",
        "max_payload": str(MAX_PAYLOAD_BYTES),
    },
    "mqtt": {"payload": "auto", "qos": "0", "queue": "4096", "max_payload": str(MAX_PAYLOAD_BYTES)},
    "file": {"rate": "1", "loop": "0", "session": DEFAULT_SESSION},
}
SINK_OPTIONS: dict[str, dict[str, Check]] = {
    "osc": {"prefix": _osc_prefix, "events": _events, "layout": ("compact", "full", "wekinator")},
    "mqtt": {"prefix": _mqtt_prefix, "events": _events},
    "jsonl": {"append": _FLAG, "events": _events},
    "record": {},
}
SINK_OPTIONS["mqtt"].update(_LOGIN | _TLS)
SINK_OPTIONS["mqtts"] = SINK_OPTIONS["mqtt"]
SINK_DEFAULTS = {
    "osc": {"prefix": "", "layout": "compact"},  # (events: by layout, in make_sink)
    "mqtt": {"prefix": "streamrec"},
    "jsonl": {"append": "0"},
    "record": {},
}
SOURCE_DEFAULTS["mqtts"] = SOURCE_DEFAULTS["mqtt"]
SOURCE_DEFAULTS["lsl"] = {"timeout": "10", "queue": "4096"}
SOURCE_DEFAULTS["qtm"] = {"connect_timeout": "10", "queue": "4096", "reconnect": "1"}
SOURCE_OPTIONS["natnet"] = {
    "multicast": lambda v: None if v == "off" or _ipv4(v) else "an IPv4 group or off (unicast)",
    "data_port": _port,
    "local": lambda v: None if _ipv4(v) else "this host's IPv4 address",
    "session": _session,
    "units": tuple(UNIT_SCALE),
    "connect_timeout": _seconds,
    "queue": _positive_int,
}
SOURCE_DEFAULTS["natnet"] = {"multicast": "239.255.42.99", "data_port": "1511",
                              "local": "0.0.0.0", "units": "m", "connect_timeout": "10",
                              "queue": "4096"}  # fmt: skip
SOURCE_DEFAULTS["nats"] = {"payload": "auto", "connect_timeout": "30", "queue": "4096",
                            "max_payload": str(MAX_PAYLOAD_BYTES)}  # fmt: skip
SINK_OPTIONS["nats"] = {"prefix": None, "connect_timeout": _seconds, "events": _events}
SINK_DEFAULTS["nats"] = {"prefix": "streamrec"}
SINK_DEFAULTS["mqtts"] = SINK_DEFAULTS["mqtt"]
SINK_OPTIONS["lsl"] = {"type": None, "source_id": None, "events": _events}
SINK_DEFAULTS["lsl"] = {"type": "Markers"}


def _subject_prefix(value: str) -> bool:
    return bool(value) and all(t and t not in ("*", ">") for t in value.split("."))


def partition_of(value: str) -> tuple[int, int] | None:
    """``(K, N)`` of ``"K/N"`` with ``0 <= K < N``, else None."""
    k, _, n = value.partition("/")
    if not (k.isdigit() and n.isdigit()) or not 0 <= int(k) < int(n):
        return None
    return int(k), int(n)


def checked_options(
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
