"""A real engine: headless Godot 3 (Debian's godot3-server) runs examples/godot/, which
listens for streamrec's OSC events and prints them; it must get what `recognize` gives."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from test_pipeline import REPO, Data, batch, make_data

from streamrec.cli import main as cli_main
from streamrec.events import Detection

GODOT = shutil.which("godot3-server")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.skipif(
    GODOT is None and not os.environ.get("CI"),
    reason="headless Godot 3 not installed (apt-get install godot3-server; .ci/run does)",
)
@pytest.mark.slow
def test_godot_receives_the_events_recognize_gives(data: Data, tmp_path: Path) -> None:
    assert GODOT is not None, "CI must have godot3-server (.ci/run installs it)"
    port = free_udp_port()
    out = tmp_path / "godot.txt"
    env = {**os.environ, "HOME": str(tmp_path)}  # Godot writes its user folder there
    with out.open("w") as fh:
        godot = subprocess.Popen(
            [GODOT, "--path", str(REPO / "examples" / "godot"), f"--streamrec-port={port}",
             "--streamrec-idle=2"],
            stdout=fh, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while "LISTENING" not in out.read_text() and time.monotonic() < deadline:
            assert godot.poll() is None, out.read_text()
            time.sleep(0.1)
        src = f"file:{data.take_path}?rate=0&session=p1"
        sink = f"osc://127.0.0.1:{port}?layout=full"
        assert cli_main(["run", str(data.model_path), "--source", src, "--sink", sink]) == 0
        godot.wait(timeout=60)
    finally:
        if godot.poll() is None:
            godot.kill()
    text = out.read_text()
    assert "DONE" in text, text
    got, scores = [], []
    for line in text.splitlines():
        if line.startswith("EVENT /p1/streamrec/motion "):
            label, label_id, start, end, score, decided = line.split()[2:]
            got.append((label, int(label_id), float(start), float(end), float(decided)))
            scores.append(float(score))
    ids = data.model.label_ids
    motions = [e for e in batch(data.model, data.take.positions, data.take.times)
               if isinstance(e, Detection)]  # fmt: skip
    expected = [
        (e.label, ids[e.label], round(e.start, 6), round(e.end, 6), round(e.decided_at, 6))
        for e in motions
    ]
    assert got == expected and len(got) >= 2
    assert all(abs(a - e.score) < 1e-6 for a, e in zip(scores, motions, strict=True))
