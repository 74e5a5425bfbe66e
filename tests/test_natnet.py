"""The ``natnet://`` source (OptiTrack Motive) against a fake Motive speaking NatNet over
real loopback UDP sockets (``tests/fake_natnet.py``); packets decoded by the ``natnet``
library for protocols 2.9, 3.1 and 4.1."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from fake_natnet import FakeMotive

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame

pytest.importorskip("natnet", reason="natnet is not installed (pip install 'streamrec[natnet]')")

from streamrec.live.sources.natnet import NatNetSource, session_of, set_index
from streamrec.marker_names import MarkerIndex


def run(coro, timeout: float = 30.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def source(markers, motive_port: int, data_port: int, **kw) -> NatNetSource:
    kw.setdefault("connect_timeout", 5.0)
    return NatNetSource(markers, "127.0.0.1", motive_port, data_port=data_port, multicast=None,
                        local="127.0.0.1", **kw)  # fmt: skip


async def frames(src: NatNetSource, n: int) -> list[Frame]:
    return [await anext(src) for _ in range(n)]


def test_a_sets_markers_match_by_name_with_or_without_its_prefix() -> None:
    index, unknown = set_index("Anna", ["Anna_Chest", "HeadTop", "Anna:LHand", "Anna_Tail"],
                               MarkerIndex(("HeadTop", "Chest", "LHand")))  # fmt: skip
    assert index.tolist() == [1, 0, 2, -1] and unknown == ("Anna_Tail",)
    assert session_of("Skeleton 001") == "Skeleton_001" and session_of("Anna") == "Anna"


@pytest.mark.parametrize("version", [(2, 9), (3, 1), (4, 1)])
def test_each_marker_set_is_a_session_in_metres_and_unseen_markers_are_nan(version) -> None:
    rng = np.random.default_rng(0)
    anna = rng.uniform(-1, 1, (10, 3, 3))
    anna[3, 1] = 0.0  # Motive: not seen
    bob = rng.uniform(-1, 1, (10, 2, 3))
    sets = {
        "Anna": (("Anna_HeadTop", "Anna_Chest", "Anna_Tail"), anna),
        "Bob": (("Chest", "HeadTop"), bob),
        "all": (("x",), anna[:, :1]),  # Motive's set of every labelled marker: skipped
        "Wand": (("w1",), anna[:, :1]),  # shares nothing with the model: ignored
    }

    async def main() -> tuple[list[Frame], NatNetSource, FakeMotive]:
        data_port = free_udp_port()
        motive = FakeMotive(sets, 100.0, ("127.0.0.1", data_port), version=version)
        port = await motive.start()
        try:
            async with source(("Chest", "HeadTop", "LHand"), port, data_port) as src:
                got = await frames(src, 12)
        finally:
            await motive.stop()
        return got, src, motive

    got, src, motive = run(main())
    assert {f.session for f in got} == {"Anna", "Bob"}
    for f in got:
        k = round(f.time * 100)
        assert f.frame == k
        if f.session == "Anna":
            want = np.array([anna[k, 1], anna[k, 0], [np.nan] * 3])
            if k == 3:
                want[0] = np.nan
        else:
            want = np.array([bob[k, 0], bob[k, 1], [np.nan] * 3])
        np.testing.assert_allclose(f.positions, want.astype(np.float32), rtol=1e-6)
    assert motive.requests[:2] == [0, 4]  # hello, then the model definitions
    assert src.stats.unknown_marker == 1  # Anna_Tail, counted once per definitions
    assert src.stats.malformed == 0


def test_one_named_set_units_and_a_broken_packet_is_counted_and_skipped() -> None:
    pos = np.random.default_rng(1).uniform(100, 900, (10, 2, 3))  # millimetres

    async def main() -> tuple[list[Frame], NatNetSource]:
        data_port = free_udp_port()
        sets = {"Anna": (("Chest", "HeadTop"), pos), "Bob": (("Chest", "HeadTop"), pos)}
        motive = FakeMotive(sets, 100.0, ("127.0.0.1", data_port))
        port = await motive.start()
        try:
            async with source(("Chest", "HeadTop"), port, data_port, session="Bob",
                              units="mm") as src:  # fmt: skip
                got = await frames(src, 3)
                good = motive.frame(50)
                motive.send_raw(good[:-9])  # cut short: its header says more
                motive.send_raw(good[:4] + b"\xff" * (len(good) - 4))  # garbage body
                motive.send_raw(b"\x07")
                got += await frames(src, 3)
        finally:
            await motive.stop()
        return got, src

    got, src = run(main())
    assert {f.session for f in got} == {"Bob"}
    k = round(got[0].time * 100)
    np.testing.assert_allclose(got[0].positions, pos[k].astype(np.float32) * 0.001, rtol=1e-6)
    assert src.stats.malformed == 3


def test_changed_models_are_asked_for_again_and_a_new_set_becomes_a_session() -> None:
    pos = np.random.default_rng(2).uniform(-1, 1, (10, 2, 3))

    async def main() -> list[Frame]:
        data_port = free_udp_port()
        motive = FakeMotive({"Anna": (("Chest", "HeadTop"), pos)}, 100.0,
                            ("127.0.0.1", data_port))  # fmt: skip
        port = await motive.start()
        try:
            async with source(("Chest", "HeadTop"), port, data_port) as src:
                got = await frames(src, 3)
                motive.sets["Cleo"] = (("Chest", "HeadTop"), pos)  # an asset added in Motive
                motive.models_changed = True
                while not any(f.session == "Cleo" for f in got):
                    got.append(await anext(src))
            assert motive.requests.count(4) >= 2
        finally:
            await motive.stop()
        return got

    assert any(f.session == "Cleo" for f in run(main()))


def test_no_motive_is_a_clear_error_within_the_timeout() -> None:
    async def main() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
            silent.bind(("127.0.0.1", 0))  # a port where nobody answers
            src = source(("a",), silent.getsockname()[1], free_udp_port(), connect_timeout=0.5)
            with pytest.raises(SourceError, match=r"no NatNet server sent the server info within"
                               r" 0.5 s .*Motive running with streaming on"):  # fmt: skip
                await src.start()
            src = source(("a",), free_udp_port(), free_udp_port(), connect_timeout=20)
            with pytest.raises(SourceError, match="command port refused the request"):
                await asyncio.wait_for(src.start(), 10)  # (refused: not the 20 s timeout)

    run(main())


def test_the_url_makes_a_natnet_source_and_bad_options_are_named() -> None:
    from streamrec.live.urls import make_source, parse_source

    src = make_source(parse_source("natnet://10.0.0.5?multicast=off&data_port=1600&units=mm"
                                   "&session=Anna"), ("a",))  # fmt: skip
    assert isinstance(src, NatNetSource)
    assert (src.host, src.port, src.data_port, src.multicast) == ("10.0.0.5", 1510, 1600, None)
    assert (src.session, src.scale) == ("Anna", 0.001)
    src = make_source(parse_source("natnet://motive:1600"), ("a",))
    assert (src.port, src.multicast, src.data_port) == (1600, "239.255.42.99", 1511)
    with pytest.raises(ConfigError, match=r"multicast.*IPv4 group or off"):
        parse_source("natnet://motive?multicast=yes")
    with pytest.raises(ConfigError, match="data_port"):
        parse_source("natnet://motive?data_port=70000")


def test_a_pipeline_on_a_natnet_source_gives_what_recognize_gives(tmp_path_factory) -> None:
    """A take streamed by the fake Motive into ``run_pipeline``: the events equal those of
    the recognizer on the same frames (as NatNet carries them: float32 metres)."""
    from test_pipeline import ListSink, batch, key, make_data

    from streamrec.live.pipeline import run_pipeline

    data = make_data(tmp_path_factory)
    rec = data.take.frames(0, 600)
    sink = ListSink()

    async def main() -> None:
        data_port = free_udp_port()
        motive = FakeMotive({"performer": (data.model.markers, rec.positions)}, rec.fps,
                            ("127.0.0.1", data_port), send_rate=400.0, loop=False)  # fmt: skip
        port = await motive.start()
        try:
            stop = asyncio.Event()
            async with source(data.model.markers, port, data_port) as src:
                task = asyncio.create_task(run_pipeline(data.model, src, [sink], stop=stop))
                while motive.sent < rec.n_frames:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.2)
                stop.set()
                stats = await task
        finally:
            await motive.stop()
        assert stats.source.lost == 0
        return stats.frames

    got = run(main(), timeout=60)
    first = rec.n_frames - got  # frames before the definitions came are counted, not kept
    assert got >= rec.n_frames - 5
    pos = rec.positions[first:].astype(np.float32).astype(np.float64)
    want = batch(data.model, pos, np.arange(first, rec.n_frames) / rec.fps)
    assert any(type(e).__name__ == "Detection" for e in want)
    assert [key(e) for e in sink.events()] == [key(e) for e in want]
