"""Parsing ``--source`` and ``--sink`` URLs: :func:`parse_source` and :func:`parse_sink`
check a URL (its scheme, host, port, path and options) into a :class:`SourceUrl` or
:class:`SinkUrl`; the URLs are described in :mod:`streamrec.live.urls`.

A bad URL raises :class:`~streamrec.errors.ConfigError` naming the URL and the part of it
that is wrong.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlsplit

from streamrec.errors import ConfigError
from streamrec.live.mqtt_security import PASSWORD_ENV, MqttSecurity
from streamrec.live.url_options import (
    SINK_DEFAULTS,
    SINK_OPTIONS,
    SOURCE_DEFAULTS,
    SOURCE_OPTIONS,
    checked_options,
)

# the logger of streamrec.live.urls, where these parsers were written first: its name stays
log = logging.getLogger("streamrec.live.urls")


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
    #: a NATS URL's servers, as ``nats://HOST:PORT``
    servers: tuple[str, ...] = ()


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
    #: a NATS URL's servers, as ``nats://HOST:PORT``
    servers: tuple[str, ...] = ()


MQTT_SCHEMES = ("mqtt", "mqtts")
_MQTT_PORTS = {"mqtt": 1883, "mqtts": 8883}

_SOURCE_FORMS = (
    "osc://HOST:PORT?layout=flat|markers|qtm|kinectv2osc|osceleton, "
    "mqtt://HOST:PORT/mocap/+/frame, lsl://NAME, "
    "qtm://HOST, natnet://HOST, nats://HOST/mocap.*.frame or file:PATH?rate=1"
)
_SINK_FORMS = (
    "jsonl:-, jsonl:PATH, record:PATH.npz, osc://HOST:PORT, mqtt://HOST:PORT, nats://HOST "
    "or lsl:NAME"
)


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


def parse_source(url: str, role: str = "source") -> SourceUrl:
    """Check a ``--source`` URL; :class:`ConfigError` says which part is wrong (naming it
    the ``role`` URL: ``tools/replay --to`` reads the same URLs)."""
    scheme = url.partition(":")[0].lower() if ":" in url else ""
    parse = SOURCE_PARSERS.get(scheme)
    if parse is None:
        raise ConfigError(
            f"{role} URL {url!r}: unknown scheme {scheme or '(none)'!r}; use {_SOURCE_FORMS}"
        )
    return parse(role, url, scheme)


def _source_options(role: str, url: str, scheme: str, query: str) -> dict[str, str]:
    return checked_options(role, url, scheme, query, SOURCE_OPTIONS[scheme],
                           SOURCE_DEFAULTS[scheme])  # fmt: skip


def _file_source(role: str, url: str, scheme: str) -> SourceUrl:
    path, query = _file_path(role, url, scheme)
    return SourceUrl(url, scheme, path=path, options=_source_options(role, url, scheme, query))


def _lsl_source(role: str, url: str, scheme: str) -> SourceUrl:
    rest = url[len("lsl:") :].removeprefix("//")
    name, _, query = rest.partition("?")
    options = _source_options(role, url, scheme, query)
    if not unquote(name) and "type" not in options:
        raise ConfigError(f"{role} URL {url!r}: name the stream (lsl://NAME) or give ?type=")
    return SourceUrl(url, scheme, path=unquote(name), options=options)


def _nats_source(role: str, url: str, scheme: str) -> SourceUrl:
    servers, subject, query = _nats_parts(role, url)
    options = _source_options(role, url, scheme, query)
    return SourceUrl(
        url, scheme, servers[0], 0, subject or "mocap.*.frame", options, servers=tuple(servers)
    )


def _host_source(role: str, url: str, scheme: str) -> SourceUrl:
    """A system's own protocol on a host (``qtm://``, ``natnet://``): host, port, options."""
    parts = urlsplit(url)
    options = _source_options(role, url, scheme, parts.query)
    if parts.path not in ("", "/"):
        raise ConfigError(f"{role} URL {url!r}: a {scheme} URL has no path {parts.path!r}")
    host, port = _host_port(role, url, _HOST_PORTS[scheme], allow_zero=False)
    return SourceUrl(url, scheme, host, port, options=options)


def _osc_source(role: str, url: str, scheme: str) -> SourceUrl:
    parts = urlsplit(url)
    options = _source_options(role, url, scheme, parts.query)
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


def _mqtt_source(role: str, url: str, scheme: str) -> SourceUrl:
    url, user, password = _mqtt_login(role, url)
    # '#' is MQTT's multi-level wildcard here, not the start of a URL fragment
    parts = urlsplit(url.replace("#", "%23"))
    options = _source_options(role, url, scheme, parts.query)
    host, port = _host_port(role, url, _MQTT_PORTS[scheme], allow_zero=False)
    topic = unquote(parts.path[1:] if parts.path.startswith("/") else parts.path)
    topic = topic or "mocap/+/frame"
    problem = _topic_filter_problem(topic)
    if problem:
        raise ConfigError(f"{role} URL {url!r}: topic filter {topic!r}: {problem}")
    security = _security(role, url, scheme, user, password, options)
    return SourceUrl(url, scheme, host, port, topic, options, security)


_HOST_PORTS = {"qtm": 22223, "natnet": 1510}
#: scheme -> its parser: ``(role, url, scheme) -> SourceUrl`` (the options each checks are
#: :data:`~streamrec.live.url_options.SOURCE_OPTIONS`; what each builds, ``urls.make_source``)
SOURCE_PARSERS: dict[str, Callable[[str, str, str], SourceUrl]] = {
    "osc": _osc_source,
    "mqtt": _mqtt_source,
    "mqtts": _mqtt_source,
    "nats": _nats_source,
    "qtm": _host_source,
    "natnet": _host_source,
    "lsl": _lsl_source,
    "file": _file_source,
}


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
    parse = SINK_PARSERS.get(scheme)
    if parse is None:
        raise ConfigError(
            f"{role} URL {url!r}: unknown scheme {scheme or '(none)'!r}; use {_SINK_FORMS}"
        )
    return parse(role, url, scheme)


def _sink_options(role: str, url: str, scheme: str, query: str) -> dict[str, str]:
    return checked_options(role, url, scheme, query, SINK_OPTIONS[scheme], SINK_DEFAULTS[scheme])


def _file_sink(role: str, url: str, scheme: str) -> SinkUrl:
    path, query = _file_path(role, url, scheme)
    options = _sink_options(role, url, scheme, query)
    if scheme == "record" and Path(path).suffix.lower() not in (".npz", ".csv"):
        raise ConfigError(f"{role} URL {url!r}: record:PATH must end in .npz or .csv")
    return SinkUrl(url, scheme, path=path, options=options)


def _lsl_sink(role: str, url: str, scheme: str) -> SinkUrl:
    name, _, query = url[len("lsl:") :].removeprefix("//").partition("?")
    options = _sink_options(role, url, scheme, query)
    if not unquote(name):
        raise ConfigError(f"{role} URL {url!r}: name the marker stream (lsl:NAME)")
    return SinkUrl(url, scheme, path=unquote(name), options=options)


def _nats_sink(role: str, url: str, scheme: str) -> SinkUrl:
    servers, subject, query = _nats_parts(role, url)
    if subject:
        raise ConfigError(f"{role} URL {url!r}: a nats sink URL has no path; use ?prefix=...")
    options = _sink_options(role, url, scheme, query)
    return SinkUrl(url, scheme, servers[0], 0, options=options, servers=tuple(servers))


def _network_sink(role: str, url: str, scheme: str) -> SinkUrl:
    """``osc://HOST:PORT`` or ``mqtt[s]://[USER@]HOST[:PORT]``: no path, options."""
    user = password = None
    if scheme in MQTT_SCHEMES:
        url, user, password = _mqtt_login(role, url)
    parts = urlsplit(url)
    options = _sink_options(role, url, scheme, parts.query)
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


#: scheme -> its parser: ``(role, url, scheme) -> SinkUrl`` (options:
#: :data:`~streamrec.live.url_options.SINK_OPTIONS`; built by ``urls.make_sink``)
SINK_PARSERS: dict[str, Callable[[str, str, str], SinkUrl]] = {
    "jsonl": _file_sink,
    "record": _file_sink,
    "osc": _network_sink,
    "mqtt": _network_sink,
    "mqtts": _network_sink,
    "nats": _nats_sink,
    "lsl": _lsl_sink,
}
