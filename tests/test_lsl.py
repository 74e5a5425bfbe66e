"""Lab Streaming Layer: a real LSL outlet (pylsl, liblsl) on this machine streams a take;
an lsl:// source and the pipeline give what the offline recognizer gives."""

from __future__ import annotations

import asyncio
import json
import threading
import time
import uuid

import numpy as np
import pytest
from test_pipeline import Data, ListSink, make_data, run

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Detection
from streamrec.live.pipeline import PipelineStats, run_pipeline
from streamrec.live.sources.lsl import channel_markers
from streamrec.live.urls import make_sink, make_source, parse_source
from streamrec.recognizer import Recognizer

pylsl = pytest.importorskip("pylsl", reason="pylsl is not installed (pip install pylsl)")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    return make_data(tmp_path_factory)


def outlet(name: str, markers: tuple[str, ...], unit: str = "millimeters") -> object:
    info = pylsl.StreamInfo(name, "MoCap", 3 * len(markers), 120, "float32", uuid.uuid4().hex)
    channels = info.desc().append_child("channels")
    for m in markers:
        for axis in "XYZ":
            ch = channels.append_child("channel")
            ch.append_child_value("label", f"{m}_{axis}")
            ch.append_child_value("unit", unit)
    return pylsl.StreamOutlet(info)


def test_an_lsl_stream_is_recognized_as_offline(data: Data) -> None:
    rec = data.take.frames(0, 2400)
    name = f"streamrec-{uuid.uuid4().hex[:6]}"
    # the sender's markers in another order, plus one the model lacks, in millimetres
    sent = (*reversed(data.model.markers), "extra")
    out = outlet(name, sent)
    if not pylsl.resolve_byprop("name", name, 1, 5.0):
        pytest.skip("LSL stream discovery (UDP multicast on this host) finds nothing here")
    order = [data.model.markers.index(m) for m in reversed(data.model.markers)]
    mm = np.concatenate([rec.positions[:, order], np.zeros((rec.n_frames, 1, 3))], 1) * 1000
    sink = ListSink()
    stamps: list[float] = []

    def push() -> None:
        time.sleep(1.0)  # the inlet is open by then
        t0 = pylsl.local_clock()
        for i in range(rec.n_frames):
            stamp = t0 + float(rec.times[i])
            out.push_sample(mm[i].ravel().astype(np.float32).tolist(), stamp)  # type: ignore[attr-defined]
            stamps.append(stamp)
            if i % 120 == 119:
                time.sleep(0.02)

    async def main() -> PipelineStats:
        stop = asyncio.Event()
        source = make_source(f"lsl://{name}?session=p1", data.model.markers)
        async with source:
            task = asyncio.create_task(run_pipeline(data.model, source, [sink], stop=stop))
            sender = threading.Thread(target=push)
            sender.start()
            await asyncio.to_thread(sender.join)
            deadline = time.monotonic() + 10
            while source.stats.received < rec.n_frames and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            stop.set()
            return await task

    stats = run(main, timeout=60)
    assert stats.source.received == rec.n_frames and stats.source.lost == 0
    assert stats.source.unknown_marker == 1 and "p1" in stats.sessions
    r = Recognizer(data.model)
    got_pos = rec.positions.astype(np.float32).astype(np.float64)  # what float32 carried
    times = np.array(stamps)
    offline = [e for e in r.update_block(got_pos, times) + r.flush() if isinstance(e, Detection)]
    live = [e for e in sink.events("p1") if isinstance(e, Detection)]
    assert [e.label for e in live] == [e.label for e in offline] and len(live) >= 2
    for a, b in zip(live, offline, strict=True):
        assert abs(a.start - b.start) < 0.02 and abs(a.end - b.end) < 0.02


def test_channel_labels_make_markers() -> None:
    index, unknown = channel_markers(
        ["b_X", "b_Y", "b_Z", "a.x", "a.y", "a.z", "c X", "c Y", "c Z", "Trigger"], ("a", "b")
    )
    assert index.tolist() == [[3, 4, 5], [0, 1, 2]]
    assert unknown == ("c", "Trigger")


def test_lsl_urls_and_a_stream_that_is_not_there() -> None:
    assert parse_source("lsl://Mocap Stage 1?units=mm").path == "Mocap Stage 1"
    assert parse_source("lsl://?type=MoCap").options["type"] == "MoCap"
    with pytest.raises(ConfigError, match="name the stream"):
        parse_source("lsl://")

    async def main() -> None:
        async with make_source("lsl://no-such-stream?timeout=0.5", ("a",)):
            pass

    with pytest.raises(SourceError, match="no LSL stream with name 'no-such-stream'"):
        asyncio.run(main())


def test_the_inlet_hands_on_each_sample_as_it_comes() -> None:
    """The reading thread blocks for one sample, then takes only what is buffered
    already (``pull_chunk(timeout=T)`` waits the whole T before it returns: 200 ms late)."""
    from streamrec.live.sources.lsl import PULL_WAIT_S, LslSource

    calls: list[tuple[str, float]] = []
    source = LslSource("s", ("a",))

    class FakeInlet:
        def __init__(self) -> None:
            self.samples = [([1.0, 2.0, 3.0], 10.0), None, ([4.0, 5.0, 6.0], 10.1)]

        def time_correction(self, timeout: float) -> float:
            return 0.5

        def pull_sample(self, timeout: float) -> tuple[object, object]:
            calls.append(("sample", timeout))
            if not self.samples:
                source._stop.set()
                return None, None
            got = self.samples.pop(0)
            return (None, None) if got is None else got

        def pull_chunk(self, timeout: float) -> tuple[list[list[float]], list[float]]:
            calls.append(("chunk", timeout))
            return ([[7.0, 8.0, 9.0]], [10.05]) if len(self.samples) == 2 else ([], [])

    delivered: list[tuple[np.ndarray, np.ndarray]] = []

    class Loop:
        def call_soon_threadsafe(self, fn: object, *args: object) -> None:
            if fn == source._deliver:
                delivered.append((args[0], args[1]))  # type: ignore[arg-type]

    source._pull(FakeInlet(), Loop())  # type: ignore[arg-type]
    assert all(t == 0.0 for kind, t in calls if kind == "chunk")
    assert all(t == PULL_WAIT_S for kind, t in calls if kind == "sample")
    assert [d.tolist() for d, _ in delivered] == [[[1, 2, 3], [7, 8, 9]], [[4, 5, 6]]]
    np.testing.assert_allclose(delivered[0][1], [10.5, 10.55])


def test_events_go_out_as_an_lsl_marker_stream() -> None:
    """``lsl:NAME``: a marker stream (one string channel, irregular rate) a recorder finds
    by name; each event one sample, its JSON with the session; it keeps the sink
    contract."""
    from streamrec.events import Detection
    from streamrec.testing import acheck_sink

    name = f"streamrec-events-{uuid.uuid4().hex[:6]}"

    async def main() -> tuple[list[dict[str, object]], object]:
        sink = make_sink(f"lsl:{name}?events=motion")
        async with sink:
            found = await asyncio.to_thread(pylsl.resolve_byprop, "name", name, 1, 5.0)
            if not found:
                pytest.skip("LSL stream discovery (UDP multicast on this host) finds nothing")
            info = found[0]
            inlet = pylsl.StreamInlet(info)
            await asyncio.to_thread(inlet.open_stream, 5.0)
            await asyncio.sleep(0.3)
            await sink.send(Detection("jump", "body", 1.5, 2.5, 0.08, 2.9), "p1")
            await sink.send(Detection("squat", "body", 3.0, 4.0, 0.05, 4.3), "p2")
            got: list[dict[str, object]] = []
            for _ in range(50):
                chunk, _stamps = await asyncio.to_thread(inlet.pull_chunk, 0.1)
                got += [json.loads(s[0]) for s in chunk]
                if len(got) == 2:
                    break
            meta = (info.type(), info.channel_count(), info.channel_format(), info.nominal_srate())
        second = f"{name}-contract"

        def make() -> object:
            return make_sink(f"lsl:{second}")

        await acheck_sink(make)  # (no receiver count: an outlet has no subscribers to ask)
        return got, meta

    got, meta = run(main, timeout=60)
    assert [(g["label"], g["session"]) for g in got] == [("jump", "p1"), ("squat", "p2")]
    assert got[0]["type"] == "motion" and got[0]["start"] == 1.5
    assert meta == ("Markers", 1, pylsl.cf_string, 0.0)


def test_an_lsl_sink_url_names_its_stream() -> None:
    with pytest.raises(ConfigError, match="name the marker stream"):
        make_sink("lsl:")
    with pytest.raises(ConfigError, match="unknown option 'rate'"):
        make_sink("lsl:x?rate=3")
