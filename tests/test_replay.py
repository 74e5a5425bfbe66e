"""Replay: the ReplaySource, the MQTT frame payloads and ``python tools/replay`` end to end
(subprocess -> real UDP / a real Mosquitto broker -> our decoders)."""

from __future__ import annotations

import asyncio
import functools
import importlib.util
import json
import math
import subprocess
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from types import ModuleType
from typing import TypeVar

import aiomqtt
import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, SecureBroker, mosquitto, secure_broker  # noqa: F401
from nats_server import NatsServer, nats_server  # noqa: F401
from virtual_clock import run_virtual

from streamrec.errors import ConfigError, InputError
from streamrec.events import Frame
from streamrec.formats import write_recording
from streamrec.live.codecs.frames import (
    FrameDecodeError,
    binary_frame_size,
    decode_binary_frame,
    decode_json_frame,
    encode_binary_frame,
    encode_json_frame,
)
from streamrec.live.sources import OscSource, ReplaySource
from streamrec.recording import Recording
from streamrec.testing import random_motion

REPO = Path(__file__).resolve().parents[1]
T = TypeVar("T")


def run(coro_fn: Callable[[], Awaitable[T]], timeout: float = 15.0) -> T:
    async def main() -> T:
        async with asyncio.timeout(timeout):
            return await coro_fn()

    return asyncio.run(main())


@pytest.fixture(scope="module")
def take24() -> Recording:
    """A 24-marker take, 1 s at 120 Hz, irregular times (skipped frames), with gaps."""
    return random_motion(7, n_frames=120, n_parts=24, jitter_times=True)


async def collect(source: ReplaySource | OscSource, n: int | None = None) -> list[Frame]:
    frames = []
    async for frame in source:
        frames.append(frame)
        if n is not None and len(frames) == n:
            break
    return frames


# -- ReplaySource -----------------------------------------------------------------------


def test_replay_yields_every_frame_with_the_recordings_times(take24: Recording) -> None:
    async def main() -> tuple[list[Frame], float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        async with ReplaySource(take24, rate=None, session="p1") as source:
            frames = await collect(source)
        return frames, loop.time() - t0

    frames, waited = run_virtual(main)
    assert len(frames) == take24.n_frames and waited == 0.0  # rate None: no waiting
    np.testing.assert_array_equal([f.time for f in frames], take24.times)
    np.testing.assert_array_equal(np.stack([f.positions for f in frames]), take24.positions)
    assert [f.frame for f in frames] == list(range(take24.n_frames))
    assert {f.session for f in frames} == {"p1"}


def test_replay_paces_at_rate_times_real_time() -> None:
    rec = random_motion(1, n_frames=61, n_parts=1)  # 0.5 s at 120 Hz

    async def main() -> tuple[float, list[float]]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        source = ReplaySource(rec, rate=2.0)
        lags = []
        async for frame in source:
            lags.append(loop.time() - t0 - frame.time / 2.0)
        return loop.time() - t0, lags

    elapsed, lags = run_virtual(main)  # (virtual time: the schedule itself, exactly)
    np.testing.assert_allclose(elapsed, rec.duration / 2.0, rtol=0, atol=1e-6)
    assert min(lags) >= -1e-6  # never early
    assert max(lags) <= 1e-6  # nor late: each frame at its due time


def test_replay_loop_shifts_times_by_duration_plus_one_frame() -> None:
    rec = random_motion(2, n_frames=10, n_parts=2)

    async def main() -> list[Frame]:
        async with ReplaySource(rec, rate=None, loop=True) as source:
            return await collect(source, 25)

    frames = run(main)
    times = np.array([f.time for f in frames])
    period = rec.duration + 1 / rec.fps
    expected = np.concatenate([rec.times, rec.times + period, rec.times[:5] + 2 * period])
    np.testing.assert_allclose(times, expected, rtol=0, atol=1e-12)
    assert np.all(np.diff(times) > 0)
    assert [f.frame for f in frames] == list(range(25))
    np.testing.assert_array_equal(frames[13].positions, rec.positions[3])


def test_replay_close_stops_a_waiting_iteration_and_reads_paths(tmp_path: Path) -> None:
    rec = random_motion(3, n_frames=240, n_parts=3)
    path = tmp_path / "take.npz"
    write_recording(path, rec)

    async def main() -> tuple[list[Frame], float]:
        source = ReplaySource(path, rate=0.01, markers=["m2", "m0"])  # 1 frame / 0.8 s
        frames: list[Frame] = []

        async def consume() -> None:
            frames.extend(await collect(source))

        loop = asyncio.get_running_loop()
        task = asyncio.create_task(consume())
        await asyncio.sleep(0.1)
        t0 = loop.time()
        await source.close()
        await task
        return frames, loop.time() - t0

    frames, waited = run_virtual(main)
    assert len(frames) == 1 and waited == 0.0  # woken at once, not at the next due time
    np.testing.assert_array_equal(frames[0].positions, rec.positions[0][[2, 0]])


def test_replay_bad_options() -> None:
    rec = random_motion(4, n_frames=5, n_parts=1)
    for rate in (0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="rate"):
            ReplaySource(rec, rate=rate)
    with pytest.raises(ConfigError, match="session"):
        ReplaySource(rec, session="")


# -- MQTT frame payloads ----------------------------------------------------------------------


def _frame(n: int = 24, number: int = 150) -> tuple[Frame, tuple[str, ...]]:
    rng = np.random.default_rng(n)
    pos = rng.normal(size=(n, 3))
    pos[1] = np.nan
    return Frame("s", 1.2345678901234, pos, number), tuple(f"M{i}" for i in range(n))


def test_json_payload_round_trip() -> None:
    frame, markers = _frame()
    payload = encode_json_frame(frame, markers)
    obj = json.loads(payload)
    assert set(obj) == {"time", "frame", "markers"} and obj["markers"]["M1"] is None
    assert obj["markers"]["M0"] == frame.positions[0].tolist()
    decoded, unknown = decode_json_frame(payload, markers, session="p3", received=9.0)
    assert unknown == ()
    assert (decoded.session, decoded.time, decoded.frame, decoded.received) == (
        "p3", frame.time, 150, 9.0
    )  # fmt: skip
    np.testing.assert_array_equal(decoded.positions, frame.positions)


def test_json_payload_unknown_absent_and_bad() -> None:
    markers = ("a", "b", "c")
    decoded, unknown = decode_json_frame(
        '{"time": 2, "markers": {"a": [1, 2, 3], "zz": [0, 0, 0], "c": null}, "x": 1}', markers
    )
    assert unknown == ("zz",) and decoded.frame == -1 and decoded.time == 2.0
    assert np.isnan(decoded.positions[1:]).all()
    cases: list[tuple[bytes | str, str]] = [
        (b"\xff\xfe", "not JSON"),
        ("[1, 2]", "JSON object"),
        ('{"markers": {}}', "'time'"),
        ('{"time": NaN, "markers": {}}', "'time'"),
        ('{"time": true, "markers": {}}', "'time'"),
        ('{"time": 1, "frame": 1.5, "markers": {}}', "'frame'"),
        ('{"time": 1, "markers": []}', "'markers'"),
        ('{"time": 1, "markers": {"a": [1, 2]}}', "marker 'a'"),
        ('{"time": 1, "markers": {"a": [1, "2", 3]}}', "marker 'a'"),
        ('{"time": 1, "markers": {"a": [1, Infinity, 3]}}', "infinite"),
    ]
    for payload, reason in cases:
        with pytest.raises(FrameDecodeError, match=reason):
            decode_json_frame(payload, markers)


def test_binary_payload_layout_and_round_trip() -> None:
    frame, markers = _frame()
    payload = encode_binary_frame(frame)
    assert len(payload) == binary_frame_size(24) == 306
    assert payload[:4] == b"SRF1"
    assert int.from_bytes(payload[4:8], "little") == 150
    assert np.frombuffer(payload[8:16], "<f8")[0] == frame.time
    assert int.from_bytes(payload[16:18], "little") == 24
    np.testing.assert_array_equal(
        np.frombuffer(payload[18:], "<f4").reshape(24, 3), frame.positions.astype(np.float32)
    )
    decoded, unknown = decode_binary_frame(payload, markers, session="p")
    assert unknown == () and decoded.session == "p" and decoded.frame == 150
    assert decoded.time == frame.time
    np.testing.assert_array_equal(decoded.positions, frame.positions.astype(np.float32))
    none, _ = decode_binary_frame(encode_binary_frame(Frame("s", 0.5, np.zeros((2, 3)))), 2)
    assert none.frame == -1


def test_binary_payload_errors() -> None:
    frame, markers = _frame(3)
    payload = encode_binary_frame(frame)
    for bad, reason in [
        (payload[:10], "truncated"),
        (b"XXXX" + payload[4:], "magic"),
        (payload[:-1], "bytes, expected"),
        (payload + b"\x00", "bytes, expected"),
        (payload[:8] + np.float64(np.nan).tobytes() + payload[16:], "time"),
    ]:
        with pytest.raises(FrameDecodeError, match=reason):
            decode_binary_frame(bad, markers)
    with pytest.raises(FrameDecodeError, match="the model has 4"):
        decode_binary_frame(payload, 4)
    with pytest.raises(InputError, match="frame number"):
        encode_binary_frame(Frame("s", 0.0, np.zeros((1, 3)), -5))


# -- python tools/replay -----------------------------------------------------------------


@functools.cache
def tool_module() -> ModuleType:
    """``tools/replay/__main__.py`` imported in-process (for fast option tests)."""
    spec = importlib.util.spec_from_file_location("replay_tool", REPO / "tools/replay/__main__.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def replay_tool(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "tools/replay", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=20,
    )


async def replay_into(source: OscSource, n: int, *args: str) -> tuple[list[Frame], int, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "tools/replay", *args, cwd=REPO, stderr=asyncio.subprocess.PIPE
    )
    frames = await collect(source, n)
    _, err = await proc.communicate()
    assert proc.returncode is not None
    return frames, proc.returncode, err.decode()


@pytest.mark.parametrize("layout", ["flat", "markers", "qtm"])
def test_replay_tool_over_osc_delivers_every_frame_with_the_recordings_times(
    tmp_path: Path, take24: Recording, layout: str
) -> None:
    path = tmp_path / "take.npz"
    write_recording(path, take24)

    async def main() -> tuple[list[Frame], int, str, OscSource]:
        async with OscSource(take24.markers, port=0, layout=layout) as source:
            url = f"osc://127.0.0.1:{source.port}?layout={layout}"
            got = await replay_into(source, take24.n_frames, str(path), "--to", url, "--rate", "0")
        return (*got, source)

    frames, code, err, source = run(main)
    assert code == 0, err
    assert f"sent {take24.n_frames} frames" in err
    assert source.stats.accepted == take24.n_frames and source.stats.lost == 0
    times = np.array([f.time for f in frames])
    sent = take24.positions.astype(np.float32).astype(np.float64)
    got = np.stack([f.positions for f in frames])
    if layout == "qtm":  # microsecond timestamps, millimetres
        np.testing.assert_allclose(times, take24.times, rtol=0, atol=0.6e-6)
        np.testing.assert_allclose(got, take24.positions, rtol=0, atol=1e-6)
        assert np.array_equal(np.isnan(got), np.isnan(sent))
    else:
        np.testing.assert_array_equal(times, take24.times)
        np.testing.assert_array_equal(got, sent)
    if layout != "flat":
        assert [f.frame for f in frames] == list(range(take24.n_frames))


@pytest.mark.parametrize("layout", ["kinectv2osc", "osceleton"])
def test_replay_tool_sends_what_the_kinect_bridges_send(
    tmp_path: Path, take24: Recording, layout: str
) -> None:
    """``tools/replay ... --to osc://...?layout=kinectv2osc|osceleton`` stands in for the
    sensor: the source of that layout reads back every frame's markers (timed at arrival,
    as the bridges send no time; OSCeleton's normalisation costs a little precision)."""
    path = tmp_path / "take.npz"
    write_recording(path, take24)

    async def main() -> tuple[list[Frame], int, str, OscSource]:
        async with OscSource(take24.markers, port=0, layout=layout) as source:
            url = f"osc://127.0.0.1:{source.port}?layout={layout}"
            got = await replay_into(source, take24.n_frames, str(path), "--to", url)
        return (*got, source)

    frames, code, err, source = run(main)
    assert code == 0, err
    assert source.stats.accepted == take24.n_frames and source.stats.lost == 0
    got = np.stack([f.positions for f in frames])
    sent = take24.positions.astype(np.float32).astype(np.float64)
    assert np.array_equal(np.isnan(got), np.isnan(sent))
    np.testing.assert_allclose(got, sent, rtol=0, atol=0 if layout == "kinectv2osc" else 1e-6)
    assert {f.session for f in frames} == {"body1" if layout == "kinectv2osc" else "user1"}


def test_replay_tool_session_rate_and_loop(tmp_path: Path) -> None:
    rec = random_motion(5, n_frames=30, n_parts=2)  # 0.25 s at 120 Hz
    path = tmp_path / "short.npz"
    write_recording(path, rec)

    async def main() -> list[Frame]:
        async with OscSource(rec.markers, port=0) as source:
            url = f"osc://127.0.0.1:{source.port}"
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "tools/replay", str(path), "--to", url, "--rate", "5",
                "--loop", "--session", "dancer", cwd=REPO, stderr=asyncio.subprocess.DEVNULL,
            )  # fmt: skip
            frames = await collect(source, 75)
            proc.terminate()
            await proc.wait()
        return frames

    frames = run(main)
    assert {f.session for f in frames} == {"dancer"}
    times = np.array([f.time for f in frames])
    period = rec.duration + 1 / rec.fps
    np.testing.assert_allclose(times[30:60], rec.times + period, atol=1e-12)
    assert np.all(np.diff(times) > 0)
    # (its pacing is ReplaySource's: test_replay_paces_at_rate_times_real_time)


def test_replay_tool_over_mqtt_json_and_binary(
    tmp_path: Path,
    take24: Recording,
    mosquitto: MosquittoBroker,  # noqa: F811
) -> None:
    path = tmp_path / "take.npz"
    write_recording(path, take24)
    n = take24.n_frames

    async def main(payload: str, topic: str) -> list[Frame]:
        frames = []
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            await client.subscribe(topic, qos=1)
            url = f"mqtt://{mosquitto.host}:{mosquitto.port}/{topic}?payload={payload}&qos=1"
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "tools/replay", str(path), "--to", url, "--rate", "0",
                cwd=REPO, stderr=asyncio.subprocess.PIPE,
            )  # fmt: skip
            async for message in client.messages:
                assert isinstance(message.payload, bytes)
                if payload == "json":
                    frame, _ = decode_json_frame(message.payload, take24.markers)
                else:
                    frame, _ = decode_binary_frame(message.payload, take24.markers)
                frames.append(frame)
                if len(frames) == n:
                    break
            _, err = await proc.communicate()
            assert proc.returncode == 0, err.decode()
        return frames

    for payload in ("json", "binary"):
        frames = run(functools.partial(main, payload, f"mocap/test-{payload}/frame"))
        np.testing.assert_array_equal([f.time for f in frames], take24.times)
        got = np.stack([f.positions for f in frames])
        if payload == "json":  # exact, a marker with any NaN coordinate is null
            expected = np.where(np.isnan(take24.positions).any(axis=2)[..., None], np.nan,
                                take24.positions)  # fmt: skip
            np.testing.assert_array_equal(got, expected)
        else:
            np.testing.assert_array_equal(got, take24.positions.astype(np.float32))
        assert [f.frame for f in frames] == list(range(n))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--to", "udp://127.0.0.1:9000"], "unknown scheme 'udp'"),
        (["--to", "127.0.0.1:9000"], "unknown scheme"),
        (["--to", "osc://127.0.0.1"], "needs a port"),
        (["--to", "osc://:9000"], "no host"),
        (["--to", "osc://127.0.0.1:99999"], "port '99999' is not a number"),
        (["--to", "osc://127.0.0.1:x"], "port 'x' is not a number"),
        (["--to", "osc://127.0.0.1:0"], "port 0 means any free port"),
        (["--to", "osc://127.0.0.1:9000?layout=json"], "layout='json' is not one of"),
        (["--to", "osc://127.0.0.1:9000?payload=json"], "unknown option 'payload'"),
        (["--to", "osc://127.0.0.1:9000?layout=qtm&address=/a"], "fixed /qtm"),
        (["--to", "osc://127.0.0.1:9000?address=nope"], "literal OSC address"),
        (["--to", "osc://127.0.0.1:9000/path"], "no path"),
        (["--to", "mqtt://127.0.0.1/mocap/s/frame?payload=xml"], "payload='xml'"),
        (["--to", "mqtt://127.0.0.1/mocap/#"], "'mocap/#' is a filter of many topics"),
        (["--to", "mqtt://127.0.0.1/mocap/+/frame?queue=5"], "unknown option 'queue'"),
        (["--to", "nats://127.0.0.1/mocap.>"], "a filter of many topics"),
        (["--to", "mqtts://127.0.0.1/m/+/f?ca=/nope.pem"], "does not exist"),
        (["--to", "osc://127.0.0.1:9000", "--rate", "-1"], "--rate"),
        (["--to", "osc://127.0.0.1:9000", "--session", "a/b"], "--session"),
    ],
)
def test_replay_tool_bad_options_exit_2_naming_the_problem(
    tmp_path: Path, args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "take.npz"
    write_recording(path, random_motion(0, n_frames=5, n_parts=1))
    assert tool_module().main([str(path), *args]) == 2
    err = capsys.readouterr().err
    assert f"error: {message}" in err or message in err, err
    assert err.startswith("usage: python tools/replay")


def test_replay_tool_runs_as_a_directory_and_exits_2_on_bad_urls(tmp_path: Path) -> None:
    path = tmp_path / "take.npz"
    write_recording(path, random_motion(0, n_frames=5, n_parts=1))
    result = replay_tool(str(path), "--to", "osc://127.0.0.1:9000?layout=json")
    assert result.returncode == 2
    assert (
        "python tools/replay: error: --to URL 'osc://127.0.0.1:9000?layout=json'" in result.stderr
    )
    assert "layout='json' is not one of flat, markers, qtm" in result.stderr


def test_replay_tool_bad_recording_and_unreachable_broker(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    main = tool_module().main
    assert main([str(tmp_path / "nope.npz"), "--to", "osc://127.0.0.1:9000"]) == 2
    assert "nope.npz" in capsys.readouterr().err
    path = tmp_path / "take.npz"
    write_recording(path, random_motion(0, n_frames=5, n_parts=1, gaps=False))
    assert main([str(path), "--to", "mqtt://127.0.0.1:1/mocap/a/frame"]) == 1
    assert "cannot connect to the MQTT broker 127.0.0.1:1" in capsys.readouterr().err


async def replay_to_source(url: str, rec: Recording, path: Path) -> tuple[list[Frame], int, str]:
    """Replay ``path`` with ``--to url`` into streamrec's own source of the same URL."""
    from streamrec.live.urls import make_source

    source = make_source(url, rec.markers)
    async with source:
        if hasattr(source, "wait_connected"):
            await source.wait_connected(5.0)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "tools/replay", str(path), "--to", url, "--rate", "0",
            "--session", "p1", cwd=REPO, stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        frames = await collect(source, rec.n_frames)
        _, err = await proc.communicate()
    assert proc.returncode is not None
    return frames, proc.returncode, err.decode()


def test_replay_logs_in_to_a_broker_that_needs_a_password_as_run_does(
    tmp_path: Path,
    take24: Recording,
    secure_broker: SecureBroker,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The URL `run --source` reads from a broker with a password file is the URL replay
    sends to (it ended in 'Not authorized' before)."""
    b = secure_broker
    path = tmp_path / "take.npz"
    write_recording(path, take24)
    url = f"mqtt://{b.USER}@127.0.0.1:{b.login_port}/pw/+/frame?qos=1"
    monkeypatch.setenv("STREAMREC_MQTT_PASSWORD", b.PASSWORD)  # (the source's and replay's)
    frames, code, err = run(lambda: replay_to_source(url, take24, path), timeout=30)
    assert code == 0, err
    assert len(frames) == take24.n_frames and {f.session for f in frames} == {"p1"}
    np.testing.assert_array_equal([f.time for f in frames], take24.times)
    assert "to mqtt://127.0.0.1:" in err and "/pw/p1/frame" in err
    bad = replay_tool(str(path), "--to", url.replace(b.USER, "mallory"))
    assert bad.returncode == 1 and "cannot connect to the MQTT broker" in bad.stderr


def test_replay_sends_a_bvh_file_to_nats_as_run_reads_it(
    tmp_path: Path,
    nats_server: NatsServer,  # noqa: F811
) -> None:
    from test_bvh_trc import BVH

    from streamrec.formats import read_recording

    path = tmp_path / "t.bvh"
    path.write_text(BVH)
    rec = read_recording(path)
    url = f"nats://{nats_server.url}/mocap.*.frame?payload=binary"
    frames, code, err = run(lambda: replay_to_source(url, rec, path), timeout=30)
    assert code == 0, err
    assert len(frames) == rec.n_frames and {f.session for f in frames} == {"p1"}
    np.testing.assert_allclose(
        np.stack([f.positions for f in frames]), rec.positions, rtol=0, atol=1e-6
    )
    assert "mocap.p1.frame" in err and "real time (as fast as possible)" in err


def test_a_replay_that_falls_behind_says_so_once_and_reports_its_rate(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    from streamrec.live import playback

    clock = iter([0.0, 1.0, 4.0, 6.0, 10.0])
    monkeypatch.setattr(playback.time, "monotonic", lambda: next(clock))
    pace = playback.Pace(1.0)
    with caplog.at_level("WARNING", logger="streamrec.live.playback"):
        for t in (0.0, 1.0, 2.0, 3.0, 5.0):  # due at 0, 1, 2, 3, 5 s; sent at 0, 1, 4, 6, 10
            pace.update(t)
    warned = [r.getMessage() for r in caplog.records if "falling behind" in r.getMessage()]
    assert len(warned) == 1 and "2.0 s late at t=2.00 s" in warned[0]
    assert pace.achieved() == pytest.approx(0.5)
    assert pace.summary() == " at 0.50x real time (asked 1x)"
