"""The promises of ``streamrec run`` with one worker and with two, side by side: the CLI
run as a user runs it, fault by fault; each figure from its ``--stats`` file.

    python bench/soak_workers.py [--workers 2] [--json OUT]

(also ``python bench/soak.py --sections workers``). Cases:

* ``gaps``: MQTT frames 0-99 and 200-299 of one session, 40 messages with a bad session
  name and 10 garbage payloads between them: broker gaps 100, malformed 50;
* ``sink_closed``: the same into an MQTT sink at a closed port (every event unacknowledged)
  and an OSC sink at a closed UDP port (network errors): exit 3;
* ``broker_killed``: 3,600 numbered frames; the broker killed with SIGKILL a third of the
  way and restarted: the frames that never arrived are broker gaps;
* ``ctrl_c``: a take over OSC, then SIGINT to the whole process group: exit 0, the summary,
  every event of the take delivered;
* ``worker_killed``: six performers over OSC, one worker killed with SIGKILL half way:
  noticed (seconds from the kill to the log line), replaced, frames + worker_lost = sent;
  (a broker's numbered frames: ``broker_killed`` publishes min(3,600, the take's));
* ``flood``: 5,000 one-frame sessions over OSC: the summary's session count;
* ``exposed``: a 0.0.0.0 source: how often the warning is printed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import aiomqtt
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_pipeline import free_port, start_mosquitto

from streamrec.events import Frame
from streamrec.formats import write_recording
from streamrec.live.codecs.frames import encode_binary_frame
from streamrec.live.codecs.osc import FlatCodec
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

EXERCISES = ["jumping_jack", "squat", "left_punch", "arm_circle"]


class Run:
    """``streamrec run`` in its own process group; stderr read as it comes."""

    def __init__(self, args: list[str], folder: Path) -> None:
        self.stats_path = folder / f"stats-{time.monotonic_ns()}.json"
        argv = [sys.executable, "-m", "streamrec", "run", *args, "--stats", str(self.stats_path)]
        self.proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     start_new_session=True)  # fmt: skip
        self.text = ""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in iter(self.proc.stderr.readline, b""):
            self.text += line.decode(errors="replace")

    def wait_for(self, text: str, timeout: float = 120) -> float:
        deadline = time.monotonic() + timeout
        while text not in self.text:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise SystemExit(f"no {text!r} from streamrec run:\n{self.text}")
            time.sleep(0.01)
        return time.monotonic()

    def workers(self) -> list[int]:
        out = subprocess.run(["pgrep", "-P", str(self.proc.pid)], capture_output=True, text=True)
        found = []
        for pid in map(int, out.stdout.split()):
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if b"spawn_main" in fh.read():
                    found.append(pid)
        return found

    def stop(self, sig: int = signal.SIGINT) -> dict[str, Any]:
        os.killpg(self.proc.pid, sig)
        rc = self.proc.wait(120)
        self._reader.join(5)
        st = json.loads(self.stats_path.read_text()) if self.stats_path.exists() else {}
        return {"exit": rc, "summary": "summary" if "frames from" in self.text else "NONE",
                **st}  # fmt: skip


async def publish(port: int, frames: list[tuple[str, bytes]], pace: int = 10) -> int:
    """Publish (topic, payload) pairs; through a broker outage, reconnect and go on
    (what could not be sent is lost, as a capture system's would be). Sent count."""
    sent, i = 0, 0
    while i < len(frames):
        try:
            async with aiomqtt.Client("127.0.0.1", port, timeout=1) as pub:
                while i < len(frames):
                    await pub.publish(*frames[i], qos=0)
                    sent += 1
                    i += 1
                    if i % pace == 0:
                        await asyncio.sleep(0.005)
        except aiomqtt.MqttError:
            i += 1  # (this frame is lost)
            await asyncio.sleep(0.05)
    return sent


def numbered(take: Any, numbers: list[int], topic: str) -> list[tuple[str, bytes]]:
    return [(f"{topic}/g/frame",
             encode_binary_frame(Frame("g", float(take.times[i]), take.positions[i], i)))
            for i in numbers]  # fmt: skip


def send_osc(port: int, take: Any, names: list[str], start: int, stop: int) -> None:
    codec = FlatCodec(take.positions.shape[1])
    senders = []
    for k in range(len(names)):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port + 1 + k))
        s.connect(("127.0.0.1", port))
        senders.append(s)
    for i in range(start, stop):
        for name, s in zip(names, senders, strict=True):
            s.send(codec.encode(float(take.times[i]), take.positions[i], session=name))
        if i % 4 == 0:
            time.sleep(0.004)
    for s in senders:
        s.close()


KEYS = ("exit", "summary", "frames", "sessions_seen", "motions", "events", "lost",
        "undelivered", "worker_deaths", "worker_lost")  # fmt: skip
LOSS_KEYS = ("malformed", "broker_gaps", "unacknowledged", "network_errors", "worker_died")
EXTRA = ("frames_published", "frames_sent", "noticed_after_s", "exposure_warnings")


def case(name: str, workers: int, model: Path, take: Any, folder: Path) -> dict[str, Any]:
    if name in ("gaps", "sink_closed", "broker_killed"):
        broker, port = start_mosquitto(folder)
        topic = f"{name}-{workers}"
        source = f"mqtt://127.0.0.1:{port}/{topic}/+/frame?payload=binary"
        sinks = ["jsonl:/dev/null"]
        if name == "sink_closed":
            sinks += [f"mqtt://127.0.0.1:{free_port()}", f"osc://127.0.0.1:{free_port()}"]
        run = Run([str(model), "--source", source, "--workers", str(workers),
                   *(a for s in sinks for a in ("--sink", s))], folder)  # fmt: skip
        run.wait_for("reading")
        out: dict[str, Any] = {}
        if name == "broker_killed":
            frames = numbered(take, list(range(min(3600, take.n_frames))), topic)

            async def go() -> int:
                task = asyncio.create_task(publish(port, frames, pace=3))  # (about 600/s)
                await asyncio.sleep(2.0)
                nonlocal broker
                broker.kill()
                broker.wait()
                await asyncio.sleep(1.0)
                broker, _ = start_mosquitto(folder, port)
                return await task

            out["frames_published"] = asyncio.run(go())
            time.sleep(3.0)  # (the source reconnects and takes the rest)
        else:
            frames = numbered(take, [*range(100), *range(200, 300)], topic)
            for k in range(40):
                frames.insert(4 * k + 1, (f"{topic}/bad name {k}/frame", b"x"))
            for k in range(10):
                frames.insert(20 * k + 3, (f"{topic}/ok{k}/frame", b"garbage"))
            asyncio.run(publish(port, frames))
            time.sleep(1.0)
        out.update(run.stop())
        broker.kill()
        return out
    return osc_case(name, workers, model, take, folder)


def osc_case(name: str, workers: int, model: Path, take: Any, folder: Path) -> dict[str, Any]:
    port = free_port()
    host = "0.0.0.0" if name == "exposed" else "127.0.0.1"
    run = Run([str(model), "--source", f"osc://{host}:{port}", "--workers", str(workers),
               "--sink", "jsonl:/dev/null"], folder)  # fmt: skip
    run.wait_for("reading")
    out = {}
    if name == "ctrl_c":
        send_osc(port, take, ["p1"], 0, 2400)
        time.sleep(1.0)
    elif name == "worker_killed":
        names = [f"s{k}" for k in range(6)]
        sender = threading.Thread(target=send_osc, args=(port, take, names, 0, 2400))
        sender.start()
        time.sleep(2.0)
        victims = run.workers()
        if victims:  # (mid-take: frames keep coming while the new worker starts)
            os.kill(victims[0], signal.SIGKILL)
            killed = time.monotonic()
            noticed = run.wait_for("died (killed by SIGKILL)", 30)
            out["noticed_after_s"] = round(noticed - killed, 3)
        sender.join()
        out["frames_sent"] = 6 * 2400
        time.sleep(1.0)
    elif name == "flood":
        codec = FlatCodec(take.positions.shape[1])
        still = np.zeros((take.positions.shape[1], 3))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.connect(("127.0.0.1", port))
            for i in range(5000):
                sock.send(codec.encode(1.0, still, session=f"f{i:05d}"))
                if i % 50 == 49:
                    time.sleep(0.002)
        time.sleep(2.0)
    out.update(run.stop())
    out["exposure_warnings"] = run.text.count("listening beyond this machine")
    return out


CASES = ("gaps", "sink_closed", "broker_killed", "ctrl_c", "worker_killed", "flood", "exposed")


def soak_workers(workers: int = 2, cases: tuple[str, ...] = CASES) -> dict[str, Any]:
    folder = Path(tempfile.mkdtemp(prefix="soak-workers-"))
    print("training a model on 3 synthetic performers ...", flush=True)
    model = train([synthesize_session(s, exercises=EXERCISES, reps=(2, 3)) for s in range(3)])
    model_path = folder / "model.npz"
    model.save(model_path)
    take, _ = synthesize_session(50, exercises=EXERCISES, reps=(2, 3))
    write_recording(folder / "take.npz", take)
    results: dict[str, Any] = {}
    for name in cases:
        results[name] = {n: case(name, n, model_path, take, folder) for n in (1, workers)}
        show_case(name, results[name])
    return results


def show_case(name: str, by_workers: dict[int, dict[str, Any]]) -> None:
    print(f"\n{name}:")
    cols = list(by_workers)
    print(f"  {'':26s}" + "".join(f"{f'{n} worker(s)':>16s}" for n in cols))
    rows: list[tuple[str, list[Any]]] = []
    for k in KEYS:
        rows.append((k, [by_workers[n].get(k, "-") for n in cols]))
    for k in LOSS_KEYS:
        rows.append((f"  {k}", [by_workers[n].get("losses", {}).get(k, "-") for n in cols]))
    for k in EXTRA:
        if any(k in r for r in by_workers.values()):
            rows.append((k, [by_workers[n].get(k, "-") for n in cols]))
    rows.append(("received", [by_workers[n].get("source", {}).get("received", "-")
                              for n in cols]))  # fmt: skip
    for label, values in rows:
        print(f"  {label:26s}" + "".join(f"{v!s:>16s}" for v in values))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args()
    out = soak_workers(args.workers, tuple(args.cases.split(",")))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
