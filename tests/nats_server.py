"""A real ``nats-server`` for the tests, on a free loopback port (Debian's package; the
tests skip with the reason where it is missing, except in CI)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class NatsServer:
    host: str
    port: int
    proc: subprocess.Popen[bytes]

    @property
    def url(self) -> str:
        return f"{self.host}:{self.port}"


def start_nats() -> NatsServer:
    binary = shutil.which("nats-server") or shutil.which("nats-server", path="/usr/sbin")
    if binary is None:
        if os.environ.get("CI"):
            raise RuntimeError("nats-server is missing (.ci/run installs Debian's nats-server)")
        pytest.skip("nats-server is not installed (Debian: apt install nats-server)")
    port = free_port()
    proc = subprocess.Popen([binary, "-a", "127.0.0.1", "-p", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return NatsServer("127.0.0.1", port, proc)
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError("nats-server did not start")


@pytest.fixture(scope="module")
def nats_server() -> Iterator[NatsServer]:
    pytest.importorskip("nats", reason="nats-py is not installed (pip install 'streamrec[nats]')")
    server = start_nats()
    yield server
    server.proc.terminate()
    server.proc.wait(5)


#: The server-side partitioning the fleet tests use: ``ptest.S.frame`` is delivered as
#: ``part.P.S.frame``, ``P`` one of 32 by the server's hash of ``S``.
PARTITION_MAPPING = (
    'mappings = { "ptest.*.frame": "part.{{partition(32,1)}}.{{wildcard(1)}}.frame" }'
)


def start_cluster(n: int = 3, config: str = "") -> list[NatsServer]:
    """``n`` nats-servers on loopback ports, routed into one cluster (with ``config``,
    e.g. :data:`PARTITION_MAPPING`, in each one's configuration file)."""
    binary = shutil.which("nats-server") or shutil.which("nats-server", path="/usr/sbin")
    if binary is None:
        if os.environ.get("CI"):
            raise RuntimeError("nats-server is missing (.ci/run installs Debian's nats-server)")
        pytest.skip("nats-server is not installed (Debian: apt install nats-server)")
    ports = [free_port() for _ in range(n)]
    routes = [free_port() for _ in range(n)]
    servers = []
    folder = tempfile.mkdtemp(prefix="nats-cluster-")
    conf = os.path.join(folder, "nats.conf")
    with open(conf, "w") as f:
        f.write(config + "\n")
    for i in range(n):
        others = ",".join(f"nats://127.0.0.1:{routes[j]}" for j in range(n) if j != i)
        proc = subprocess.Popen(
            [binary, "-c", conf, "-a", "127.0.0.1", "-p", str(ports[i]), "-n", f"node{i}",
             "--cluster_name", "streamrec-test", "--cluster", f"nats://127.0.0.1:{routes[i]}",
             "--routes", others],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        servers.append(NatsServer("127.0.0.1", ports[i], proc))
    deadline = time.monotonic() + 10
    for s in servers:
        while time.monotonic() < deadline:
            with socket.socket() as sock:
                if sock.connect_ex(("127.0.0.1", s.port)) == 0:
                    break
            time.sleep(0.05)
    return servers


@pytest.fixture(scope="module")
def nats_cluster() -> Iterator[list[NatsServer]]:
    """3 routed nodes, each with :data:`PARTITION_MAPPING`."""
    pytest.importorskip("nats", reason="nats-py is not installed (pip install 'streamrec[nats]')")
    servers = start_cluster(3, PARTITION_MAPPING)
    yield servers
    for s in servers:
        s.proc.terminate()
    for s in servers:
        s.proc.wait(5)
