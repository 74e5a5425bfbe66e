"""Hostile input and faults: time jumps, floods of sessions, oversize payloads, losses
reported; real UDP sockets, a real broker and real subprocesses."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_pipeline import (
    REPO,
    Data,
    ListSink,
    assert_same,
    batch,
    key,
    make_data,
    over_osc,
    run,
    wait_received,
)

from streamrec.events import Frame
from streamrec.live.codecs.osc import FlatCodec
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sources import OscSource


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def jumped(data: Data) -> tuple[np.ndarray, np.ndarray, int]:
    """The take, then one frame 1e5 s later, then the take again from time 0 (a restart)."""
    rec = data.take
    pos = np.concatenate([rec.positions, rec.positions[-1:], rec.positions])
    times = np.concatenate([rec.times, rec.times[-1:] + 1e5, rec.times])
    return pos, times, rec.n_frames


def send_over_osc(data: Data, pos: np.ndarray, times: np.ndarray, **source: Any) -> tuple[
    PipelineStats, ListSink
]:  # fmt: skip
    codec = FlatCodec(len(data.model.markers))
    sent = [codec.encode(float(times[i]), pos[i]) for i in range(times.size)]
    return send_datagrams(data, sent, source)


def send_datagrams(
    data: Data, sent: list[bytes], source: dict[str, Any], timeout: float = 60, **pipeline: Any
) -> tuple[PipelineStats, ListSink]:
    """``sent`` over UDP into an OscSource (``source`` options) and a pipeline (``pipeline``
    options), paced a little; its stats and what its sink got."""
    sink = ListSink()

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0, **source) as src:
            task = asyncio.create_task(run_pipeline(data.model, src, [sink], stop=stop, **pipeline))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", src.port))
                for i, datagram in enumerate(sent):
                    sock.send(datagram)
                    if i % 50 == 49:
                        await asyncio.sleep(0.002)
            await wait_received(src, len(sent))
            stop.set()
            return await task

    return run(main, timeout=timeout), sink


def test_one_file_replayed_twice_gives_its_events_twice(data: Data) -> None:
    """A short take (shorter than max_gap) played again from its start: a new take, not
    frames out of order; both plays give the same events."""
    rec = data.take.frames(0, 500)  # 4.2 s
    pos = np.concatenate([rec.positions, rec.positions])
    times = np.concatenate([rec.times, rec.times])
    stats, sink = send_over_osc(data, pos, times, back_gap=0.25)
    assert stats.restarts == 1 and stats.source.lost == 0
    once = batch(data.model, over_osc(rec), rec.times)
    got = sink.events()
    assert [key(e) for e in got] == [key(e) for e in once + once]


@pytest.mark.parametrize("event", ["RT From File Started", 3, "/qtm/no_data"])
def test_a_qtm_take_end_flushes_the_session_and_the_next_take_starts_afresh(
    data: Data, event: str | int
) -> None:
    """QTM says a take ended (a playback or capture started, or no data): the session's
    recognizer is flushed there, and the next take, its clock back at 0, is a new stream
    without waiting for the clock check. Played twice: its events twice, nothing lost."""
    from streamrec.live.codecs.osc import QtmCodec, encode_message

    rec = data.take.frames(0, 500)
    codec = QtmCodec(data.model.markers)
    play = [codec.encode(float(rec.times[i]), rec.positions[i], frame=i) for i in range(500)]
    if event == "/qtm/no_data":
        end = encode_message("/qtm/no_data", "", [])
    else:
        end = encode_message("/qtm/event", "i" if isinstance(event, int) else "s", [event])
    stats, sink = send_datagrams(data, [*play, end, *play], {"layout": "qtm", "back_gap": 1e6})
    assert stats.takes_ended == 1 and stats.source.takes_ended == 1
    assert stats.restarts == 0 and stats.source.lost == 0 and stats.source.ignored == 1
    got = [codec.decode(d) for d in play]  # what the source reads: mm float32, µs clock
    once = batch(data.model, np.stack([g.positions for g in got]), np.array([g.time for g in got]))
    assert [key(e) for e in sink.events()] == [key(e) for e in once + once]


def test_other_qtm_events_end_no_take() -> None:
    from streamrec.live.codecs.osc import qtm_take_end

    assert qtm_take_end("/qtm/event", ["Capture Stopped"]) == "QTM event Capture Stopped"
    assert qtm_take_end("/qtm/event", ["capture_started"]) == "QTM event Capture Started"
    assert qtm_take_end("/qtm/event", [9]) == "QTM event RT From File Stopped"
    for params in (["Trigger"], [16], [1.5], []):
        assert qtm_take_end("/qtm/event", params) == ""
    assert qtm_take_end("/qtm/cmd_res", ["Ok"]) == ""


def test_a_time_jump_and_a_restarted_take_cost_o1_and_lose_nothing(data: Data) -> None:
    """The exact frames that froze the loop for 22 s: one frame +1e5 s ahead, then the
    sender's clock starts again from 0. The lone frame is an outlier (the next one does
    not go on from it), the restart a new stream; every other frame is taken."""
    pos, times, n = jumped(data)
    stats, sink = send_over_osc(data, pos, times)
    src = stats.source
    assert (src.outlier, src.accepted, src.lost) == (1, times.size - 1, 1)
    assert stats.frames == times.size - 1 and stats.rejected == 0
    assert stats.restarts == 1 and stats.sessions["default"].restarts == 1
    keep = np.arange(times.size) != n
    assert_same(sink.events(), batch(data.model, over_osc_all(pos[keep]), times[keep]))
    # the same as the two takes recognized alone
    parts = [batch(data.model, over_osc_all(pos[a:b]), times[a:b]) for a, b in
             ((0, n), (n + 1, 2 * n + 1))]  # fmt: skip
    motions = [e for e in sink.events() if type(e).__name__ == "Detection"]
    assert len(motions) == sum(type(e).__name__ == "Detection" for p in parts for e in p)


@pytest.mark.parametrize("jump", [1e5, -1e5, 7.0])
def test_a_lone_frame_with_a_wild_time_is_dropped_and_changes_nothing(
    data: Data, jump: float
) -> None:
    rec = data.take
    times = rec.times.copy()
    times[1000] += jump  # one corrupt time mid-stream, either way
    stats, sink = send_over_osc(data, rec.positions, times)
    assert stats.source.outlier == 1 and stats.restarts == 0
    keep = np.arange(rec.n_frames) != 1000
    assert_same(sink.events(), batch(data.model, over_osc(rec)[keep], rec.times[keep]))


def test_a_jump_at_the_end_of_the_stream_is_kept(data: Data) -> None:
    """Nothing after it said it was wrong: the held frame goes to the recognizer."""
    rec = data.take.frames(0, 800)
    times = rec.times.copy()
    times[-1] += 100.0
    stats, _ = send_over_osc(data, rec.positions, times)
    assert stats.source.outlier == 0 and stats.frames == rec.n_frames
    assert stats.restarts == 1


def over_osc_all(pos: np.ndarray) -> np.ndarray:
    return pos.astype(np.float32).astype(np.float64)


@pytest.mark.slow
def test_sigint_is_honoured_after_a_time_jump(data: Data, tmp_path: Path) -> None:
    """``streamrec run`` on UDP; a frame jumps 1e6 s ahead mid-stream, then SIGINT: the
    process exits 0 within seconds (it used to block for minutes and grow to 2 GB)."""
    port_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port_sock.bind(("127.0.0.1", 0))
    port = port_sock.getsockname()[1]
    port_sock.close()
    err_path = tmp_path / "err.txt"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    rec = data.take.frames(0, 1200)
    codec = FlatCodec(len(data.model.markers))
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec.cli", "run", str(data.model_path),
             "--source", f"osc://127.0.0.1:{port}", "--sink", f"jsonl:{tmp_path / 'e.jsonl'}"],
            stdout=subprocess.DEVNULL, stderr=err, env=env,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 30
            while "reading" not in err_path.read_text() and time.monotonic() < deadline:
                time.sleep(0.05)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", port))
                for i in range(rec.n_frames):
                    t = float(rec.times[i]) + (1e6 if i >= 600 else 0.0)
                    sock.send(codec.encode(t, rec.positions[i]))
                    if i % 100 == 99:
                        time.sleep(0.01)
            time.sleep(0.5)
            t0 = time.monotonic()
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
            waited = time.monotonic() - t0
        finally:
            if proc.poll() is None:
                proc.kill()
    text = err_path.read_text()
    assert proc.returncode == 0, text
    assert waited < 5, text
    assert f"{rec.n_frames} frames from 1 session(s)" in text, text


@pytest.mark.parametrize("back", [0.2, 1.0, 10.0])
def test_a_clock_going_back_is_out_of_order_within_back_gap_and_a_new_take_beyond(
    data: Data, back: float
) -> None:
    """``back_gap`` 0.25 s here (ten frames at 120 Hz, at least 0.25 s)."""
    rec = data.take.frames(0, 600)
    codec = FlatCodec(len(data.model.markers))
    t = rec.times.copy()
    t[300:] -= t[300] - (t[299] - back)  # the clock steps back by `back` seconds
    sent = [codec.encode(float(t[i]), rec.positions[i]) for i in range(rec.n_frames)]

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        async with OscSource(data.model.markers, port=0, max_gap=5.0, back_gap=0.25) as source:
            task = asyncio.create_task(run_pipeline(data.model, source, [], stop=stop, max_gap=5))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", source.port))
                for datagram in sent:
                    sock.send(datagram)
                    await asyncio.sleep(0)
            await wait_received(source, len(sent))
            stop.set()
            return await task

    stats = run(main)
    if back < 0.25:
        assert stats.restarts == 0 and stats.source.out_of_order > 0
        late = stats.source.out_of_order + stats.source.duplicate
        assert stats.frames + late == rec.n_frames
    else:
        assert stats.restarts == 1 and stats.source.out_of_order == 0
        assert stats.frames == rec.n_frames


# -- limits ---------------------------------------------------------------------------


def test_a_flood_of_sessions_keeps_max_sessions_live_and_flushes_the_evicted(data: Data) -> None:
    """Every one-frame session beyond ``max_sessions`` evicts the least recently active
    (flushed first); the performer who keeps sending is never evicted and loses nothing."""
    rec = data.take
    codec = FlatCodec(len(data.model.markers))
    frames = []
    for i in range(rec.n_frames):
        frames.append(codec.encode(float(rec.times[i]), rec.positions[i], session="alice"))
        if i % 4 == 0:  # a flood: a new session every 4th frame, one frame each
            frames.append(codec.encode(0.0, rec.positions[i], session=f"flood{i}"))
    stats, sink = send_datagrams(data, frames, {}, timeout=90, max_sessions=8)
    n_flood = sum(1 for i in range(rec.n_frames) if i % 4 == 0)
    assert stats.source.lost == 0 and stats.frames == len(frames)
    assert stats.evicted == n_flood + 1 - 8
    assert len(stats.sessions) <= 4 * 8
    assert stats.sessions_seen == n_flood + 1  # (counters kept of a few, every one counted)
    assert f"from {n_flood + 1} session(s)" in stats.summary()
    assert stats.sessions["alice"].recognizers == 1
    assert_same(sink.events("alice"), batch(data.model, over_osc(rec), rec.times))


def test_oversize_payloads_are_refused_before_parsing(data: Data) -> None:
    codec = FlatCodec(len(data.model.markers))
    good = [codec.encode(0.01 * (i + 1), data.take.positions[i]) for i in range(20)]

    async def main() -> OscSource:
        source = OscSource(data.model.markers, port=0, max_payload=len(good[0]))
        async with source:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.connect(("127.0.0.1", source.port))
                for i, datagram in enumerate(good):
                    sock.send(datagram)
                    if i == 10:
                        sock.send(datagram + b"\x00" * 4000)
            await wait_received(source, 21)
        return source

    source = run(main)
    assert (source.stats.oversize, source.stats.accepted, source.stats.lost) == (1, 20, 1)


def test_osc_bundles_nested_too_deep_or_too_long_are_malformed() -> None:
    from streamrec.limits import MAX_BUNDLE_DEPTH, MAX_BUNDLE_ELEMENTS
    from streamrec.live.codecs.osc import OscDecodeError, encode_bundle, encode_message, make_codec

    codec = make_codec("markers", ("a", "b"))
    msg = encode_message("/streamrec/marker/a", "fff", [1.0, 2.0, 3.0])
    deep = encode_bundle([msg], 1.0)
    for _ in range(MAX_BUNDLE_DEPTH - 1):
        deep = encode_bundle([deep], 1.0)
    assert codec.decode(deep).positions[0].tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(OscDecodeError, match="nested deeper than"):
        codec.decode(encode_bundle([deep], 1.0))
    with pytest.raises(OscDecodeError, match="more than 4096 elements"):
        codec.decode(encode_bundle([msg] * (MAX_BUNDLE_ELEMENTS + 1), 1.0))
    # 16,000 levels of nesting in one datagram: refused, no RecursionError
    wall = b""
    for _ in range(3000):
        wall = encode_bundle([wall], 1.0) if wall else encode_bundle([msg], 1.0)
    with pytest.raises(OscDecodeError):
        codec.decode(wall)


def test_bundle_limits_are_options_of_the_source() -> None:
    from streamrec.live.codecs.osc import encode_bundle, encode_message
    from streamrec.live.urls import make_source

    msg = encode_message("/streamrec/marker/a", "fff", [1.0, 2.0, 3.0])
    nested = encode_bundle([encode_bundle([msg], 1.0)], 1.0)

    async def main() -> tuple[int, int]:
        strict = make_source("osc://127.0.0.1:0?layout=markers&max_bundle_depth=1", ("a",))
        loose = make_source("osc://127.0.0.1:0?layout=markers", ("a",))
        async with strict, loose:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.sendto(nested, ("127.0.0.1", strict.port))
                sock.sendto(nested, ("127.0.0.1", loose.port))
            await wait_received(strict, 1)
            await wait_received(loose, 1)
        return strict.stats.malformed, loose.stats.accepted

    assert run(main) == (1, 1)


# -- one rule for session names ----------------------------------------------------------


@pytest.mark.parametrize("name", ["a b", "*", "[x]", "a,b", "a+b", "a#b", "", "x" * 65, "é"])
def test_every_source_and_sink_refuses_the_same_session_names(name: str) -> None:
    from streamrec.errors import ConfigError, InputError
    from streamrec.live.codecs.osc import OscDecodeError, make_codec
    from streamrec.live.sessions import check_session, session_problem
    from streamrec.live.sinks.mqtt import MqttSink
    from streamrec.live.sinks.osc import SessionOscSink
    from streamrec.live.urls import parse_source

    assert session_problem(name) is not None
    with pytest.raises(ConfigError, match="breaks the rule"):
        check_session(name)
    codec = make_codec("flat", ("a",))
    raw = (b"/" + name.encode() + b"/streamrec/frame\x00").ljust(4 * 40, b"\x00")
    with pytest.raises(OscDecodeError):
        codec.decode(raw)
    with pytest.raises((ConfigError, InputError)):
        MqttSink().topic("motion", name)
    sink = SessionOscSink()
    with pytest.raises((ConfigError, InputError)):
        sink._prefix(name)
    with pytest.raises(ConfigError):
        parse_source(f"file:x.csv?session={name}")


@pytest.mark.parametrize("name", ["default", "p07", "alice.smith", "take-2_b", "X" * 64])
def test_valid_session_names_pass_everywhere(name: str) -> None:
    from streamrec.live.codecs.osc import make_codec
    from streamrec.live.sessions import check_session
    from streamrec.live.sinks.mqtt import MqttSink

    assert check_session(name) == name
    codec = make_codec("flat", ("a",))
    frame = codec.decode(codec.encode(1.0, np.zeros((1, 3)), session=name))
    assert frame.session == name
    assert MqttSink().topic("motion", name) == f"streamrec/{name}/motion"


# -- every loss reported ------------------------------------------------------------------


@pytest.mark.slow
def test_undelivered_events_make_run_exit_3_and_the_summary_names_them(
    data: Data, capsys: pytest.CaptureFixture[str]
) -> None:
    """An MQTT sink whose broker never answers: every event stays unacknowledged. The
    summary says so by cause and ``streamrec run`` exits 3 (it said "sink failures 0" and
    exited 0)."""
    from mqtt_broker import free_port

    from streamrec.cli import main as cli_main

    port = free_port()
    src = f"file:{data.take_path}?rate=0"
    code = cli_main(["run", str(data.model_path), "--source", src, "--sink",
                     f"mqtt://127.0.0.1:{port}", "--sink", "jsonl:-"])  # fmt: skip
    captured = capsys.readouterr()
    n_events = len(batch(data.model, data.take.positions, data.take.times))
    assert code == 3, captured.err
    assert f"events undelivered {n_events} (" in captured.err
    assert f"unacknowledged {n_events}" in captured.err
    assert f"{n_events} accepted event(s) were not delivered" in captured.err
    assert len(captured.out.splitlines()) == n_events  # the other sink delivered all


def test_summary_names_every_loss_cause(data: Data) -> None:
    from streamrec.live.pipeline import PipelineStats, SinkReport
    from streamrec.live.sources.mqtt import MqttSourceStats

    stats = PipelineStats(
        rejected=2,
        kernel_drops=5,
        source=MqttSourceStats(
            malformed=1, oversize=3, dropped=4, out_of_order=6, duplicate=7, skipped=8, outlier=9
        ),
        sinks=[SinkReport("a", failed=1, dropped=2), SinkReport("b", unsent=3, network_errors=4)],
    )
    line = stats.summary()
    expected = [
        "malformed 1", "oversize 3", "queue full 4", "out of order 6", "duplicate 7", "outlier 9",
        "kernel 5", "broker gaps 8", "rejected 2", "events undelivered 10",
        "sink failed 1", "sink dropped 2", "unacknowledged 3", "network errors 4",
    ]  # fmt: skip
    for text in expected:
        assert text in line, (text, line)
    assert stats.undelivered == 10 and stats.losses()["broker_gaps"] == 8


def test_osc_sink_with_nobody_listening_counts_network_errors_and_exits_3(
    data: Data, capsys: pytest.CaptureFixture[str]
) -> None:
    """ICMP "port unreachable" for the events a UDP sink sent: reported, exit status 3."""
    from streamrec.cli import main as cli_main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nobody listens there
    src = f"file:{data.take_path}?rate=0"
    code = cli_main(["run", str(data.model_path), "--source", src, "--sink",
                     f"osc://127.0.0.1:{port}"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3, err
    match = re.search(r"network errors (\d+)", err)
    assert match and int(match.group(1)) > 0, err


@pytest.mark.slow
def test_a_broker_that_never_answers_ends_run_after_connect_timeout(
    data: Data, capsys: pytest.CaptureFixture[str]
) -> None:
    """It used to retry for ever with no word on a terminal-less run."""
    from mqtt_broker import free_port

    from streamrec.cli import main as cli_main

    port = free_port()
    code = cli_main(["run", str(data.model_path), "--source",
                     f"mqtt://127.0.0.1:{port}/t/+/frame?connect_timeout=1"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2, err
    assert "no broker answered within connect_timeout=1 s" in err
    from streamrec.errors import ConfigError
    from streamrec.live.urls import parse_source

    with pytest.raises(ConfigError, match="connect_timeout='0' is not a number of seconds"):
        parse_source("mqtt://h/t/+/f?connect_timeout=0")


def test_an_mqtt_sink_that_never_connects_fails_after_connect_timeout() -> None:
    from mqtt_broker import free_port

    from streamrec.errors import SinkError
    from streamrec.events import Detection
    from streamrec.live.sinks.mqtt import MqttSink

    sink = MqttSink("127.0.0.1", free_port(), connect_timeout=0.5, reconnect_interval=0.1,
                    max_reconnect_interval=0.2, close_timeout=0.5)  # fmt: skip

    async def main() -> None:
        async with sink:
            await sink.send(Detection("squat", "body", 0.0, 1.0, 0.1, 1.2))
            await asyncio.sleep(1.5)
            with pytest.raises(SinkError, match=r"connect_timeout=0\.5 s"):
                await sink.send(Detection("squat", "body", 2.0, 3.0, 0.1, 3.2))

    with pytest.raises(SinkError):  # closing reports the failure too
        asyncio.run(main())
    assert sink.stats.unsent == 1 and sink.stats.failed == 0


# -- found in review ------------------------------------------------------------------------


def test_a_layout_with_double_marker_arguments_is_never_read_as_float32() -> None:
    """All-zero doubles read the same as float32 words; the next frame must not."""
    from streamrec.live.codecs.osc import encode_bundle, encode_message, make_codec

    codec = make_codec("markers", ("a",))
    for vals in ([0.0, 0.0, 0.0], [1.5, 2.5, 3.5]):
        frame = encode_message("/streamrec/frame", "id", [1, 1.0 + vals[0]])
        data = encode_bundle([frame, encode_message("/streamrec/marker/a", "ddd", vals)], None)
        assert codec.decode(data).positions[0].tolist() == vals


def test_a_corrupt_time_a_little_in_the_past_is_an_outlier_not_a_take() -> None:
    """10.0, 10.01, then 9.0 (beyond back_gap), then 10.02: 9.0 is the outlier."""
    from streamrec.live.sources.base import QueueSource

    class Fed(QueueSource):
        async def _open(self) -> None:
            pass

    async def main() -> tuple[list[float], int]:
        source = Fed(back_gap=0.25)
        async with source:
            for t in (10.0, 10.01, 9.0, 10.02, 10.03):
                source._offer(Frame("p", t, np.zeros((1, 3))))
        got = [f.time async for f in source]
        return got, source.stats.outlier

    assert run(main) == ([10.0, 10.01, 10.02, 10.03], 1)


def test_frames_that_cannot_be_taken_make_no_session_and_evict_none(data: Data) -> None:
    from test_pipeline import ListSource, frames_of

    from streamrec.events import Frame as F

    rec = data.take.frames(0, 600)
    alice = frames_of(rec, "alice")
    far = np.full((len(data.model.markers), 3), 5e4)  # 50 km: rejected
    junk = [F(f"bad{i}", 1.0, far) for i in range(40)]
    sink = ListSink()

    async def main() -> PipelineStats:
        stream = alice[:300] + junk + alice[300:]
        return await run_pipeline(data.model, ListSource(stream), [sink], max_sessions=2)

    stats = run(main)
    assert stats.rejected == 40 and stats.evicted == 0
    assert set(stats.sessions) == {"alice"} and stats.sessions["alice"].recognizers == 1


def test_a_small_max_gap_does_not_restart_on_the_first_frames(data: Data) -> None:
    from streamrec.recognizer import Recognizer

    rec = data.take.frames(0, 300)
    r = Recognizer(data.model, max_gap=0.5)
    r.update_block(rec.positions, rec.times)
    assert r.restarts == 0


def test_record_sink_writes_one_file_per_take_of_a_restarted_clock(
    data: Data, tmp_path: Path
) -> None:
    from test_pipeline import ListSource, frames_of

    from streamrec.formats import read_recording
    from streamrec.live.sinks.record import RecordSink

    rec = data.take.frames(0, 300)
    stream = frames_of(rec, "p1") + frames_of(rec, "p1") + frames_of(rec, "p2")
    sink = RecordSink(tmp_path / "take.npz", data.model.markers, data.model.fps)

    async def main() -> PipelineStats:
        return await run_pipeline(data.model, ListSource(stream), [sink])

    stats = run(main)
    assert stats.restarts == 1
    names = sorted(p.name for p in sink.files)
    assert names == ["take.p1.2.npz", "take.p1.npz", "take.p2.npz"]
    for name in names:
        assert read_recording(tmp_path / name).n_frames == 300
    assert not (tmp_path / "take.npz").exists()


def test_two_subjects_in_one_recording_are_a_clear_error() -> None:
    from streamrec.errors import ConfigError
    from streamrec.skeleton import load_skeleton

    sk = load_skeleton("kinect-v1")
    names = [m for names in sk.points.values() for m in names]
    both = [f"A:{m}" for m in names] + [f"B:{m}" for m in names]
    with pytest.raises(ConfigError, match="two subjects"):
        sk.bind(both)


def test_frames_that_waited_longer_than_max_lag_are_shed_and_counted(data: Data) -> None:
    """Load shedding: frames whose receipt lies more than max_lag back (a consumer that fell
    behind) are dropped unprocessed, counted per session and in the losses; the rest are
    recognized as if the shed ones never came."""
    from test_pipeline import frames_of

    from streamrec.live.sources.base import SourceStats

    rec = data.take.frames(0, 1200)
    frames = frames_of(rec)
    now = time.perf_counter()
    stale = range(400, 700)  # these waited 5 s

    class Stale:
        stats = SourceStats()

        async def close(self) -> None:
            pass

        def __aiter__(self):
            return self._gen()

        async def _gen(self):
            for i, f in enumerate(frames):
                self.stats.received += 1
                self.stats.accepted += 1
                got = now - 5.0 if i in stale else time.perf_counter()
                yield Frame(f.session, f.time, f.positions, f.frame, got)

    sink = ListSink()
    stats = run(lambda: run_pipeline(data.model, Stale(), [sink], max_lag=1.0))
    assert stats.shed == len(stale) and stats.sessions["default"].shed == len(stale)
    assert stats.losses()["shed"] == len(stale) and stats.lost >= len(stale)
    assert f"shed {len(stale)}" in stats.summary()
    keep = np.array([i not in stale for i in range(rec.n_frames)])
    assert_same(sink.events(), batch(data.model, rec.positions[keep], rec.times[keep]))
    with pytest.raises(Exception, match="max_lag"):
        run(lambda: run_pipeline(data.model, Stale(), [sink], max_lag=-1.0))
