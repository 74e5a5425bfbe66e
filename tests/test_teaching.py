"""Teach it live (``run --teach``): examples recorded from the stream, trained in a
process of their own, the new model swapped in without losing a frame; driven over a
real OSC control port, and from the live page in headless Chromium."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mqtt_broker import MosquittoBroker, mosquitto  # noqa: F401
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder
from test_pipeline import EXERCISES, ListSink, make_data

from streamrec.errors import ConfigError
from streamrec.events import Detection, Frame
from streamrec.formats import read_labels, read_recording, sidecar_path
from streamrec.live.teaching import POST_S, PRE_S, MqttControl, Teacher, mqtt_args
from streamrec.synth import synthesize_session
from streamrec.training.examples import train_examples

MARKERS = ("a", "b")


def no_training(directory: str, method: str, out: str) -> dict[str, Any]:
    raise AssertionError("not trained in this test")


def frames(t0: float, t1: float, fps: float = 100.0, session: str = "default") -> list[Frame]:
    times = np.arange(round(t0 * fps), round(t1 * fps)) / fps
    return [Frame(session, float(t), np.full((2, 3), t), -1, 0.0) for t in times]


def test_an_example_is_its_own_take_with_the_stillness_around_it(tmp_path: Path) -> None:
    teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", no_training, control=None)
    teacher.write_frames("p1", frames(0.0, 2.0, session="p1"))
    assert teacher.command("record", ["wave"]) == "p1: recording wave from 1.99 s"
    teacher.write_frames("p1", frames(2.0, 3.0, session="p1"))
    assert teacher.command("stop") == "p1: wave from 1.99 to 2.99 s"
    teacher.write_frames("p1", frames(3.0, 3.5, session="p1"))
    assert not list(tmp_path.glob("*.npz"))  # (the stillness after it is still coming)
    teacher.write_frames("p1", frames(3.5, 5.0, session="p1"))
    (path,) = tmp_path.glob("*.npz")
    assert path.name == "p1-wave-001.npz" and teacher.examples == 1
    rec = read_recording(path)
    assert rec.markers == MARKERS
    assert rec.times[0] == pytest.approx(1.99 - PRE_S, abs=0.011)
    assert rec.times[-1] == pytest.approx(2.99 + POST_S, abs=0.011)
    np.testing.assert_array_equal(rec.positions[:, 0, 0], rec.times)  # (each frame, in order)
    (label,) = read_labels(sidecar_path(path))
    assert (label.label, label.start, label.end) == (
        "wave",
        pytest.approx(1.99),
        pytest.approx(2.99),
    )


def test_commands_that_cannot_be_done_are_refused_saying_why(tmp_path: Path) -> None:
    teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", no_training, control=None)
    assert "no frame came yet" in teacher.command("record", ["wave"])
    teacher.write_frames("p1", frames(0.0, 1.0, session="p1"))
    teacher.write_frames("p2", frames(0.0, 1.0, session="p2"))
    assert "record needs a label" in teacher.command("record")
    assert "label 'a b'" in teacher.command("record", ["a b"])
    assert "no example is being recorded" in teacher.command("stop")
    assert "unknown command 'jump'" in teacher.command("jump")
    assert "no frame of session 'p3'" in teacher.command("record", ["wave", "p3"])
    assert teacher.command("record", ["wave", "p1"]).startswith("p1: recording")
    assert "under way: stop it" in teacher.command("record", ["clap", "p1"])
    assert teacher.command("record", ["clap"]).startswith("p2: recording")  # (the latest)
    assert "dropped" in teacher.command("cancel", ["p2"])
    teacher.write_frames("p1", frames(1.0, 1.5, session="p1"))
    assert teacher.command("stop", ["p1"]).startswith("p1: wave")
    with pytest.raises(ConfigError, match="no such folder"):
        Teacher(tmp_path / "nope", MARKERS, 100.0, "pose", no_training, control=None)


def test_close_writes_an_example_under_way(tmp_path: Path) -> None:
    async def main() -> Teacher:
        teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", no_training, control=None)
        teacher.write_frames("default", frames(0.0, 1.0))
        teacher.command("record", ["wave"])
        teacher.write_frames("default", frames(1.0, 2.0))
        await teacher.close()
        return teacher

    teacher = asyncio.run(main())
    assert teacher.examples == 1 and (tmp_path / "default-wave-001.npz").exists()


@pytest.mark.slow
def test_taught_over_osc_the_new_model_replaces_the_old_one_and_no_frame_is_lost(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """A performer streams over OSC; a control client records two examples of each of two
    motions, asks for training, and gets ``/streamrec/teach/status`` answers back. Once
    the model trained on those examples is in, the motions recognized are the taught ones
    only, and every frame sent was recognized, before, during and after the swap."""
    from streamrec.live.codecs.osc import FlatCodec
    from streamrec.live.pipeline import run_pipeline
    from streamrec.live.sources.osc import OscSource

    data = make_data(tmp_path_factory)
    rec, labels = synthesize_session(5, exercises=EXERCISES, reps=(2, 2))
    after, _ = synthesize_session(6, exercises=EXERCISES[:2], reps=(2, 2))
    taught = EXERCISES[:2]
    examples = [lab for lab in labels if lab.label in taught][:4]
    assert {lab.label for lab in examples} == set(taught)
    codec = FlatCodec(len(data.model.markers))
    sink = ListSink()
    answers: list[str] = []

    async def main() -> tuple[Any, float]:
        teacher = Teacher(tmp_path, data.model.markers, data.model.fps, data.model.method,
                          train_examples, control=("127.0.0.1", 0))  # fmt: skip
        async with OscSource(data.model.markers, port=0) as src:
            task = asyncio.create_task(
                run_pipeline(data.model, src, [sink], stop=stop, teacher=teacher)
            )
            while teacher.port is None:
                await asyncio.sleep(0.01)
            loop = asyncio.get_running_loop()
            control, _ = await loop.create_datagram_endpoint(
                lambda: _Answers(answers), remote_addr=("127.0.0.1", teacher.port)
            )
            out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sent = 0

            async def send(positions: np.ndarray, times: np.ndarray) -> None:
                nonlocal sent
                for k in range(len(times)):  # at the pace the pipeline takes them
                    out.sendto(codec.encode(float(times[k]), positions[k]), ("127.0.0.1", src.port))
                    sent += 1
                    if sent % 64 == 0:
                        while src.stats.received < sent:
                            await asyncio.sleep(0.001)
                while task_frames() < sent:
                    await asyncio.sleep(0.005)

            def task_frames() -> int:
                return src.stats.accepted

            def command(verb: str, *args: str) -> None:
                b = OscMessageBuilder(f"/streamrec/teach/{verb}")
                for a in args:
                    b.add_arg(a, "s")
                control.sendto(b.build().dgram)

            async def answer(text: str, timeout: float) -> None:
                async with asyncio.timeout(timeout):
                    while not any(text in a for a in answers):
                        await asyncio.sleep(0.01)

            t, pos = rec.times, rec.positions
            done = 0
            for lab in examples:
                i, j = np.searchsorted(t, [lab.start, lab.end])
                await send(pos[done:i], t[done:i])
                command("record", lab.label)
                await answer(f"recording {lab.label}", 5)
                await send(pos[i:j], t[i:j])
                command("stop")
                await answer(f"{lab.label} from", 5)
                answers.clear()
                done = j
            end = np.searchsorted(t, examples[-1].end + POST_S + 0.5)
            await send(pos[done:end], t[done:end])
            assert teacher.examples == 4
            command("train")
            await answer("training on the examples", 5)
            while not any("now recognizing" in a for a in answers):  # frames go on meanwhile
                assert not any("failed" in a for a in answers), answers
                if end < len(t):  # (once the take is all sent, none is sent again)
                    step = min(end + 60, len(t))
                    await send(pos[end:step], t[end:step])
                    end = step
                await asyncio.sleep(0.05)
            swapped_at = float(t[end - 1])
            shifted = after.times - after.times[0] + t[-1] + 0.1
            await send(pos[end:], t[end:])
            await send(after.positions, shifted)
            stop.set()
            stats = await task
            out.close()
            control.close()
            return stats, swapped_at, sent

    stop = asyncio.Event()
    stats, swapped_at, sent = asyncio.run(asyncio.wait_for(main(), 240))
    assert stats.frames == sent and stats.source.lost == 0 and stats.rejected == 0
    assert {lab.label for lab in read_labels(sidecar_path(next(tmp_path.glob("*.npz"))))} <= set(
        taught
    )
    motions = [e for e in sink.events() if isinstance(e, Detection)]
    later = [e for e in motions if e.decided_at > swapped_at + 0.5]
    assert later and {e.label for e in later} <= set(taught), [e.label for e in later]
    assert any(e.decided_at < swapped_at for e in motions)  # (by the old model)
    assert stats.sessions["default"].recognizers == 2  # (the new model's from the swap on)
    assert (tmp_path / "model.npz").exists()


class _Answers(asyncio.DatagramProtocol):
    def __init__(self, answers: list[str]) -> None:
        self.answers = answers

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        msg = OscMessage(data)
        assert msg.address == "/streamrec/teach/status"
        self.answers.append(str(msg.params[0]))


@pytest.mark.slow
def test_taught_from_the_live_page_in_a_real_browser(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """``streamrec run --teach DIR --view``: in headless Chromium the page shows the
    teaching panel; typing a label and pressing record, then stop, writes an example;
    train makes the run swap in a model of the two motions taught, which the page says."""
    import subprocess
    import sys
    import time

    from browser import open_page
    from test_view import REPO, free_tcp_port

    from streamrec.formats import write_recording

    data = make_data(tmp_path_factory)
    take = tmp_path / "take.npz"
    write_recording(take, data.take)
    examples = tmp_path / "examples"
    examples.mkdir()
    port = free_tcp_port()
    log = tmp_path / "run.log"
    with open(log, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "streamrec", "run", str(data.model_path), "--source",
             f"file:{take}?rate=1&loop=1", "--teach", str(examples), "--control",
             "127.0.0.1:0", "--view", f"127.0.0.1:{port}", "--workers", "1"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=err,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while b"live view at" not in log.read_bytes():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)

        async def teach() -> str:
            async with open_page(f"http://127.0.0.1:{port}/", tmp_path / "profile") as page:

                async def shows(text: str, timeout: float = 60.0) -> str:
                    async with asyncio.timeout(timeout):
                        while True:
                            said = await page.evaluate(
                                "document.getElementById('teach-text').textContent"
                            )
                            if text in (said or ""):
                                return str(said)
                            await asyncio.sleep(0.1)

                await shows("examples in")
                assert not await page.evaluate("document.getElementById('teach').hidden")
                for label in ("squat", "jumping_jack"):
                    await page.evaluate(
                        f"document.getElementById('teach-label').value = '{label}';"
                        "document.getElementById('teach-record').click()"
                    )
                    await shows(f"recording {label}")
                    await asyncio.sleep(1.5)
                    await page.evaluate("document.getElementById('teach-stop').click()")
                    await shows(f"{label} from")
                    await shows(f"wrote default-{label}-001.npz", 10)
                await page.evaluate("document.getElementById('teach-train').click()")
                return await shows("now recognizing", 120)

        said = asyncio.run(asyncio.wait_for(teach(), 240))
    finally:
        proc.terminate()
        proc.wait(30)
    assert "2 motions (jumping_jack, squat)" in said, said
    assert sorted(p.name for p in examples.glob("*.npz")) == [
        "default-jumping_jack-001.npz",
        "default-squat-001.npz",
        "model.npz",
    ]


def test_mqtt_payloads_are_words_or_a_json_object() -> None:
    assert mqtt_args(b"wave p1") == ["wave", "p1"] and mqtt_args(b"") == []
    assert mqtt_args(b'{"label": "wave", "session": "p1"}') == ["wave", "p1"]
    with pytest.raises(ConfigError, match="not JSON"):
        mqtt_args(b"{nope")


def test_taught_over_mqtt_with_answers_on_the_status_topic(
    mosquitto: MosquittoBroker,  # noqa: F811
    tmp_path: Path,
) -> None:
    """``--control mqtt://HOST``: commands on ``streamrec/teach/VERB`` through a real
    Mosquitto, each answer published on ``streamrec/teach/status``."""
    import aiomqtt

    from streamrec.live.mqtt_security import MqttSecurity

    async def main() -> list[str]:
        teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", no_training, control=None)
        MqttControl(teacher, mosquitto.host, mosquitto.port, MqttSecurity(), "streamrec/teach")
        await teacher.open()
        answers: list[str] = []
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            await client.subscribe("streamrec/teach/status", qos=1)

            async def said(text: str) -> None:
                async with asyncio.timeout(10):
                    async for message in client.messages:
                        answers.append(bytes(message.payload).decode())  # type: ignore[arg-type]
                        if text in answers[-1]:
                            return

            await asyncio.wait_for(teacher.controls[0].connected.wait(), 10)
            teacher.write_frames("p1", frames(0.0, 2.0, session="p1"))
            await client.publish("streamrec/teach/record", b'{"label": "wave", "session": "p1"}')
            await said("recording wave")
            teacher.write_frames("p1", frames(2.0, 3.0, session="p1"))
            await client.publish("streamrec/teach/stop", b"")
            await said("wave from")
            await client.publish("streamrec/teach/jump", b"")
            await said("unknown command 'jump'")
            teacher.write_frames("p1", frames(3.0, 4.5, session="p1"))
            await said("wrote p1-wave-001.npz")
        await teacher.close()
        return answers

    answers = asyncio.run(asyncio.wait_for(main(), 60))
    assert (tmp_path / "p1-wave-001.npz").exists(), answers


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--teach", "nope"], "--teach nope: no such folder"),
        (["--teach", ".", "--workers", "2"], "in one process: use --workers 1"),
        (["--teach", ".", "--control", "bad"], "--control 'bad': HOST:PORT"),
    ],
)
def test_run_says_what_is_wrong_with_its_teaching_options(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, args: list[str], says: str
) -> None:
    import subprocess
    import sys

    data = make_data(tmp_path_factory)
    done = subprocess.run(
        [sys.executable, "-m", "streamrec", "run", str(data.model_path), "--source",
         "osc://127.0.0.1:0", *args],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and says in done.stderr, done.stderr


def slow_training(directory: str, method: str, out: str) -> dict[str, Any]:
    import time

    time.sleep(60)
    return {}


def broken_training(directory: str, method: str, out: str) -> dict[str, Any]:
    raise KeyError("no such thing")


def test_a_failed_training_is_said_and_one_under_way_stops_with_the_run(tmp_path: Path) -> None:
    import time

    async def main(trainer: Any, wait_for: str) -> tuple[list[str], float]:
        teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", trainer, control=None)
        said: list[str] = []
        teacher.listeners.append(said.append)
        teacher.command("train")
        async with asyncio.timeout(60):
            while not any(wait_for in s for s in said):
                await asyncio.sleep(0.05)
        started = time.monotonic()
        await teacher.close()
        return said, time.monotonic() - started

    said, _ = asyncio.run(main(broken_training, "training failed"))
    assert any("training failed, the running model stays: KeyError" in s for s in said), said
    said, took = asyncio.run(main(slow_training, "training on the examples"))
    assert "training stopped: the run ended" in said and took < 10, (said, took)


def test_a_control_port_beyond_loopback_is_warned_of(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    async def main() -> None:
        teacher = Teacher(tmp_path, MARKERS, 100.0, "pose", no_training, control=("0.0.0.0", 0))
        await teacher.open()
        await teacher.close()

    with caplog.at_level("WARNING", logger="streamrec.live.teaching"):
        asyncio.run(main())
    assert "takes commands from beyond this machine" in caplog.text
