"""MQTT logins and TLS, against a real Mosquitto with a password file and certificates
made by the test (``mqtt_broker.SecureBroker``)."""

# ruff: noqa: F811  (pytest fixtures imported from mqtt_broker shadow their names)

from __future__ import annotations

import asyncio
import json
import logging
import ssl
import uuid

import aiomqtt
import numpy as np
import pytest
from mqtt_broker import SecureBroker, secure_broker  # noqa: F401

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Detection, Frame
from streamrec.live.codecs.frames import encode_json_frame
from streamrec.live.mqtt_security import PASSWORD_ENV
from streamrec.live.urls import make_sink, make_source, parse_sink, parse_source

MARKERS = ("a", "b")
FAST = {"reconnect_interval": 0.05, "max_reconnect_interval": 0.2}


def topic() -> str:
    return f"sec-{uuid.uuid4().hex[:8]}"


def tls_context(b: SecureBroker, client_cert: bool = False) -> ssl.SSLContext:
    ctx = ssl.create_default_context(cafile=str(b.ca))
    if client_cert:
        ctx.load_cert_chain(str(b.dir / "client.crt"), str(b.dir / "client.key"))
    return ctx


async def receive_one(url: str, publisher: dict[str, object], port: int) -> Frame:
    """Start the source of ``url`` (topic ``PREFIX/+/frame``), publish one frame to
    ``PREFIX/p1/frame`` with ``publisher``'s login, take it."""
    prefix = url.split("/+/frame")[0].rsplit("/", 1)[1]
    source = make_source(url, MARKERS)
    frame = Frame("p1", 1.5, np.arange(6.0).reshape(2, 3))
    async with source:
        await source.wait_connected(5.0)
        async with aiomqtt.Client("127.0.0.1", port, **publisher) as pub:  # type: ignore[arg-type]
            await pub.publish(f"{prefix}/p1/frame", encode_json_frame(frame, MARKERS), qos=1)
        async with asyncio.timeout(5):
            return await anext(aiter(source))


async def read_all(url: str) -> None:
    """Read the source of ``url`` until its stream ends (or 10 s pass)."""
    source = make_source(url, MARKERS)
    async with source:
        async with asyncio.timeout(10):
            async for _ in source:
                pass


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_login_with_the_password_from_the_environment(
    secure_broker: SecureBroker,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    b = secure_broker
    monkeypatch.setenv(PASSWORD_ENV, b.PASSWORD)
    t = topic()
    url = f"mqtt://{b.USER}@127.0.0.1:{b.login_port}/{t}/+/frame"
    login = {"username": b.USER, "password": b.PASSWORD}
    got = run(receive_one(url, login, b.login_port))
    assert got.session == "p1" and got.time == 1.5


def test_password_env_names_another_variable(
    secure_broker: SecureBroker,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    b = secure_broker
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    monkeypatch.setenv("MY_BROKER_PW", b.PASSWORD)
    t = topic()
    url = f"mqtt://{b.USER}@127.0.0.1:{b.login_port}/{t}/+/frame?password_env=MY_BROKER_PW"
    got = run(receive_one(url, {"username": b.USER, "password": b.PASSWORD}, b.login_port))
    assert got.time == 1.5
    monkeypatch.delenv("MY_BROKER_PW")
    with pytest.raises(ConfigError, match="MY_BROKER_PW: the environment variable is not set"):
        parse_source(url)


def test_a_password_in_the_url_works_is_hidden_and_warned_about(
    secure_broker: SecureBroker,
    caplog: pytest.LogCaptureFixture,
) -> None:
    b = secure_broker
    t = topic()
    url = f"mqtt://{b.USER}:{b.PASSWORD}@127.0.0.1:{b.login_port}/{t}/+/frame"
    with caplog.at_level(logging.WARNING):
        spec = parse_source(url)
    assert b.PASSWORD not in spec.url and b.PASSWORD not in repr(spec)
    assert "***" in spec.url and "visible to every user" in caplog.text
    assert b.PASSWORD not in caplog.text
    got = run(receive_one(url, {"username": b.USER, "password": b.PASSWORD}, b.login_port))
    assert got.time == 1.5


@pytest.mark.parametrize("login", ["", "alice:wrong@", "nobody:x@"])
def test_a_refused_login_ends_the_source_with_a_clear_error(
    secure_broker: SecureBroker,
    login: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """It used to connect anonymously (the credentials silently dropped) and, refused,
    retried for ever."""
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    b = secure_broker

    with pytest.raises(SourceError, match="refused the login"):
        run(read_all(f"mqtt://{login}127.0.0.1:{b.login_port}/{topic()}/+/frame"))


def test_mqtts_sink_publishes_over_tls_with_the_test_ca(secure_broker: SecureBroker) -> None:
    b = secure_broker
    prefix = topic()
    url = f"mqtts://{b.USER}:{b.PASSWORD}@127.0.0.1:{b.tls_port}?ca={b.ca}&prefix={prefix}"
    event = Detection("squat", "body", 1.0, 2.0, 0.1, 2.3)

    async def main() -> dict[str, object]:
        async with aiomqtt.Client(
            "127.0.0.1", b.tls_port, username=b.USER, password=b.PASSWORD,
            tls_context=tls_context(b),
        ) as sub:  # fmt: skip
            await sub.subscribe(f"{prefix}/+/motion", qos=1)
            sink = make_sink(url)
            async with sink:
                await sink.send(event, session="p1")
                await sink.flush(5.0)
            async with asyncio.timeout(5):
                msg = await anext(aiter(sub.messages))
            return json.loads(bytes(msg.payload))  # type: ignore[arg-type]

    got = run(main())
    assert got["label"] == "squat" and got["start"] == 1.0


def test_mqtts_with_a_client_certificate(secure_broker: SecureBroker) -> None:
    b = secure_broker
    t = topic()
    cert, key = b.dir / "client.crt", b.dir / "client.key"
    url = f"mqtts://127.0.0.1:{b.mtls_port}/{t}/+/frame?ca={b.ca}&cert={cert}&key={key}"
    got = run(receive_one(url, {"tls_context": tls_context(b, client_cert=True)}, b.mtls_port))
    assert got.time == 1.5


def test_a_certificate_that_does_not_verify_ends_the_source(secure_broker: SecureBroker) -> None:
    """Without ``ca=`` the system CAs do not know the test's CA."""
    b = secure_broker

    with pytest.raises(SourceError, match="certificate does not verify"):
        run(read_all(f"mqtts://alice@127.0.0.1:{b.tls_port}/{topic()}/+/frame"))


@pytest.mark.parametrize(
    ("scheme", "port", "message"),
    [
        ("mqtt", "tls_port", "speaks TLS, not plain MQTT: use mqtts://"),
        ("mqtts", "login_port", "speaks plain MQTT, not TLS: use mqtt://"),
        ("mqtts", "mtls_port", "the broker wants a client certificate"),
    ],
)
def test_a_tls_mismatch_is_named_at_once(
    secure_broker: SecureBroker, scheme: str, port: str, message: str
) -> None:
    """A plain client at a TLS port, a TLS client at a plain one, a TLS client without the
    certificate the broker wants: each named within a second or two, not after the
    connect_timeout of a broker that never answers."""
    import time

    b = secure_broker
    ca = f"?ca={b.ca}" if scheme == "mqtts" else ""
    url = f"{scheme}://127.0.0.1:{getattr(b, port)}/{topic()}/+/frame{ca}"
    t0 = time.monotonic()
    with pytest.raises(SourceError, match=message):
        run(read_all(url))
    assert time.monotonic() - t0 < 3.0


def test_security_options_are_checked(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="TLS options: use mqtts://"):
        parse_source(f"mqtt://h/t/+/f?ca={tmp_path}")
    with pytest.raises(ConfigError, match="does not exist"):
        parse_sink(f"mqtts://h?ca={tmp_path / 'no.crt'}")
    with pytest.raises(ConfigError, match="needs its certificate"):
        (tmp_path / "k").write_text("x")
        parse_sink(f"mqtts://h?key={tmp_path / 'k'}")
    bad = tmp_path / "bad.crt"
    bad.write_text("not a certificate")
    with pytest.raises(ConfigError, match="MQTT TLS files"):
        parse_sink(f"mqtts://h?ca={bad}")
    with pytest.raises(ConfigError, match="password_env needs a user name"):
        parse_source("mqtt://h?password_env=X")
    assert parse_sink("mqtts://h").port == 8883 and parse_source("mqtt://u@h").port == 1883
