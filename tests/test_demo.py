"""``streamrec demo`` end to end: synthesize, train, live OSC over loopback, score."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from streamrec.formats import read_labels

REPO = Path(__file__).resolve().parents[1]
MOTION_LINE = re.compile(r"^  (\w+) +(\d+\.\d\d)- *(\d+\.\d\d) s  score (\d+\.\d\d)$")


@pytest.mark.slow
def test_demo_runs_end_to_end_and_prints_a_score(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run(
        [sys.executable, "-m", "streamrec.cli", "demo", "--sessions", "2", "--seed", "5",
         "--rate", "20", "--exercises", "jumping_jack,squat,arm_circle", "--out", str(out)],
        capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    motions = [m for line in lines if (m := MOTION_LINE.match(line))]
    assert motions, result.stdout
    assert {m.group(1) for m in motions} <= {"jumping_jack", "squat", "arm_circle"}
    assert all(float(m.group(2)) <= float(m.group(3)) for m in motions)
    stream = next(line for line in lines if line.startswith("stream: "))
    sent = int(re.search(r"(\d+) frames sent", stream).group(1))  # type: ignore[union-attr]
    assert f"{sent} received, {sent} recognized, 0 lost" in stream
    score = next(line for line in lines if line.startswith("score vs the held-back labels"))
    found = re.search(r"F1 (\d\.\d\d)  \((\d+) of (\d+) motions found", score)
    assert found, score
    n_labels = len(read_labels(out / "session_002.labels.csv"))
    assert int(found.group(3)) == n_labels and 0 < int(found.group(2)) <= n_labels
    assert float(found.group(1)) > 0
    assert len(motions) == int(re.search(r"(\d+) detections", score).group(1))  # type: ignore[union-attr]
    for name in ("session_000.npz", "session_001.npz", "session_002.npz", "model.npz"):
        assert (out / name).is_file()
    assert (out / "events.jsonl").read_text().count('"type": "motion"') == len(motions)


def test_demo_refuses_bad_settings(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for args, message in [
        (["--sessions", "0"], "--sessions must be at least 1"),
        (["--rate", "0"], "rate must be positive"),
        (["--exercises", "moonwalk"], "unknown exercises ['moonwalk']"),
    ]:
        result = subprocess.run(
            [sys.executable, "-m", "streamrec.cli", "demo", *args],
            capture_output=True, text=True, timeout=30, env=env, cwd=tmp_path,
        )  # fmt: skip
        assert result.returncode == 2, result.stderr
        assert message in result.stderr
