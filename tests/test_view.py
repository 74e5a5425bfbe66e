"""The live view (``--view``): its hub, its server over real sockets, and the page in a
real browser (headless Chromium) during a real ``streamrec run``."""

from __future__ import annotations

import asyncio
import io
import json
import logging
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser import open_page
from test_pipeline import Data, batch, make_data

from streamrec.errors import ConfigError
from streamrec.events import Candidate, Detection, Frame, Symbol
from streamrec.live.view import ViewHub, ViewServer, parse_view_address

pytest.importorskip("aiohttp", reason="aiohttp is not installed (pip install 'streamrec[view]')")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def motion(label: str, start: float, end: float) -> Detection:
    return Detection(label, "body", start, end, 0.05, end + 0.2)


def messages(page: Any) -> list[dict[str, Any]]:
    out = []
    while not page.queue.empty():
        out.append(json.loads(page.queue.get_nowait()))
    return out


def test_a_page_opened_mid_take_gets_the_last_30_s_at_once() -> None:
    async def go() -> list[dict[str, Any]]:
        hub = ViewHub(["a", "b"], "z")
        for k in range(40):  # 40 s of motions, one a second
            await hub.send(motion("wave", k, k + 0.8), "p1")
        await hub.send(Symbol("l_wrist", 3, 0, 0, 39.0, 39.5, 0.1, False, 40), "p1")
        hub.write_frames("p1", [Frame("p1", 39.9, np.ones((2, 3)))])
        return messages(hub.connect())

    got = asyncio.run(go())
    kinds = [m["type"] for m in got]
    assert kinds[0] == "hello" and kinds.count("pose") == 1 and kinds.count("segment") == 1
    starts = [m["start"] for m in got if m["type"] == "motion"]
    assert starts == [float(k) for k in range(9, 40)]  # ends within 30 s of the newest


def test_a_slow_page_loses_messages_counted_and_the_pipeline_never_waits() -> None:
    async def go() -> tuple[int, int, int]:
        hub = ViewHub(["a"], "z", page_queue=10)
        stalled = hub.connect()  # never read
        t0 = time.perf_counter()
        for k in range(500):
            await hub.send(motion("wave", k, k + 0.5), "p1")
        dt = time.perf_counter() - t0
        assert dt < 5.0  # (no wait on the page: a generous bound, not a speed test)
        return stalled.dropped, hub.dropped, stalled.queue.qsize(), stalled.queue.maxsize

    dropped, total, held, room = asyncio.run(go())
    assert held == room and held + dropped == 1 + 500  # (the hello, then 500 motions)
    assert dropped > 300 and total == dropped


def test_poses_go_out_at_most_30_times_a_second_to_the_pages_showing_them() -> None:
    async def go() -> int:
        hub = ViewHub(["a"], "z", max_fps=30.0)
        page = hub.connect()
        other = hub.connect()  # shows another session: none of these poses
        hub.watch(page, "p1")
        hub.watch(other, "p2")
        messages(page)
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < 0.5:  # frames as fast as they come
            hub.write_frames("p1", [Frame("p1", k / 1000, np.zeros((1, 3)))])
            k += 1
        assert k > 100
        assert not [m for m in messages(other) if m["type"] == "pose"]
        return sum(m["type"] == "pose" for m in messages(page))

    n = asyncio.run(go())
    assert 5 <= n <= 17  # 0.5 s at 30 a second, give or take a tick


def test_view_addresses_and_a_warning_beyond_loopback(caplog: pytest.LogCaptureFixture) -> None:
    assert parse_view_address("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_view_address("8080") == ("127.0.0.1", 8080)
    assert parse_view_address("[::1]:0") == ("::1", 0)
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_view_address("localhost:http")

    async def go() -> None:
        server = ViewServer(ViewHub(["a"], "z"), "0.0.0.0", 0)
        await server.start()
        await server.close()

    with caplog.at_level(logging.WARNING):
        asyncio.run(go())
    assert "reachable beyond this machine" in caplog.text


async def received(ws: Any, n: int) -> list[dict[str, Any]]:
    """The next ``n`` messages of the view's socket (each frame: a JSON array of them)."""
    out: list[dict[str, Any]] = []
    while len(out) < n:
        frame = json.loads((await ws.receive(timeout=5)).data)
        assert isinstance(frame, list) and frame, frame
        out.extend(frame)
    assert len(out) == n, out
    return out


def test_the_socket_is_read_only_and_a_reconnect_catches_up() -> None:
    import aiohttp

    async def go() -> tuple[list[str], list[str]]:
        hub = ViewHub(["a"], "z")
        server = ViewServer(hub, "127.0.0.1", 0)
        await server.start()
        try:
            await hub.send(motion("wave", 1.0, 2.0), "p1")
            async with aiohttp.ClientSession() as http:
                async with http.ws_connect(f"ws://127.0.0.1:{server.port}/ws") as ws:
                    await ws.send_str('{"type": "motion", "label": "forged", "start": 0}')
                    await ws.send_str("garbage")
                    first = [m["type"] for m in await received(ws, 2)]
                await hub.send(Candidate("kick", 3.0, 0.1, 0.5, 3.4), "p1")
                async with http.ws_connect(f"ws://127.0.0.1:{server.port}/ws") as ws:
                    again = await received(ws, 3)
                    await ws.send_str('{"watch": "p1"}')  # the one thing a page may say
                    for _ in range(50):
                        if hub.pages and next(iter(hub.pages)).watch == "p1":
                            break
                        await asyncio.sleep(0.02)
                    hub.write_frames("p1", [Frame("p1", 5.0, np.ones((1, 3)))])
                    (pose,) = await received(ws, 1)
            assert pose["type"] == "pose" and pose["p"] == [[1.0, 1.0, 1.0]]
            return first, [m.get("label", m["type"]) for m in again]
        finally:
            await server.close()

    first, again = asyncio.run(go())
    assert first == ["hello", "motion"]
    assert again == ["hello", "wave", "kick"]  # nothing forged: the page cannot write


@pytest.mark.slow
def test_run_with_view_shows_recognize_events_in_a_real_browser(data: Data, tmp_path: Path) -> None:
    """``streamrec run`` on a replayed file with ``--view``: headless Chromium opens the
    page, and every motion ``recognize`` gives for the file is listed there; a screenshot
    of it is not blank."""
    from PIL import Image

    take = data.take.frames(0, min(data.take.n_frames, round(28 * data.take.fps)))
    path = tmp_path / "take.npz"
    from streamrec.formats import write_recording

    write_recording(path, take)
    from test_pipeline import EXERCISES

    from streamrec.formats import write_labels
    from streamrec.synth import synthesize_session

    _, labels = synthesize_session(3, exercises=EXERCISES, reps=(2, 2))  # (the take's)
    truth = [lab for lab in labels if lab.end <= float(take.times[-1])]
    write_labels(tmp_path / "take.labels.csv", truth)  # (the sidecar: truth on the timeline)
    expected = [e for e in batch(data.model, take.positions, take.times)
                if isinstance(e, Detection)]  # fmt: skip
    assert expected, "the take holds no motion: the test would show nothing"
    port = free_tcp_port()
    log = tmp_path / "run.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec", "run", str(data.model_path), "--source",
             f"file:{path}?rate=0", "--view", f"127.0.0.1:{port}", "--view-linger", "120",
             "--workers", "1"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=out,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while b"the view stays" not in log.read_bytes():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)

        async def look() -> tuple[str, bytes]:
            async with open_page(f"http://127.0.0.1:{port}/", tmp_path / "profile") as page:
                want = [f"{e.label} {e.start:.2f}-{e.end:.2f} s" for e in expected]
                text = ""
                for _ in range(100):
                    text = await page.evaluate("document.body.innerText") or ""
                    if all(w in text for w in want):
                        break
                    await asyncio.sleep(0.2)
                shown = await page.evaluate("view.sessions.get('default').truth.length")
                assert shown == len(truth), (shown, len(truth))
                return text, await page.screenshot()

        text, png = asyncio.run(asyncio.wait_for(look(), 120))
    finally:
        proc.terminate()
        proc.wait(20)
    for e in expected:
        assert f"{e.label} {e.start:.2f}-{e.end:.2f} s" in text, text
    # (the page opened after the file's end: not "live" at the last rate)
    assert "stream ended" in text and "0 frames/s" in text, text
    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    assert img.shape[0] > 200 and img.std() > 10, "the screenshot is blank"
    (tmp_path / "view.png").write_bytes(png)


def free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Status:
    """What the pipeline's status callback gives the hub, with ``frames`` frames."""

    def __init__(self, frames: int, fps: float) -> None:
        self.frames, self.fps, self.sessions, self.motions = frames, fps, 1, 0
        self.losses: dict[str, int] = {}
        self.latency_p50 = self.latency_p99 = None


def test_a_page_opened_after_the_end_is_told_it_ended() -> None:
    async def go() -> list[dict[str, Any]]:
        hub = ViewHub(["a"], "z")
        hub.observe(Status(891, 891.0))
        await hub.aclose()
        page = hub.connect()
        return [json.loads(page.queue.get_nowait()) for _ in range(page.queue.qsize())]

    msgs = asyncio.run(go())
    health = next(m for m in msgs if m["type"] == "health")
    assert health["ended"] is True and health["fps"] == 0.0 and health["frames"] == 891
    assert msgs[-1] == {"type": "end"}


@pytest.mark.slow
def test_the_page_shows_a_stalled_stream_as_stale_then_ended(tmp_path: Path) -> None:
    """In headless Chromium: frames that stop coming read "stale" after 2 s (the health
    still comes, its frame count unchanged), the end reads "stream ended"."""

    async def go() -> tuple[str, str, str]:
        hub = ViewHub(["a"], "z")
        server = ViewServer(hub, "127.0.0.1", 0)
        await server.start()
        try:
            hub.observe(Status(100, 120.0))
            async with open_page(f"http://127.0.0.1:{server.port}/", tmp_path / "p") as page:

                async def link() -> str:
                    return str(await page.evaluate("document.getElementById('link').textContent"))

                first = ""
                for _ in range(50):
                    first = await link()
                    if first == "live":
                        break
                    await asyncio.sleep(0.1)
                for _ in range(40):  # 4 s of ticks, no new frame
                    hub.observe(Status(100, 0.0))
                    await asyncio.sleep(0.1)
                stale = await link()
                await hub.aclose()
                ended = ""
                for _ in range(50):
                    ended = await link()
                    if ended.startswith("stream ended"):
                        break
                    await asyncio.sleep(0.1)
                return first, stale, ended
        finally:
            await server.close()

    first, stale, ended = asyncio.run(asyncio.wait_for(go(), 90))
    assert first == "live"
    assert stale.startswith("stale: no frames for"), stale
    assert ended.startswith("stream ended"), ended


@pytest.mark.slow
@pytest.mark.parametrize("size", [(800, 600), (1920, 1080)])
def test_the_page_fits_the_screen_and_reads_from_across_the_room(
    tmp_path: Path, size: tuple[int, int]
) -> None:
    """At 800x600 and at 1920x1080 (screenshots checked): nothing wider than the window,
    the newest motion large, the points a performer's poses miss listed with their
    share, and candidate labels that would overlap left out."""
    from PIL import Image

    async def go() -> tuple[dict[str, Any], bytes]:
        hub = ViewHub(["head", "l_hand", "r_hand"], "z")
        server = ViewServer(hub, "127.0.0.1", 0)
        await server.start()
        try:
            hub.observe(Status(300, 120.0))
            for k in range(60):  # l_hand lost in every second pose, r_hand in none
                pos = np.array([[0.0, 0.0, 1.7], [0.3, 0.0, 1.0], [-0.3, 0.0, 1.0]])
                if k % 2:
                    pos[1] = np.nan
                hub.write_frames("p1", [Frame("p1", 1.0 + k / 30, pos)])
            for i in range(6):  # candidates 0.1 s apart: their labels would overlap
                await hub.send(
                    Candidate(f"reach_{i}", 2.0 + 0.1 * i, 0.1, 0.5, 2.6 + 0.1 * i), "p1"
                )
            await hub.send(motion("overhead_clap", 3.0, 4.0), "p1")
            await hub.send(motion("jumping_jack", 4.5, 5.5), "p1")
            async with open_page(f"http://127.0.0.1:{server.port}/", tmp_path / "p", size) as page:
                await page.evaluate(
                    "document.querySelector('#sessions button') && "
                    "document.querySelector('#sessions button').click()"
                )
                got: dict[str, Any] = {}
                for _ in range(100):
                    text = await page.evaluate(
                        "document.getElementById('dropouts') && JSON.stringify({"
                        "wide: document.documentElement.scrollWidth, width: innerWidth,"
                        " last: document.getElementById('last-label').textContent,"
                        " lastSize: parseFloat(getComputedStyle("
                        "document.getElementById('last')).fontSize),"
                        " drops: document.getElementById('dropouts').innerText,"
                        " timeline: document.getElementById('timeline').width})"
                    )
                    got = json.loads(text) if isinstance(text, str) else {}
                    if got.get("last") == "jumping_jack" and "l_hand" in got.get("drops", ""):
                        break
                    await asyncio.sleep(0.1)
                return got, await page.screenshot()
        finally:
            await server.close()

    got, png = asyncio.run(asyncio.wait_for(go(), 90))
    assert got["wide"] <= got["width"], got  # no sideways scrolling
    assert got["last"] == "jumping_jack" and got["lastSize"] >= 28, got
    assert "l_hand" in got["drops"] and "r_hand" not in got["drops"], got
    assert got["timeline"] <= got["width"], got
    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    assert img.shape[1] >= size[0] * 0.9 and img.std() > 10, "the screenshot is blank"
    (tmp_path / f"view-{size[0]}x{size[1]}.png").write_bytes(png)


def test_a_labelled_files_truth_reaches_every_page() -> None:
    from streamrec.recording import Label

    async def go() -> list[dict[str, Any]]:
        hub = ViewHub(["a"], "z")
        hub.truth("p1", [Label("wave", 1.0, 2.0), Label("jump", 3.0, 4.5)], period=10.0)
        page = hub.connect()
        return [json.loads(page.queue.get_nowait()) for _ in range(page.queue.qsize())]

    (truth,) = [m for m in asyncio.run(go()) if m["type"] == "truth"]
    assert truth == {"type": "truth", "session": "p1", "period": 10.0,
                     "labels": [["wave", 1.0, 2.0], ["jump", 3.0, 4.5]]}  # fmt: skip
