"""The ``qtm://`` source on Qualisys' SDK (qtm-rt) against a fake QTM speaking the RT
protocol's binary TCP form (``tests/fake_qtm_rt.py``), on a real loopback socket."""

from __future__ import annotations

import asyncio
import os

import numpy as np
import pytest
from fake_qtm_rt import FakeQtmRt

from streamrec.errors import SourceError
from streamrec.events import Frame

pytest.importorskip("qtm_rt", reason="qtm-rt is not installed (pip install 'streamrec[qtm]')")

from streamrec.live.sources.qtm import QtmSource, label_index


def run(coro, timeout: float = 30.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def take(source: QtmSource, n: int) -> list[Frame]:
    return [await anext(source) for _ in range(n)]


def test_labels_map_to_model_markers_by_name() -> None:
    index, unknown = label_index(["b", "x", "a"], ["a", "b", "c"])
    assert index.tolist() == [1, -1, 0] and unknown == ("x",)


def test_frames_come_by_label_in_metres_and_a_qtm_take_end_is_queued() -> None:
    labels = ("RASI", "EXTRA", "LASI")  # QTM's order; the model's is LASI, RASI, C7
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1, 1, (20, 3, 3))
    pos[4, 2] = np.nan  # LASI not seen in frame 4

    async def main() -> tuple[FakeQtmRt, list[Frame], list[Frame], QtmSource]:
        qtm = FakeQtmRt(labels, pos, fps=100.0)
        port = await qtm.start()
        try:
            async with QtmSource(("LASI", "RASI", "C7"), "127.0.0.1", port, session="stage") as src:
                first = await take(src, 8)
                qtm.new_take()  # "RT From File Started", clock back to 0
                rest: list[Frame] = []
                while (
                    not any(f.end_of_take for f in rest)
                    or sum(not f.end_of_take and f.time < 0.05 for f in rest) < 3
                ):
                    rest.append(await anext(src))
            await asyncio.sleep(0.1)
        finally:
            await qtm.stop()
        return qtm, first, rest, src

    qtm, first, rest, src = run(main())
    assert [c.lower() for c in qtm.commands[:3]] == [
        "version 1.25", "getparameters 3d", "streamframes allframes 3d",
    ]  # fmt: skip
    assert qtm.commands[-1].lower() == "streamframes stop"
    for f in first:
        k = f.frame % len(pos)
        want = pos[k][[2, 0]]  # LASI, RASI from QTM's order
        np.testing.assert_allclose(f.positions[:2], want, atol=1e-6, equal_nan=True)
        assert np.isnan(f.positions[2]).all()  # C7: QTM has no such label
        assert f.session == "stage" and f.time == pytest.approx(f.frame / 100.0, abs=1e-6)
    assert np.isnan(first[4].positions[0]).all()
    end = next(i for i, f in enumerate(rest) if f.end_of_take)
    assert rest[end].end_of_take == "QTM event RT From File Started"
    after = rest[end + 1 :]
    assert after and after[0].time < 0.05  # the new take's clock, taken (no order drop)
    st = src.stats
    assert st.takes_ended == 1 and st.out_of_order == 0 and st.lost == 0
    assert st.unknown_marker >= 1  # EXTRA, counted


def test_no_qtm_is_a_clear_error_and_so_is_no_shared_label() -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]

    async def refused() -> None:
        async with QtmSource(("a",), "127.0.0.1", free, connect_timeout=2.0):
            pass

    with pytest.raises(SourceError, match="the connection was refused after"):
        run(refused())

    async def strangers() -> None:
        qtm = FakeQtmRt(("x", "y"), np.zeros((2, 2, 3)), fps=50.0)
        port = await qtm.start()
        try:
            async with QtmSource(("a", "b"), "127.0.0.1", port):
                pass
        finally:
            await qtm.stop()

    with pytest.raises(SourceError, match="none of QTM's 3D labels"):
        run(strangers())


def test_a_lost_connection_ends_the_stream_with_an_error_where_asked() -> None:
    async def main() -> None:
        qtm = FakeQtmRt(("a",), np.zeros((5, 1, 3)), fps=100.0)
        port = await qtm.start()
        async with QtmSource(("a",), "127.0.0.1", port, reconnect=False) as src:
            await take(src, 3)
            await qtm.stop()  # QTM quits
            with pytest.raises(SourceError, match="connection was lost"):
                while True:
                    await anext(src)

    run(main())


def test_a_lost_connection_ends_the_take_and_the_source_connects_again() -> None:
    """QTM quits mid-take and starts again on its port: the take ends (its motions are
    decided), the source says so, retries, and frames come again on the new clock."""
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1, 1, (50, 1, 3))

    async def main() -> tuple[list[Frame], QtmSource, FakeQtmRt]:
        qtm = FakeQtmRt(("a",), pos, fps=100.0)
        port = await qtm.start()
        src = QtmSource(("a",), "127.0.0.1", port)
        src.RECONNECT_S = 0.05
        async with src:
            got = await take(src, 5)
            await qtm.stop()  # QTM quits
            await asyncio.sleep(0.3)  # (a try or more finds nobody)
            again = FakeQtmRt(("a",), pos, fps=100.0)
            await again.start(port)  # and comes back
            try:
                while sum(not f.end_of_take for f in got) < 10:
                    got.append(await anext(src))
            finally:
                await again.stop()
        return got, src, again

    got, src, again = run(main())
    ends = [i for i, f in enumerate(got) if f.end_of_take]
    assert len(ends) == 1 and "connection was lost" in got[ends[0]].end_of_take
    after = [f for f in got[ends[0] + 1 :] if not f.end_of_take]
    assert len(after) >= 5 and after[0].time < 0.05  # the new QTM's clock, from 0
    assert src.stats.reconnects == 1 and src.stats.connect_failures >= 1
    assert [c.lower() for c in again.commands[:3]] == [
        "version 1.25", "getparameters 3d", "streamframes allframes 3d",
    ]  # fmt: skip


@pytest.mark.skipif(os.name != "posix", reason="loopback TCP")
def test_the_url_makes_a_qtm_source() -> None:
    from streamrec.live.urls import make_source, parse_source

    spec = parse_source("qtm://127.0.0.1:4000?session=p1&connect_timeout=3")
    src = make_source(spec, ("a", "b"))
    assert isinstance(src, QtmSource)
    assert (src.host, src.port, src.session, src.connect_timeout) == ("127.0.0.1", 4000, "p1", 3.0)
    assert make_source(parse_source("qtm://qtmhost"), ("a",)).port == 22223


def test_a_pipeline_on_a_qtm_source_gives_what_recognize_gives(tmp_path_factory) -> None:
    """A take streamed by the fake QTM into ``run_pipeline``: the events equal those of
    the recognizer on the same frames (as QTM carries them: mm float32, µs clock)."""
    from test_pipeline import ListSink, batch, key, make_data

    from streamrec.live.pipeline import run_pipeline

    data = make_data(tmp_path_factory)
    rec = data.take.frames(0, 600)
    qtm = FakeQtmRt(data.model.markers, rec.positions, fps=rec.fps, send_rate=2000.0, loop=False)
    sink = ListSink()

    async def main() -> None:
        port = await qtm.start()
        try:
            stop = asyncio.Event()
            async with QtmSource(data.model.markers, "127.0.0.1", port) as src:
                task = asyncio.create_task(run_pipeline(data.model, src, [sink], stop=stop))
                while src.stats.received < rec.n_frames:
                    await asyncio.sleep(0.05)
                stop.set()
                stats = await task
            assert stats.frames == rec.n_frames and stats.source.lost == 0
        finally:
            await qtm.stop()

    run(main(), timeout=60)
    mm = (rec.positions * 1000.0).astype(np.float32).astype(np.float64) * 0.001
    times = np.array([round(k * 1e6 / rec.fps) * 1e-6 for k in range(rec.n_frames)])
    want = batch(data.model, mm, times)
    assert any(type(e).__name__ == "Detection" for e in want)
    assert [key(e) for e in sink.events()] == [key(e) for e in want]
