"""A real Mosquitto broker on a free loopback port, for the MQTT tests.

Use it with ``from mqtt_broker import mosquitto  # noqa: F401`` in a test module. The
fixture is session-scoped: a test that stops or restarts the broker must leave it running
(``broker.start()`` in a ``finally``), and tests keep apart by using their own topics.
Persistence is off, so a restart also forgets retained messages and sessions.
"""

from __future__ import annotations

import getpass
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

INSTALL_HINT = "apt-get install mosquitto mosquitto-clients"


def find_mosquitto() -> str | None:
    """The broker binary: on ``PATH``, else where Debian puts it (``/usr/sbin`` is often
    not on a normal user's ``PATH``)."""
    found = shutil.which("mosquitto")
    if found:
        return found
    for candidate in ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto"):
        if os.access(candidate, os.X_OK):
            return candidate
    return None


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class MosquittoBroker:
    """One ``mosquitto`` process on ``host:port``; stop / start / restart keep the port."""

    def __init__(
        self, binary: str, workdir: Path, host: str = "127.0.0.1", listeners: str | None = None
    ) -> None:
        self.binary = binary
        self.host = host
        self.port = free_port(host)
        self.workdir = workdir
        self.config = workdir / "mosquitto.conf"
        self.log = workdir / "mosquitto.log"
        if listeners is None:
            listeners = f"listener {self.port} {host}\nallow_anonymous true\n"
        self.config.write_text(
            # run as whoever runs the tests (as root, mosquitto would drop to a user that
            # cannot read the test's certificates and password file)
            f"user {getpass.getuser()}\n" + listeners + "persistence false\n"
            "log_dest stderr\n"
            "log_type error\n"
            "log_type warning\n"
            "log_type notice\n"
        )
        self._proc: subprocess.Popen[bytes] | None = None

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self, timeout: float = 10.0) -> None:
        """Start the broker and return once it accepts TCP connections."""
        if self.running:
            return
        with self.log.open("ab") as log:
            self._proc = subprocess.Popen(
                [self.binary, "-c", str(self.config)],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        deadline = time.monotonic() + timeout
        while True:
            if self._proc.poll() is not None:
                raise RuntimeError(
                    f"mosquitto exited with code {self._proc.returncode} on start; log:\n"
                    + self.log.read_text(errors="replace")[-2000:]
                )
            try:
                with socket.create_connection((self.host, self.port), timeout=0.2):
                    return
            except OSError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(
                        f"mosquitto did not accept connections on {self.host}:{self.port} "
                        f"within {timeout} s"
                    ) from None
                time.sleep(0.02)

    def stop(self, timeout: float = 5.0) -> None:
        """Terminate the broker (SIGTERM, then SIGKILL) and wait until it has exited."""
        proc, self._proc = self._proc, None
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)

    def restart(self) -> None:
        """Stop and start again on the same port (clients see their connection drop)."""
        self.stop()
        self.start()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MosquittoBroker({self.host}:{self.port}, {state})"


@pytest.fixture(scope="session")
def mosquitto(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MosquittoBroker]:
    """A running Mosquitto broker; FAILS (does not skip) where the binary is missing."""
    binary = find_mosquitto()
    if binary is None:
        pytest.fail(
            f"the MQTT tests need the Mosquitto broker and clients: {INSTALL_HINT}",
            pytrace=False,
        )
    broker = MosquittoBroker(binary, tmp_path_factory.mktemp("mosquitto"))
    broker.start()
    try:
        yield broker
    finally:
        broker.stop()


# -- logins and TLS ------------------------------------------------------------------------


class SecureBroker:
    """A Mosquitto with three listeners: ``login`` (plain TCP, user ``alice`` / password
    ``s3cret`` required), ``tls`` (TLS, the same login) and ``mtls`` (TLS, a client
    certificate required). Certificates are made here with ``openssl``: a CA, a server
    certificate for 127.0.0.1, and a client certificate."""

    USER, PASSWORD = "alice", "s3cret"

    def __init__(self, binary: str, workdir: Path) -> None:
        self.dir = workdir
        self.make_certificates()
        pw = workdir / "passwords"
        subprocess.run(
            ["mosquitto_passwd", "-c", "-b", str(pw), self.USER, self.PASSWORD],
            check=True, capture_output=True,
        )  # fmt: skip
        self.login_port, self.tls_port, self.mtls_port = free_port(), free_port(), free_port()
        tls = (f"cafile {self.ca}\ncertfile {workdir / 'server.crt'}\n"
               f"keyfile {workdir / 'server.key'}\n")  # fmt: skip
        listeners = (
            "per_listener_settings true\n"
            f"listener {self.login_port} 127.0.0.1\nallow_anonymous false\npassword_file {pw}\n"
            f"listener {self.tls_port} 127.0.0.1\nallow_anonymous false\npassword_file {pw}\n"
            + tls
            + f"listener {self.mtls_port} 127.0.0.1\nallow_anonymous true\n"
            + tls
            + "require_certificate true\n"
        )
        self.broker = MosquittoBroker(binary, workdir, listeners=listeners)
        self.broker.port = self.login_port  # start() waits for this one

    @property
    def ca(self) -> Path:
        return self.dir / "ca.crt"

    def make_certificates(self) -> None:
        d = self.dir

        def openssl(*args: str) -> None:
            subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

        openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key",
                "-out", "ca.crt", "-days", "2", "-subj", "/CN=streamrec test CA")  # fmt: skip
        (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
        for name, ext in (("server", ["-extfile", "san.ext"]), ("client", [])):
            openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key",
                    "-out", f"{name}.csr", "-subj", f"/CN={name}")  # fmt: skip
            openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
                    "-CAcreateserial", "-out", f"{name}.crt", "-days", "2", *ext)  # fmt: skip


@pytest.fixture(scope="session")
def secure_broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureBroker]:
    """A running :class:`SecureBroker`; FAILS where mosquitto or openssl is missing."""
    binary = find_mosquitto()
    if binary is None or shutil.which("openssl") is None or not shutil.which("mosquitto_passwd"):
        pytest.fail(
            f"the MQTT login / TLS tests need mosquitto, mosquitto_passwd and openssl: "
            f"{INSTALL_HINT} openssl",
            pytrace=False,
        )
    secure = SecureBroker(binary, tmp_path_factory.mktemp("mosquitto-tls"))
    secure.broker.start()
    try:
        yield secure
    finally:
        secure.broker.stop()
