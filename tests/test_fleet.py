"""A fleet that moves a gone worker's sessions (``nats://...?group=NAME``): the
membership rule, the pipeline's handover markers, and real workers on a real 3-node
``nats-server`` cluster, one of them killed mid-stream."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
from nats_server import NatsServer, nats_cluster  # noqa: F401
from test_nats import f32, publish_frames, routed
from test_pipeline import Data, ListSink, batch, key, make_data
from test_workers import assert_each_session_as_one, run_fleet

from streamrec.errors import ConfigError
from streamrec.events import Detection, Frame, Symbol
from streamrec.live.fleet import ACTIVE, LEAVING, NONE, OWN, STANDBY, Heartbeat, Membership, ranked
from streamrec.live.pipeline import run_pipeline
from streamrec.live.sources.base import SourceStats
from streamrec.live.urls import make_source
from streamrec.recognizer import Recognizer

REPO = Path(__file__).resolve().parents[1]
RATE = 0.5  # times real time: 30 x 120 Hz and 3 workers share 2 cores with the cluster
SESSIONS = [f"s{k:03d}" for k in range(300)]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


# -- the membership rule --------------------------------------------------------------


def active(me: str, others: list[str]) -> Membership:
    m = Membership(me, timeout=1.0)
    m.active = True
    for o in others:
        m.heard(Heartbeat(o, ACTIVE), 0.0)
    return m


def test_every_member_computes_the_same_owner_and_sessions_spread() -> None:
    names = ["a", "b", "c"]
    views = {me: active(me, [o for o in names if o != me]) for me in names}
    for s in SESSIONS:
        owners = [me for me, m in views.items() if m.role(s) == OWN]
        standbys = [me for me, m in views.items() if m.role(s) == STANDBY]
        assert owners == [ranked(names, s)[0]] and standbys == [ranked(names, s)[1]]
    counts = [sum(views[me].role(s) == OWN for s in SESSIONS) for me in names]
    assert min(counts) > 60, counts  # (300 sessions over 3: about 100 each)


def test_a_gone_member_moves_only_its_sessions_each_to_its_standby() -> None:
    before = {s: ranked(["a", "b", "c"], s) for s in SESSIONS}
    m = active("b", ["a", "c"])
    assert m.expire(0.5) == [] and m.heard(Heartbeat("a", ACTIVE), 0.9) is False
    assert m.expire(1.6) == ["c"]  # c silent since 0.0, a heard at 0.9
    assert m.members() == ["a", "b"]
    for s in SESSIONS:
        owner = before[s][1] if before[s][0] == "c" else before[s][0]
        assert (m.role(s) == OWN) == (owner == "b"), s
    m.heard(Heartbeat("a", LEAVING), 1.7)
    assert all(m.role(s) == OWN for s in SESSIONS)  # the last one reads them all


def test_a_joining_worker_keeps_the_frames_of_the_sessions_it_will_own() -> None:
    m = Membership("d", timeout=1.0)
    m.heard(Heartbeat("a", ACTIVE), 0.0)
    for s in SESSIONS:
        will_own = ranked(["a", "d"], s)[0] == "d"
        assert m.role(s) == (STANDBY if will_own else NONE)
    m.active = True
    assert all((m.role(s) == OWN) == (ranked(["a", "d"], s)[0] == "d") for s in SESSIONS)


@pytest.mark.parametrize(
    "payload, message",
    [
        (b"{", "Expecting"),
        (b"[1]", "JSON object"),
        (b'{"member": "", "state": "active"}', "not a name"),
        (b'{"member": "a", "state": "asleep"}', "joining, active or leaving"),
    ],
)
def test_bad_heartbeats_are_errors_naming_the_fault(payload: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Heartbeat.decode(payload)


def test_bad_fleet_options_are_config_errors() -> None:
    markers = ("a",)
    with pytest.raises(ConfigError, match="group name"):
        make_source("nats://127.0.0.1/m.*.f?group=a.b", markers)
    with pytest.raises(ConfigError, match="not both"):
        make_source("nats://127.0.0.1/m.*.f?group=g&partition=0/2", markers)
    with pytest.raises(ConfigError, match="below its timeout"):
        make_source("nats://127.0.0.1/m.*.f?group=g&heartbeat=2&timeout=1", markers)
    src = make_source("nats://127.0.0.1/m.*.f?group=g&window=4&events=out", markers)
    assert (src.group, src.window, src.events) == ("g", 4.0, "out")  # type: ignore[attr-defined]


# -- the pipeline's handover markers ----------------------------------------------------


class MarkerSource:
    """Frames and markers from a list, as a fleet's source queues them."""

    def __init__(self, items: list[Frame]) -> None:
        self.items = items
        self.stats = SourceStats()

    async def close(self) -> None:
        pass

    def __aiter__(self) -> AsyncIterator[Frame]:
        return self._gen()

    async def _gen(self) -> AsyncIterator[Frame]:
        for item in self.items:
            await asyncio.sleep(0)
            yield item


def frames(rec: Any, a: int, b: int, session: str = "p") -> list[Frame]:
    return [Frame(session, float(rec.times[i]), rec.positions[i], i) for i in range(a, b)]


def pipe(data: Data, items: list[Frame]) -> tuple[Any, ListSink]:
    sink = ListSink()
    stats = asyncio.run(run_pipeline(data.model, MarkerSource(items), [sink]))
    return stats, sink


def test_a_takeover_suppresses_the_motions_reported_before_it(data: Data) -> None:
    rec = data.take
    once = batch(data.model, rec.positions, rec.times)
    motions = [e for e in once if isinstance(e, Detection)]
    assert len(motions) >= 3
    until = motions[len(motions) // 2].end  # the gone worker had reported up to here
    stats, sink = pipe(data, [Frame.takeover("p", until), *frames(rec, 0, rec.n_frames)])
    assert stats.taken_over == 1 and stats.suppressed == sum(m.end <= until for m in motions)
    got = sink.events("p")
    assert [key(e) for e in got if isinstance(e, Detection)] == [
        key(m) for m in motions if m.end > until
    ]
    assert [key(e) for e in got if isinstance(e, Symbol)] == [
        key(e) for e in once if isinstance(e, Symbol)
    ]


def test_a_takeover_starts_no_motion_before_the_last_reported_one_of_its_label_ended(
    data: Data,
) -> None:
    """The gone worker's recognizer and the new one may place one motion's boundaries a
    little apart (they began at different frames): a replayed motion of a label that
    would start before the end the fleet reported for that label starts at it instead,
    so two motions of one label never overlap across the move; one left with nothing
    is not sent."""
    rec = data.take
    motions = [e for e in batch(data.model, rec.positions, rec.times) if isinstance(e, Detection)]
    first = motions[0]
    later = next(m for m in motions if m.end > first.end + 0.5)
    reported = {first.label: first.end, later.label: later.start + 0.25}
    _, sink = pipe(data, [Frame.takeover("p", first.end, reported), *frames(rec, 0, rec.n_frames)])
    got = [e for e in sink.events("p") if isinstance(e, Detection)]
    moved = [e for e in got if e.end == later.end and e.label == later.label]
    assert len(moved) == 1 and moved[0].start == later.start + 0.25  # (it started earlier)
    for e in got:  # nothing of a label starts before its reported end
        assert e.start >= reported.get(e.label, -math.inf) - 1e-9, e


def test_a_release_drops_the_session_unflushed_and_a_takeover_starts_afresh(data: Data) -> None:
    rec = data.take
    k = rec.n_frames // 2
    r = Recognizer(data.model)
    decided = r.update_block(rec.positions[:k], rec.times[:k])  # no flush: handed on
    assert r.flush(), "the cut must leave something pending, or the test shows nothing"
    fresh = batch(data.model, rec.positions[k:], rec.times[k:])
    items = [*frames(rec, 0, k), Frame.release("p"), Frame.takeover("p", -math.inf),
             *frames(rec, k, rec.n_frames)]  # fmt: skip
    stats, sink = pipe(data, items)
    assert stats.released == 1 and stats.taken_over == 1 and stats.suppressed == 0
    assert [key(e) for e in sink.events("p")] == [key(e) for e in decided + fresh]


def test_frames_a_takeover_replays_while_the_source_shuts_down_are_all_recognized() -> None:
    """A worker asked to stop while it takes a session over (both workers of a fleet
    stopped at once: one hands its sessions to the other) still queues the kept frames,
    and the iteration waits for them: none is dropped as "after close", none stranded."""
    import numpy as np

    from streamrec.live.sources.base import QueueSource

    kept = [Frame("s", 0.1 * i, np.zeros((1, 3))) for i in range(1, 51)]

    class Replaying(QueueSource):
        async def _open(self) -> None:
            pass

        async def _shutdown(self) -> None:  # the fleet's leave: a takeover comes in late
            await asyncio.sleep(0.05)
            for frame in kept:
                self._offer(frame, replay=True)
                await asyncio.sleep(0)

    async def go() -> tuple[list[Frame], SourceStats]:
        source = Replaying()
        await source.start()
        got: list[Frame] = []

        async def consume() -> None:
            async for frame in source:
                got.append(frame)

        reader = asyncio.create_task(consume())
        await asyncio.sleep(0.01)  # the reader waits on the empty queue
        await source.close()
        await asyncio.wait_for(reader, 5)
        return got, source.stats

    got, stats = asyncio.run(go())
    assert [f.time for f in got] == [f.time for f in kept]
    assert stats.dropped == 0


@pytest.mark.slow
def test_workers_on_server_side_partitions_receive_only_their_own(
    data: Data,
    nats_cluster: list[NatsServer],  # noqa: F811
) -> None:
    """``run --workers 2`` on ``part.*.*.frame?partitions=32`` (the cluster's mapping puts
    each session in one of 32 partitions): each worker subscribes to every other partition
    and so receives only its own sessions' frames (none skipped as foreign); every
    session's events equal one recognizer's."""
    rec = data.take.frames(0, 600)
    names = [f"q{k:02d}" for k in range(12)]

    async def feed(_: int) -> None:
        await routed(nats_cluster)
        await asyncio.sleep(0.5)
        await publish_frames(nats_cluster[0], rec, names, 0, rec.n_frames, prefix="ptest")

    servers = ",".join(s.url for s in nats_cluster)
    url = f"nats://{servers}/part.*.*.frame?partitions=32"
    stats, sink = run_fleet(2, str(data.model_path), url, feed, settle=2.0, timeout=300)
    assert stats.source.foreign == 0
    assert_each_session_as_one(stats, sink, data, rec, names, f32(rec))


# -- real workers, one killed -----------------------------------------------------------


def start_worker(model: Path, url: str, sink: str, log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "streamrec", "run", str(model), "--source", url,
             "--sink", sink, "--workers", "1", "-v"],
            cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip


@pytest.mark.parametrize("assign", ["sessions", "partitions"])
@pytest.mark.slow
def test_killing_a_worker_moves_its_sessions_and_no_motion_after_the_move_is_lost(
    data: Data,
    nats_cluster: list[NatsServer],  # noqa: F811
    tmp_path: Path,
    assign: str,
) -> None:
    """3 workers (group ``g``) on a 3-node cluster, 30 sessions at real time; one worker
    is killed (SIGKILL) halfway: its sessions go to the others within ``timeout`` +
    ``heartbeat``, and every motion one recognizer finds that ends after the kill is
    reported once, from whichever worker; no two motions of one label overlap. The group
    shares the sessions themselves, or the server's 32 partitions of them (each worker
    then receives only the partitions it reads or stands by for)."""
    rec = data.take.frames(0, 720)
    names = [f"f{k:02d}" for k in range(30)]
    servers = ",".join(s.url for s in nats_cluster)
    window, timeout, heartbeat = 4.0, 1.0, 0.25
    subject = "test.*.frame?" if assign == "sessions" else "part.*.*.frame?partitions=32&"
    prefix = "test" if assign == "sessions" else "ptest"  # (the cluster maps ptest to part)
    url = (f"nats://{servers}/{subject}group=g&heartbeat={heartbeat}&timeout={timeout}"
           f"&window={window}&events=out")  # fmt: skip
    sink = f"nats://{servers}?prefix=out"
    workers = [start_worker(data.model_path, url, sink, tmp_path / f"w{i}.log") for i in range(3)]
    got: list[dict[str, Any]] = []

    async def go() -> float:
        import nats

        await routed(nats_cluster)
        nc = await nats.connect(f"nats://{nats_cluster[1].url}")
        members: set[str] = set()

        async def beat(msg: Any) -> None:
            hb = Heartbeat.decode(msg.data)
            if hb.state == ACTIVE:
                members.add(hb.member)

        last_event = [time.monotonic()]

        async def motion(msg: Any) -> None:
            got.append(json.loads(msg.data))

        async def any_event(msg: Any) -> None:
            last_event[0] = time.monotonic()

        seen = [0]

        async def frame(msg: Any) -> None:
            seen[0] += 1

        await nc.subscribe("_streamrec.fleet.g", cb=beat)
        await nc.subscribe("out.*.motion", cb=motion)
        await nc.subscribe("out.*.*", cb=any_event)
        # the frames as the cluster delivers them (the workers' subjects, on another node)
        await nc.subscribe("test.*.frame" if assign == "sessions" else "part.*.*.frame", cb=frame)
        deadline = time.monotonic() + 120
        while len(members) < 3:  # every worker up and past its window
            assert time.monotonic() < deadline, [w.poll() for w in workers]
            await asyncio.sleep(0.1)
        half = rec.n_frames // 2
        await publish_frames(nats_cluster[0], rec, names, 0, half, RATE, prefix)
        killed_at = float(rec.times[half - 1])
        workers[0].send_signal(signal.SIGKILL)
        await publish_frames(nats_cluster[0], rec, names, half, rec.n_frames, RATE, prefix)
        # stop once the cluster has delivered every frame and the survivors are idle (2 s
        # without an event): on a loaded machine frames may still be on their way through
        # the routes, or being worked through, and a stop would drop them
        settle = time.monotonic() + 60
        while seen[0] < len(names) * rec.n_frames and time.monotonic() < settle:
            await asyncio.sleep(0.1)
        while time.monotonic() - last_event[0] < 2.0 and time.monotonic() < settle:
            await asyncio.sleep(0.1)
        for w in workers[1:]:
            w.send_signal(signal.SIGINT)
        for w in workers[1:]:
            while w.poll() is None:
                await asyncio.sleep(0.1)
        await asyncio.sleep(0.5)
        await nc.close()
        return killed_at

    killed_at = asyncio.run(asyncio.wait_for(go(), 300))
    full = [(tmp_path / f"w{i}.log").read_text() for i in range(3)]
    logs = "\n".join(text[-3000:] for text in full)
    assert [w.returncode for w in workers[1:]] == [0, 0], logs
    assert all("taking over its sessions" in text for text in full[1:]), logs
    replays = [int(n) for text in full[1:] for n in re.findall(r"taken over, (\d+) kept", text)]
    assert max(replays) > 0, logs  # (the killed worker had sessions, and they moved)
    lost = [int(re.findall(r"lost (\d+)", text)[-1]) for text in full[1:]]
    assert lost == [0, 0], logs
    received = [int(re.findall(r"received (\d+)", text)[-1]) for text in full[1:]]
    total = len(names) * rec.n_frames
    if assign == "partitions":
        # own and standby partitions only: of 3 workers, each misses about a third of the
        # sessions until the kill (after it, the two survivors read everything), so about
        # 5/6 of the frames, more or less as 30 sessions fall into the partitions
        assert all(r < total for r in received), (received, total)
    else:
        assert all(r == total for r in received), (received, total)
    once = [e for e in batch(data.model, f32(rec), rec.times) if isinstance(e, Detection)]
    after = [m for m in once if m.end > killed_at]
    assert after, "no motion ended after the kill: the test shows nothing"
    for name in names:
        mine = sorted((g for g in got if g["session"] == name), key=lambda g: g["start"])
        for m in after:
            assert any(g["label"] == m.label and iou(g, m) >= 0.5 for g in mine), (name, m, mine)
        for label in {g["label"] for g in mine}:
            same = [g for g in mine if g["label"] == label]
            for a, b in itertools.pairwise(same):
                assert b["start"] >= a["end"] - 1e-6, (name, a, b)


def iou(g: dict[str, Any], m: Detection) -> float:
    inter = min(g["end"], m.end) - max(g["start"], m.start)
    union = max(g["end"], m.end) - min(g["start"], m.start)
    return max(inter, 0.0) / union if union > 0 else 0.0
