"""Sinks: JSON lines equal ``to_json()``; OSC messages, received on a real socket and parsed
with python-osc (and liblo's ``oscdump``), have at most four typed arguments."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import select
import shutil
import socket
import subprocess
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage

from streamrec.errors import ConfigError, InputError, StreamrecError
from streamrec.events import Detection, Segment, Symbol
from streamrec.live.sinks import JsonlSink, OscSink, event_json

LIBLO_HINT = "liblo's OSC tools are missing: apt-get install -y liblo-tools"
T = TypeVar("T")

DETECTION = Detection("wave", "body", 1.25, 2.5, 0.125, 2.75, 150, 300)
SYMBOL = Symbol("right_hand", 3, 150, 180, 1.25, 1.5, 0.01, False, 190)
SEGMENT = Segment("right_hand", 150, 151, 1.25, 1.26, np.zeros((2, 3)), np.zeros(2), False, 160)
STATUS = {"type": "status", "frames": 1200, "dropped": 0}

ALL = ("motion", "segment", "candidate", "cancel")  # the OSC sink sends no segment by default


def run(coro_fn: Callable[[], Awaitable[T]], timeout: float = 10.0) -> T:
    async def main() -> T:
        async with asyncio.timeout(timeout):
            return await coro_fn()

    return asyncio.run(main())


def type_tags(data: bytes) -> str:
    """The type tag string of a raw OSC message (python-osc does not expose it)."""
    at = (data.index(b"\x00") + 4) & ~3
    return data[at + 1 : data.index(b"\x00", at)].decode()


# -- JSON lines ---------------------------------------------------------------------------


def test_jsonl_lines_equal_to_json_and_are_flushed_one_by_one(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    events: list[Any] = [DETECTION, SYMBOL, SEGMENT, STATUS]

    async def main() -> list[str]:
        seen = []
        async with JsonlSink(path) as sink:
            for event in events:
                await sink.send(event)
                seen.append(path.read_text())  # readable before close: flushed per line
            assert sink.stats.sent == len(events)
        return seen

    seen = run(main)
    assert [len(s.splitlines()) for s in seen] == [1, 2, 3, 4]
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines == [DETECTION.to_json(), SYMBOL.to_json(), SEGMENT.to_json(), STATUS]


def test_jsonl_to_stdout_names_symbols_and_appends(tmp_path: Path, capsys: Any) -> None:
    async def main() -> None:
        async with JsonlSink("-", symbol_names={3: "swing_up"}) as sink:
            await sink.send(SYMBOL)
        path = tmp_path / "log.jsonl"
        for _ in range(2):
            async with JsonlSink(path, append=True) as sink:
                await sink.send(DETECTION)
        assert len(path.read_text().splitlines()) == 2

    run(main)
    assert json.loads(capsys.readouterr().out) == SYMBOL.to_json({3: "swing_up"})


def test_jsonl_errors(tmp_path: Path) -> None:
    async def main() -> None:
        sink = JsonlSink(tmp_path / "missing" / "dir" / "x.jsonl")
        with pytest.raises(StreamrecError, match="cannot write"):
            await sink.send(DETECTION)
        async with JsonlSink(tmp_path / "ok.jsonl") as ok:
            with pytest.raises(InputError, match="cannot send"):
                await ok.send(42)  # type: ignore[arg-type]
            with pytest.raises(InputError, match="'type'"):
                await ok.send({"label": "x"})
            assert ok.stats.failed == 2
        with pytest.raises(StreamrecError, match="closed"):
            await ok.send(DETECTION)

    run(main)


def test_event_json_of_each_kind() -> None:
    assert event_json(DETECTION) == DETECTION.to_json()
    assert event_json(SYMBOL, {3: "up"})["symbol"] == "up"
    assert event_json(STATUS) == STATUS and event_json(STATUS) is not STATUS


# -- OSC -----------------------------------------------------------------------------------


def receive(n: int, send: Callable[[int], Awaitable[None]]) -> list[bytes]:
    """Datagrams received on a real loopback socket while ``send(port)`` runs."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        run(lambda: send(sock.getsockname()[1]))
        return [sock.recv(65536) for _ in range(n)]


def test_osc_sink_messages_have_at_most_four_typed_arguments() -> None:
    events: list[Any] = [
        DETECTION,
        SYMBOL,
        STATUS,
        {"type": "motion", "label": "jump", "start": 1, "end": 2, "score": 0.5},
        {"type": "segment", "part": "left_foot", "symbol": "kick", "start": 0.5, "end": 0.75},
    ]

    async def send(port: int) -> None:
        async with OscSink("127.0.0.1", port, events=ALL) as sink:
            for event in events:
                await sink.send(event)
            assert sink.stats.sent == len(events)

    datagrams = receive(len(events), send)
    messages = [OscMessage(d) for d in datagrams]
    assert all(len(m.params) <= 4 for m in messages)
    assert [(m.address, type_tags(d)) for m, d in zip(messages, datagrams, strict=True)] == [
        ("/streamrec/motion", "sfff"),
        ("/streamrec/segment", "ssff"),
        ("/streamrec/event", "ss"),
        ("/streamrec/motion", "sfff"),
        ("/streamrec/segment", "ssff"),
    ]
    assert messages[0].params == ["wave", 1.25, 2.5, 0.125]
    assert messages[1].params == ["right_hand", "right_hand:3", 1.25, 1.5]
    assert messages[1].params[1] == SYMBOL.to_json()["symbol"]
    assert messages[2].params[0] == "status" and json.loads(messages[2].params[1]) == STATUS
    assert messages[3].params == ["jump", 1.0, 2.0, 0.5]
    assert messages[4].params == ["left_foot", "kick", 0.5, 0.75]


def test_osc_full_layout_carries_decision_times_label_ids_and_float64_times() -> None:
    from streamrec.events import Cancel, Candidate, Detection

    epoch = 1_797_576_350.123456  # Unix time: float32 would round it to 128 s
    motion = Detection("wave", "body", epoch, epoch + 1.5, 0.125, epoch + 1.75)
    events: list[Any] = [
        Candidate("wave", epoch, 0.25, 0.5, epoch + 0.5), motion, SYMBOL,
        Cancel("jump", epoch + 2, epoch + 3),
    ]  # fmt: skip

    async def send(port: int) -> None:
        ids = {"jump": 0, "wave": 1}
        async with OscSink("127.0.0.1", port, layout="full", events=ALL, label_ids=ids) as sink:
            for event in events:
                await sink.send(event)

    datagrams = receive(len(events), send)
    got = [(OscMessage(d).address, type_tags(d), OscMessage(d).params) for d in datagrams]
    assert got[0] == ("/streamrec/candidate", "sidffd", ["wave", 1, epoch, 0.25, 0.5, epoch + 0.5])
    assert got[1] == ("/streamrec/motion", "siddfd",
                      ["wave", 1, epoch, epoch + 1.5, 0.125, epoch + 1.75])  # fmt: skip
    assert got[2] == ("/streamrec/segment", "ssdd", ["right_hand", "right_hand:3", 1.25, 1.5])
    assert got[3] == ("/streamrec/cancel", "sidd", ["jump", 0, epoch + 2, epoch + 3])


def test_osc_sink_sends_only_the_kinds_asked_for() -> None:
    from streamrec.live.urls import make_sink

    async def send(port: int) -> None:
        sink = make_sink(f"osc://127.0.0.1:{port}")  # default: no segments
        async with sink:
            await sink.send(SYMBOL, session="p1")
            await sink.send(DETECTION, session="p1")
        assert (sink.stats.sent, sink.stats.skipped) == (1, 1)
        only = make_sink(f"osc://127.0.0.1:{port}?events=segment&layout=full")
        async with only:
            await only.send(DETECTION, session="p1")
            await only.send(SYMBOL, session="p1")
        assert (only.stats.sent, only.stats.skipped) == (1, 1)

    first, second = (OscMessage(d) for d in receive(2, send))
    assert first.address == "/p1/streamrec/motion" and second.address == "/p1/streamrec/segment"
    with pytest.raises(ConfigError, match="events='segments' is not a comma-separated list"):
        from streamrec.live.urls import parse_sink

        parse_sink("osc://127.0.0.1:9001?events=segments")


def test_candidate_and_cancel_events_over_osc_and_jsonl(tmp_path) -> None:
    from streamrec.events import Cancel, Candidate
    from streamrec.live.sinks.jsonl import JsonlSink

    events = [Candidate("wave", 1.25, 0.125, 0.5, 2.0), Cancel("wave", 1.25, 2.5)]

    async def send(port: int) -> None:
        async with OscSink("127.0.0.1", port, events=ALL) as sink:
            for event in events:
                await sink.send(event)

    datagrams = receive(2, send)
    messages = [OscMessage(d) for d in datagrams]
    assert [(m.address, type_tags(d)) for m, d in zip(messages, datagrams, strict=True)] == [
        ("/streamrec/candidate", "sfff"),
        ("/streamrec/cancel", "sf"),
    ]
    assert messages[0].params == ["wave", 1.25, 0.125, 0.5]
    path = tmp_path / "events.jsonl"

    async def write() -> None:
        async with JsonlSink(path) as sink:
            for event in events:
                await sink.send(event)

    run(write)
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines == [
        {"type": "candidate", "label": "wave", "start": 1.25, "score": 0.125, "progress": 0.5,
         "decided_at": 2.0},
        {"type": "cancel", "label": "wave", "start": 1.25, "decided_at": 2.5},
    ]  # fmt: skip


def test_osc_sink_session_prefix_and_symbol_names() -> None:
    async def send(port: int) -> None:
        async with OscSink(
            "127.0.0.1", port, "performer2", symbol_names={3: "arc"}, events=ALL
        ) as sink:
            await sink.send(DETECTION)
            await sink.send(SYMBOL)

    a, b = (OscMessage(d) for d in receive(2, send))
    assert a.address == "/performer2/streamrec/motion"
    assert (b.address, b.params[1]) == ("/performer2/streamrec/segment", "arc")


def test_osc_sink_errors() -> None:
    with pytest.raises(ConfigError, match="session"):
        OscSink("127.0.0.1", 9001, "two/levels")
    with pytest.raises(ConfigError, match="port"):
        OscSink("127.0.0.1", 0)

    async def main() -> None:
        async with OscSink("127.0.0.1", 9) as sink:
            with pytest.raises(InputError, match="missing"):
                await sink.send({"type": "motion", "label": "x"})
            with pytest.raises(InputError, match="cannot send"):
                await sink.send(3.5)  # type: ignore[arg-type]

    run(main)


def wait_until_bound(port: int, timeout: float = 5.0) -> None:
    """Return once some process has bound UDP ``port`` (Linux: /proc/net/udp*)."""
    tables = [Path("/proc/net/udp"), Path("/proc/net/udp6")]
    if not tables[0].exists():
        time.sleep(0.5)
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for table in tables:
            with contextlib.suppress(OSError):
                for line in table.read_text().splitlines()[1:]:
                    if int(line.split()[1].rsplit(":", 1)[1], 16) == port:
                        return
        time.sleep(0.02)
    pytest.fail(f"oscdump did not bind UDP port {port} within {timeout} s")


def read_lines(fd: int, n: int, timeout: float = 5.0) -> list[str]:
    buf = b""
    deadline = time.monotonic() + timeout
    while buf.count(b"\n") < n:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            pytest.fail(f"oscdump printed {buf!r}, expected {n} lines")
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        buf += chunk
    return buf.decode().splitlines()[:n]


def test_osc_sink_events_arrive_in_oscdump() -> None:
    oscdump = shutil.which("oscdump")
    if oscdump is None:
        pytest.fail(LIBLO_HINT, pytrace=False)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = subprocess.Popen([oscdump, "-L", str(port)], stdout=subprocess.PIPE)
    try:
        wait_until_bound(port)

        async def main() -> None:
            async with OscSink("127.0.0.1", port, "live", events=ALL) as sink:
                await sink.send(DETECTION)
                await sink.send(SYMBOL)

        run(main)
        assert proc.stdout is not None
        out = read_lines(proc.stdout.fileno(), 2)
    finally:
        proc.terminate()
        proc.wait(5)
    lines = [line.split(maxsplit=1)[1] for line in out]  # drop oscdump's timetag column
    assert lines == [
        '/live/streamrec/motion sfff "wave" 1.250000 2.500000 0.125000',
        '/live/streamrec/segment ssff "right_hand" "right_hand:3" 1.250000 1.500000',
    ]


def test_osc_sink_counts_the_errors_of_its_last_datagrams_at_close() -> None:
    """Events sent just before the end to a closed UDP port: the port-unreachable answers
    come back after the last send, and close waits for them (they are undelivered)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # (closed again: nobody listens there)

    async def main() -> Any:
        sink = OscSink("127.0.0.1", port)
        async with sink:
            await sink.send(Detection("squat", "body", 1.0, 2.0, 0.1, decided_at=2.3))
        return sink.stats

    stats = asyncio.run(main())
    assert stats.sent == 1 and stats.network_errors == 1 and stats.undelivered == 1


@pytest.mark.parametrize("url", ["jsonl:{p}?events=motion", "jsonl:{p}?events=motion,cancel"])
def test_every_sink_sends_the_kinds_asked_for(tmp_path: Path, url: str) -> None:
    """``events=`` on a JSON lines sink (as on OSC, MQTT and NATS ones): the other kinds
    are left out and counted; a dict event of another type always goes."""
    from streamrec.live.urls import make_sink

    path = tmp_path / "events.jsonl"
    events: list[Any] = [DETECTION, SYMBOL, SEGMENT, STATUS]

    async def main() -> Any:
        sink = make_sink(url.format(p=path))
        assert sink.wants("motion") and not sink.wants("segment")
        async with sink:
            for event in events:
                await sink.send(event)
        return sink.stats

    stats = run(main)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line["type"] for line in lines] == ["motion", STATUS["type"]]
    assert stats.sent == 2 and stats.skipped == 2  # (the symbol and the segment)


def test_bad_event_kinds_name_the_option() -> None:
    from streamrec.live.urls import parse_sink

    for url in ("jsonl:-?events=motions", "mqtt://127.0.0.1?events=", "nats://h/?events=x"):
        with pytest.raises(ConfigError, match="events"):
            parse_sink(url)
    with pytest.raises(ConfigError, match="events must be some of"):
        JsonlSink("-", events=("motion", "gesture"))
