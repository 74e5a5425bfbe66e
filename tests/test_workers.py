"""``streamrec run --workers N``: worker processes on one OSC port (SO_REUSEPORT), their
events one stream to the sinks; real UDP sockets and real processes."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import signal
import socket
import time
from collections.abc import Awaitable, Callable

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from test_pipeline import Data, ListSink, batch, key, make_data, over_osc

from streamrec.cli import main
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import PipelineStats, SessionStats
from streamrec.live.workers import free_udp_port, merge_stats, run_workers


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def run_fleet(
    n: int,
    model_path: str,
    url: str,
    feed: Callable[[int], Awaitable[None]],
    *,
    settle: float = 1.5,
    timeout: float = 240,
) -> tuple[PipelineStats, ListSink]:
    """``n`` workers on ``url``: once all listen, ``feed(port)`` sends the frames; after
    ``settle`` seconds the run is stopped. Its merged stats and what its sink got."""
    sink = ListSink()

    async def go() -> PipelineStats:
        stop = asyncio.Event()
        ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(
            run_workers(n, model_path, url, [sink], stop, on_ready=ready.set_result)
        )
        await feed(await asyncio.wait_for(ready, timeout / 2))
        await asyncio.sleep(settle)
        stop.set()
        return await task

    return asyncio.run(asyncio.wait_for(go(), timeout)), sink


def assert_each_session_as_one(
    stats: PipelineStats, sink: ListSink, data: Data, rec, names, positions: np.ndarray
) -> None:
    """Every frame of every session taken once, nothing lost, and each session's events
    what one recognizer gives on ``positions`` at ``rec``'s times."""
    n = len(names) * rec.n_frames
    assert stats.frames == n and stats.source.received == n and stats.lost == 0, stats.summary()
    once = batch(data.model, positions, rec.times)
    assert any(type(e).__name__ == "Detection" for e in once)
    for name in names:
        assert [key(e) for s, e in sink.items if s == name] == [key(e) for e in once]


@pytest.mark.slow
def test_two_workers_give_each_session_what_one_recognizer_gives(data: Data) -> None:
    rec = data.take.frames(0, 1200)
    names = [f"p{k}" for k in range(6)]

    async def feed(port: int) -> None:
        codec = FlatCodec(len(data.model.markers))
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in names]
        try:
            for s in senders:  # one sender socket per session: the kernel keeps it on a worker
                s.connect(("127.0.0.1", port))
            for i in range(rec.n_frames):
                for name, s in zip(names, senders, strict=True):
                    s.send(codec.encode(float(rec.times[i]), rec.positions[i], session=name))
                if i % 5 == 0:  # paced: about 6 x 1000 frames/s
                    await asyncio.sleep(0.005)
        finally:
            for s in senders:
                s.close()

    stats, sink = run_fleet(2, str(data.model_path), "osc://127.0.0.1:0", feed, settle=1.0)
    assert_each_session_as_one(stats, sink, data, rec, names, over_osc(rec))
    assert sorted(stats.sessions) == names
    ids = [e.id for _, e in sink.items if getattr(e, "id", "")]
    assert len(ids) == len(set(ids))  # the workers' event ids do not collide


def test_merged_stats_add_up() -> None:
    a, b = PipelineStats(frames=10, motions=2, busy=1.0), PipelineStats(frames=5, shed=3)
    a.sessions["x"] = SessionStats(frames=10, motions=2)
    b.sessions["y"] = SessionStats(frames=5, shed=3)
    a.source.received, b.source.received = 10, 8
    a.latency.add(0.001)
    b.latency.add(0.003)
    m = merge_stats([a, b])
    assert (m.frames, m.motions, m.shed, m.source.received) == (15, 2, 3, 18)
    assert sorted(m.sessions) == ["x", "y"] and m.sessions["y"].shed == 3
    assert m.latency.count == 2 and m.latency.max == pytest.approx(0.003)
    # a source's own counters too (MQTT's broker gaps); a session in two parts (a dead
    # worker's and its successor's) adds up and is one session
    from streamrec.live.sources.mqtt import MqttSourceStats

    c, d = PipelineStats(sessions_seen=1), PipelineStats(sessions_seen=2)
    c.source, d.source = MqttSourceStats(skipped=3), MqttSourceStats(skipped=4)
    c.sessions["s"] = SessionStats(frames=10, first_time=0.0, last_time=1.0)
    d.sessions["s"] = SessionStats(frames=5, first_time=1.5, last_time=2.0)
    d.sessions["t"] = SessionStats(frames=1)
    m = merge_stats([c, d])
    assert isinstance(m.source, MqttSourceStats) and m.source.skipped == 7
    assert m.sessions_seen == 2 and m.sessions["s"].frames == 15
    assert (m.sessions["s"].first_time, m.sessions["s"].last_time) == (0.0, 2.0)
    # every int counter adds up (a new one needs no line in merge_stats), max_batch is a max
    ints = [f.name for f in dataclasses.fields(PipelineStats) if f.type in ("int", int)]
    one = [PipelineStats(**{n: k + 1 for k, n in enumerate(ints)}) for _ in range(3)]
    merged = merge_stats(one)
    for k, n in enumerate(ints):
        assert getattr(merged, n) == (k + 1) * (1 if n == "max_batch" else 3), n


@pytest.mark.slow
def test_two_workers_split_mqtt_sessions_by_their_hash(
    data: Data,
    mosquitto: MosquittoBroker,  # noqa: F811
) -> None:
    import aiomqtt

    from streamrec.events import Frame
    from streamrec.live.codecs.frames import encode_binary_frame
    from streamrec.live.sessions import shard_of

    rec = data.take.frames(0, 900)
    names = [f"m{k}" for k in range(6)]
    assert {shard_of(n, 2) for n in names} == {0, 1}  # both workers get sessions

    async def feed(_: int) -> None:
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as pub:
            for i in range(rec.n_frames):
                for name in names:
                    f = Frame(name, float(rec.times[i]), rec.positions[i], i)
                    await pub.publish(f"test-workers/{name}/frame", encode_binary_frame(f), qos=1)

    url = f"mqtt://{mosquitto.host}:{mosquitto.port}/test-workers/+/frame?payload=binary"
    stats, sink = run_fleet(2, str(data.model_path), url, feed)
    f32 = rec.positions.astype(np.float32).astype(np.float64)
    assert_each_session_as_one(stats, sink, data, rec, names, f32)


def test_workers_need_an_osc_source_and_no_record_sink(data: Data, capsys) -> None:
    model = str(data.model_path)
    take = str(data.take_path)
    assert main(["run", model, "--source", f"file:{take}", "--workers", "2"]) == 2
    assert "needs an osc://, mqtt:// or nats:// source" in capsys.readouterr().err
    assert main(["run", model, "--source", "osc://127.0.0.1:0", "--workers", "2",
                 "--sink", "record:/tmp/x.npz"]) == 2  # fmt: skip
    assert "record: sink" in capsys.readouterr().err
    assert main(["run", model, "--source", "osc://127.0.0.1:0", "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


@pytest.mark.slow
def test_killing_the_parent_ends_its_workers(data: Data, tmp_path) -> None:
    """``run --workers 2`` killed with SIGKILL: its workers see the parent gone and end
    (they would otherwise go on, a fleet member nobody reads, holding the port)."""
    import signal
    import subprocess
    import sys
    import time

    log = tmp_path / "run.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec", "run", str(data.model_path), "--source",
             "osc://127.0.0.1:0", "--workers", "2"],
            stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
    deadline = time.monotonic() + 120
    while b"2 workers reading" not in log.read_bytes():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.1)
    children = [int(p) for p in subprocess.run(
        ["pgrep", "-P", str(proc.pid)], capture_output=True, text=True
    ).stdout.split()]  # fmt: skip
    assert len(children) >= 2, children  # (the workers, and multiprocessing's tracker)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    deadline = time.monotonic() + 15
    alive = children
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [c for c in alive if _running(c)]
    assert not alive, f"workers {alive} outlived their parent"


def _running(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone too (nobody waits for it once the parent died)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


# -- the promises of one process, kept with N workers (tried as a user would: the CLI) ------


class Run:
    """``streamrec run MODEL ARGS --stats FILE`` as a subprocess in its own process group
    (as a terminal or systemd runs it), or on a pty (a terminal's Ctrl-C); its stderr is
    read as it comes."""

    def __init__(self, args: list[str], tmp_path, *, on_pty: bool = False) -> None:
        import os
        import pty
        import subprocess
        import sys
        import threading

        self.stats_path = tmp_path / f"stats-{id(self)}.json"
        argv = [sys.executable, "-m", "streamrec", "run", *args, "--stats", str(self.stats_path)]
        self.output = b""
        self.master: int | None = None
        if on_pty:
            pid, self.master = pty.fork()
            if pid == 0:  # the child: a session leader whose terminal is the pty
                os.execv(sys.executable, argv)
            self.pid = pid
            self.proc = None
            stream = self.master
        else:
            self.proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                         start_new_session=True)  # fmt: skip
            self.pid = self.proc.pid
            assert self.proc.stderr is not None
            stream = self.proc.stderr.fileno()

        def read() -> None:
            while True:
                try:
                    chunk = os.read(stream, 65536)
                except OSError:
                    return
                if not chunk:
                    return
                self.output += chunk

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()

    @property
    def text(self) -> str:
        return self.output.decode(errors="replace")

    def wait_for(self, text: str, timeout: float = 120) -> float:
        """Block until ``text`` is in the output; the monotonic time it was seen."""
        import time

        deadline = time.monotonic() + timeout
        while text not in self.text:
            assert time.monotonic() < deadline, f"no {text!r} in:\n{self.text}"
            assert self.returncode() is None, f"ended before {text!r}:\n{self.text}"
            time.sleep(0.02)
        return time.monotonic()

    def returncode(self) -> int | None:
        import os

        if self.proc is not None:
            return self.proc.poll()
        if not hasattr(self, "_status"):
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == 0:
                return None
            self._status = os.waitstatus_to_exitcode(status)
        return self._status

    def ctrl_c(self) -> None:
        """What a terminal does on Ctrl-C: SIGINT to its foreground process group."""
        import os

        assert self.master is not None
        os.write(self.master, b"\x03")

    def signal_group(self, sig: int) -> None:
        import os

        os.killpg(self.pid, sig)

    def workers(self) -> list[int]:
        """The pids of its worker processes (not multiprocessing's resource tracker)."""
        import subprocess

        out = subprocess.run(["pgrep", "-P", str(self.pid)], capture_output=True, text=True)
        pids = []
        for pid in map(int, out.stdout.split()):
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if b"spawn_main" in fh.read():
                    pids.append(pid)
        return pids

    def finish(self, timeout: float = 60) -> tuple[int, dict]:
        """Its exit status and the figures it wrote."""
        import json
        import time

        deadline = time.monotonic() + timeout
        while (rc := self.returncode()) is None:
            assert time.monotonic() < deadline, f"still running:\n{self.text}"
            time.sleep(0.05)
        self._reader.join(5)
        assert self.stats_path.exists(), f"no figures written (exit {rc}):\n{self.text}"
        return rc, json.loads(self.stats_path.read_text())


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: What must be equal with one worker and with two, on the same input.
SAME = ("frames", "sessions_seen", "motions", "segments", "events", "rejected", "restarts",
        "lost", "worker_deaths", "worker_lost")  # fmt: skip


@pytest.mark.slow
def test_fault_cases_give_the_same_figures_with_one_worker_and_with_two(
    data: Data,
    mosquitto: MosquittoBroker,  # noqa: F811
    tmp_path,
) -> None:
    """Broker gaps, malformed and badly named messages, an MQTT sink that never connects
    and an OSC sink nobody listens to: every counter as one process counts it, and exit 3."""
    import aiomqtt

    from streamrec.events import Frame
    from streamrec.live.codecs.frames import encode_binary_frame

    rec = data.take.frames(0, 300)
    numbers = [*range(100), *range(200, 300)]  # frames 100-199 never sent: broker gaps

    async def publish(topic: str) -> None:
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as pub:
            for k, i in enumerate(numbers):
                f = Frame("g", float(rec.times[i]), rec.positions[i], i)
                await pub.publish(f"{topic}/g/frame", encode_binary_frame(f), qos=1)
                if k % 4 == 0 and k < 160:  # 40 bad names, 10 garbage payloads
                    await pub.publish(f"{topic}/bad name {k}/frame", b"x", qos=1)
                if k % 20 == 0:
                    await pub.publish(f"{topic}/ok{k}/frame", b"garbage", qos=1)
                if k % 10 == 0:
                    await asyncio.sleep(0.01)

    figures = {}
    for workers in (1, 2):
        topic = f"faults-{workers}"
        source = f"mqtt://{mosquitto.host}:{mosquitto.port}/{topic}/+/frame?payload=binary"
        sinks = [f"jsonl:{tmp_path}/events-{workers}.jsonl", f"mqtt://127.0.0.1:{free_tcp_port()}",
                 f"osc://127.0.0.1:{free_udp_port('127.0.0.1')}?events=motion,segment"]  # fmt: skip
        run = Run([str(data.model_path), "--source", source, "--workers", str(workers),
                   *(arg for sink in sinks for arg in ("--sink", sink))], tmp_path)  # fmt: skip
        run.wait_for("reading")
        asyncio.run(publish(topic))
        time.sleep(1.0)
        run.signal_group(signal.SIGINT)
        rc, st = run.finish()
        assert rc == 3, run.text
        figures[workers] = st
        assert st["source"]["received"] == len(numbers) + 50, run.text
        losses = st["losses"]
        assert (losses["broker_gaps"], losses["malformed"]) == (100, 50), losses
        assert st["lost"] == sum(losses[k] for k in ("malformed", "broker_gaps")), losses
        assert st["frames"] == len(numbers) and st["sessions_seen"] == 1
        events = st["events"]
        assert events > 0 and losses["unacknowledged"] == events  # (the MQTT sink's)
        assert losses["network_errors"] >= 1  # (the OSC sink's: a closed UDP port)
        lines = (tmp_path / f"events-{workers}.jsonl").read_text().splitlines()
        assert len(lines) == events  # the jsonl sink got every one
    one, two = figures[1], figures[2]
    assert {k: one[k] for k in SAME} == {k: two[k] for k in SAME}
    for k, v in one["losses"].items():
        if k != "network_errors":  # (ICMP answers to a burst can merge: at least one each)
            assert two["losses"][k] == v, k
    for st in (one, two):
        assert st["undelivered"] == st["events"] + st["losses"]["network_errors"]
    assert one["source"]["received"] == two["source"]["received"]


def send_take(port: int, rec, names: list[str], start: int, stop: int) -> None:
    """Frames ``start:stop`` of ``rec`` for each session in ``names``, each from its own
    sender socket (bound to a fixed port, so a later call is the same sender), paced."""
    from streamrec.live.codecs.osc import FlatCodec

    codec = FlatCodec(rec.positions.shape[1])
    senders = []
    try:
        for k, _ in enumerate(names):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port + 1 + k))
            s.connect(("127.0.0.1", port))
            senders.append(s)
        for i in range(start, stop):
            for name, s in zip(names, senders, strict=True):
                s.send(codec.encode(float(rec.times[i]), rec.positions[i], session=name))
            if i % 4 == 0:
                time.sleep(0.004)
    finally:
        for s in senders:
            s.close()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c on a terminal", "SIGTERM to the group"])
def test_a_signal_to_the_whole_group_stops_the_workers_cleanly(
    data: Data, tmp_path, how: str
) -> None:
    """A terminal's Ctrl-C (and systemd, ``timeout``) signal every process of the group:
    the workers leave it to the parent, which flushes them, prints the summary and
    exits 0 with every event of the take delivered; on a terminal, a status line too."""
    rec = data.take.frames(0, 1200)
    port = free_udp_port("127.0.0.1")
    out = tmp_path / "events.jsonl"
    run = Run([str(data.model_path), "--source", f"osc://127.0.0.1:{port}", "--workers", "2",
               "--sink", f"jsonl:{out}"], tmp_path, on_pty=how.startswith("ctrl"))  # fmt: skip
    run.wait_for("2 workers reading")
    send_take(port, rec, ["p1"], 0, rec.n_frames)
    if how.startswith("ctrl"):
        run.wait_for("frames/s")  # the status line, with workers too
        run.ctrl_c()
    else:
        time.sleep(1.0)
        run.signal_group(signal.SIGTERM)
    rc, st = run.finish()
    assert rc == 0, run.text
    assert "1200 frames from 1 session(s)" in run.text and st["lost"] == 0, run.text
    expected = batch(data.model, over_osc(rec), rec.times)
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(g["type"], g.get("label"), g["start"], g["end"]) for g in got] == [
        (("motion" if type(e).__name__ == "Detection" else "segment"), getattr(e, "label", None),
         pytest.approx(e.start), pytest.approx(e.end)) for e in expected
    ]  # fmt: skip


@pytest.mark.slow
def test_a_worker_that_dies_is_noticed_replaced_and_its_loss_counted(data: Data, tmp_path) -> None:
    rec = data.take.frames(0, 1600)
    names = [f"s{k}" for k in range(6)]
    port = free_udp_port("127.0.0.1")
    out = tmp_path / "events.jsonl"
    run = Run([str(data.model_path), "--source", f"osc://127.0.0.1:{port}", "--workers", "2",
               "--sink", f"jsonl:{out}"], tmp_path)  # fmt: skip
    run.wait_for("2 workers reading")
    send_take(port, rec, names, 0, 800)
    time.sleep(1.0)  # (each worker reported its figures since)
    victim = run.workers()[0]
    os.kill(victim, signal.SIGKILL)
    killed = time.monotonic()
    noticed = run.wait_for(f"(pid {victim}) died (killed by SIGKILL)")
    assert noticed - killed < 1.0, run.text
    run.wait_for("a new worker took its place")
    send_take(port, rec, names, 800, rec.n_frames)
    time.sleep(1.0)
    run.signal_group(signal.SIGINT)
    rc, st = run.finish()
    assert rc == 3 and "1 worker(s) died" in run.text, run.text
    assert st["worker_deaths"] == 1
    # every frame sent is recognized or counted lost with the dead worker
    assert st["frames"] + st["worker_lost"] == len(names) * rec.n_frames, run.text
    assert st["sessions_seen"] == len(names)
    assert out.read_text().count('"motion"') > 0  # the events of the whole run delivered


@pytest.mark.slow
def test_a_warning_of_the_workers_shared_socket_is_printed_once(data: Data, tmp_path) -> None:
    run = Run([str(data.model_path), "--source", "osc://0.0.0.0:0", "--workers", "2"], tmp_path)
    run.wait_for("2 workers reading")
    run.signal_group(signal.SIGINT)
    rc, _ = run.finish()
    assert rc == 0 and run.text.count("listening beyond this machine") == 1, run.text


def test_frames_lost_between_a_sessions_last_report_and_its_next_frame() -> None:
    """What a dead worker lost of a session: the gap in the sender's frame numbers, else
    the time gap at the session's mean frame interval."""
    ss = SessionStats(frames=11, first_time=0.0, last_time=1.0, last_number=10)
    assert ss.frames_between(1.5, 15) == 4
    assert ss.frames_between(1.1, 11) == 0
    ss.last_number = -1
    assert ss.frames_between(1.5) == 4  # (0.1 s apart)
    assert SessionStats(frames=1, first_time=0.0, last_time=0.0).frames_between(5.0) == 0


def test_the_dealer_gives_each_worker_its_sessions_from_one_sender() -> None:
    """One sender socket with eight performers (as a capture server sends): the dealer
    gives each worker's socket exactly the sessions whose hash is its own, in order; a
    frame without a session prefix is session 'default'. (SO_REUSEPORT hashed the sender:
    one worker got all eight.)"""
    import socket as so

    from streamrec.live.codecs.osc import FlatCodec
    from streamrec.live.sessions import DEFAULT_SESSION, shard_of
    from streamrec.live.workers import _Dealer, _loopback_socket

    front = so.socket(so.AF_INET, so.SOCK_DGRAM)
    front.bind(("127.0.0.1", 0))
    backs = [_loopback_socket() for _ in range(2)]
    dealer = _Dealer(front, backs, ("/streamrec/frame", "/streamrec/marker"))
    dealer.start()
    codec = FlatCodec(1)
    names = [f"p{i}" for i in range(8)] + [DEFAULT_SESSION]
    sender = so.socket(so.AF_INET, so.SOCK_DGRAM)
    try:
        for k in range(5):
            for name in names:
                session = None if name == DEFAULT_SESSION else name
                sender.sendto(codec.encode(float(k), np.zeros((1, 3)), session=session),
                              front.getsockname())  # fmt: skip
        time.sleep(0.3)
        dealer.finish()
        got: list[list[tuple[str, float]]] = [[], []]
        for i, back in enumerate(backs):
            back.setblocking(False)
            while True:
                try:
                    frame = codec.decode(back.recv(65536))
                except BlockingIOError:
                    break
                got[i].append((frame.session, frame.time))
    finally:
        sender.close()
        front.close()
        for back in backs:
            back.close()
    for i in range(2):
        mine = [n for n in names if shard_of(n, 2) == i]
        assert mine, "both workers have sessions (the test would prove nothing)"
        assert sorted({s for s, _ in got[i]}) == sorted(mine)
        for name in mine:
            assert [t for s, t in got[i] if s == name] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert dealer.dealt == [len(g) for g in got]
