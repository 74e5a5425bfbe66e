"""Credentials and TLS for MQTT connections (sources and sinks alike).

``mqtt://USER@HOST`` logs in as ``USER`` with the password from the environment variable
``STREAMREC_MQTT_PASSWORD`` (or the one ``?password_env=NAME`` names); a password written
in the URL (``mqtt://USER:PASS@HOST``) works too but is visible to every user of the
machine (``ps``), so it is logged as a warning. ``mqtts://HOST`` (port 8883) verifies the
broker's certificate against the system's CAs, or ``?ca=FILE``; ``?cert=FILE&key=FILE``
presents a client certificate. A broker that refuses the credentials or a certificate
that does not verify ends the source / sink with a clear error instead of retrying.
"""

from __future__ import annotations

import os
import ssl
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from streamrec.errors import ConfigError

__all__ = ["PASSWORD_ENV", "MqttSecurity", "fatal_connect_error"]

#: Where the password of ``mqtt://USER@HOST`` comes from unless ``password_env`` says.
PASSWORD_ENV = "STREAMREC_MQTT_PASSWORD"


@dataclass(frozen=True)
class MqttSecurity:
    """Login and TLS settings; :meth:`client_options` gives ``aiomqtt.Client``'s."""

    username: str | None = None
    password: str | None = field(default=None, repr=False)
    tls: bool = False
    ca: str | None = None
    cert: str | None = None
    key: str | None = None

    def __post_init__(self) -> None:
        if self.password is not None and self.username is None:
            raise ConfigError("an MQTT password needs a user name (mqtt://USER@HOST)")
        if (self.ca or self.cert or self.key) and not self.tls:
            raise ConfigError("ca, cert and key are TLS options: use mqtts://")
        if self.key and not self.cert:
            raise ConfigError("an MQTT client key needs its certificate (cert=FILE)")
        for what, path in (("ca", self.ca), ("cert", self.cert), ("key", self.key)):
            if path is not None and not Path(path).is_file():
                raise ConfigError(f"MQTT TLS {what} file {path!r} does not exist")
        self.context()  # a bad certificate or key fails now, not at the first connection

    @classmethod
    def from_env(
        cls, username: str | None, password: str | None, password_env: str | None, **tls: Any
    ) -> MqttSecurity:
        """Settings where a user without a password takes it from ``password_env``
        (default :data:`PASSWORD_ENV`); naming a variable that is not set is an error."""
        if username is not None and password is None:
            name = password_env or PASSWORD_ENV
            password = os.environ.get(name)
            if password is None and password_env is not None:
                raise ConfigError(f"password_env={name}: the environment variable is not set")
        elif password_env is not None:
            raise ConfigError("password_env needs a user name (mqtt://USER@HOST?password_env=)")
        return cls(username, password, **tls)

    def context(self) -> ssl.SSLContext | None:
        if not self.tls:
            return None
        try:
            ctx = ssl.create_default_context(cafile=self.ca)
            if self.cert:
                ctx.load_cert_chain(self.cert, self.key)
        except (ssl.SSLError, OSError) as exc:
            raise ConfigError(f"MQTT TLS files (ca {self.ca}, cert {self.cert}): {exc}") from exc
        return ctx

    def client_options(self) -> dict[str, Any]:
        return {"username": self.username, "password": self.password, "tls_context": self.context()}


def fatal_connect_error(exc: BaseException) -> str | None:
    """Why a failed connection will not succeed by retrying (refused credentials, a
    certificate that does not verify), or None for a broker that is merely away."""
    from aiomqtt.exceptions import MqttConnectError

    if isinstance(exc, MqttConnectError):  # a CONNACK refusal, not a lost socket
        text = str(getattr(exc, "rc", ""))
        if text in ("Not authorized", "Bad user name or password") or text.endswith(
            ("not authorised", "bad username or password")
        ):
            return f"the broker refused the login ({text})"
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, ssl.SSLCertVerificationError) or "CERTIFICATE_VERIFY_FAILED" in str(e):
            return f"the broker's TLS certificate does not verify ({e})"
        if "CERTIFICATE_REQUIRED" in str(e) or "certificate required" in str(e):
            return f"the broker wants a client certificate: give one with ?cert=FILE&key=FILE ({e})"
        e = e.__cause__ or e.__context__
    return None
