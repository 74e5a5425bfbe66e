"""Fuzzing (hypothesis, bounded): the OSC decoders, the MQTT frame parsers, the model
loader and the CLI on bad files never raise anything but their documented errors."""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from streamrec.cli import main as cli_main
from streamrec.errors import ModelError, StreamrecError
from streamrec.events import Frame
from streamrec.live.codecs.frames import (
    FrameDecodeError,
    decode_binary_frame,
    decode_json_frame,
    encode_binary_frame,
    encode_json_frame,
)
from streamrec.live.codecs.osc import NotAFrame, OscDecodeError, make_codec
from streamrec.model import Model
from streamrec.recognizer import Recognizer
from streamrec.synth import synthesize_session
from streamrec.training.trainer import train

MARKERS = ("a", "b", "c")
FUZZ = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


def valid_datagrams() -> list[bytes]:
    pos = np.array([[0.1, 0.2, 0.3], [np.nan, np.nan, np.nan], [1.0, -1.0, 2.0]])
    out = []
    for layout in ("flat", "markers", "qtm"):
        codec = make_codec(layout, MARKERS)
        out.append(codec.encode(1.25, pos, session="p1"))
        out.append(codec.encode(2.5, pos))
    return out


SEEDS = valid_datagrams()


WILD_INTS = [b"\x7f\xff\xff\xff", b"\xff\xff\xff\xf0", b"\x00\x00\x00\x00", b"\x00\x01\x00\x00"]


@st.composite
def mutated(draw: st.DrawFn, seeds: list[bytes]) -> bytes:
    """A valid packet with bytes flipped, cut, inserted or spliced from another."""
    data = bytearray(draw(st.sampled_from(seeds)))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "splice", "int"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "splice":
            other = draw(st.sampled_from(seeds))
            data[i:] = other[draw(st.integers(0, len(other))) :]
        elif op == "int" and i + 4 <= len(data):  # a size or count field gone wild
            data[i : i + 4] = draw(st.sampled_from(WILD_INTS))
    return bytes(data)


@pytest.mark.parametrize("layout", ["flat", "markers", "qtm"])
@FUZZ
@given(data=st.one_of(st.binary(max_size=600), mutated(SEEDS)))
def test_osc_decoders_raise_only_their_errors(layout: str, data: bytes) -> None:
    codec = make_codec(layout, MARKERS)
    try:
        decoded = codec.decode(data)
    except (OscDecodeError, NotAFrame):
        return
    assert decoded.positions.shape == (3, 3) and math.isfinite(decoded.time)
    assert not np.isinf(decoded.positions).any()


def mqtt_seeds() -> list[bytes]:
    frame = Frame("p", 1.5, np.array([[0.0, 1.0, 2.0], [np.nan] * 3, [3.0, 4.0, 5.0]]), 7)
    return [encode_json_frame(frame, MARKERS), encode_binary_frame(frame)]


@FUZZ
@given(data=st.one_of(st.binary(max_size=400), mutated(mqtt_seeds())))
def test_mqtt_frame_parsers_raise_only_frame_decode_errors(data: bytes) -> None:
    for decode in (decode_json_frame, decode_binary_frame):
        try:
            got = decode(data, MARKERS)
        except FrameDecodeError:
            continue
        assert got.frame.positions.shape == (3, 3) and math.isfinite(got.frame.time)


@FUZZ
@given(
    doc=st.recursive(
        st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
        lambda inner: (
            st.lists(inner, max_size=4)
            | st.dictionaries(
                st.sampled_from(["time", "frame", "markers", "a", "b", "c"]), inner, max_size=4
            )
        ),
        max_leaves=12,
    )
)
def test_json_frame_parser_on_any_json_document(doc: object) -> None:
    try:
        payload = json.dumps(doc).encode()
    except ValueError:
        return
    with contextlib.suppress(FrameDecodeError):
        decode_json_frame(payload, MARKERS)


# -- the model loader -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, np.ndarray], Model]:
    take = synthesize_session(0, exercises=["squat", "jumping_jack"], reps=(2, 2))
    model = train([take])
    path = tmp_path_factory.mktemp("model") / "m.npz"
    model.save(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}, model


def mutate_array(draw: st.DrawFn, a: np.ndarray) -> np.ndarray:
    op = draw(st.sampled_from(["truncate", "reorder", "out_of_range", "dtype", "reshape", "empty"]))
    if a.ndim == 0:
        return np.array(draw(st.text(max_size=20)))
    if op == "truncate" and len(a):
        return a[: draw(st.integers(0, len(a) - 1))]
    if op == "reorder" and len(a) > 1:
        return a[np.random.default_rng(draw(st.integers(0, 99))).permutation(len(a))]
    if op == "out_of_range" and a.size:
        b = a.astype(np.float64 if a.dtype.kind == "f" else np.int64).copy()
        flat = b.reshape(-1)
        flat[draw(st.integers(0, flat.size - 1))] = draw(
            st.sampled_from([-1, 10**9, -(10**9), 2**62, np.nan, np.inf]) if b.dtype.kind == "f"
            else st.sampled_from([-1, 10**9, -(10**9), 2**62])
        )  # fmt: skip
        return b
    if op == "dtype":
        return a.astype(np.float32) if a.dtype.kind != "f" else a.astype(np.int64)
    if op == "reshape" and a.size:
        return a.reshape(-1)
    return a[:0]


#: where in a model's ``meta`` (paths of keys) the fuzzer breaks things
META_SECTIONS = [("methods", "parts", "references"), ("methods", "pose", "references"),
                 ("methods", "body", "references"), ("markers",), ("parts",), ("fps",),
                 ("methods", "pose", "options"), ("segmenter",), ("methods",),
                 ("method",)]  # fmt: skip


@st.composite
def broken_model(draw: st.DrawFn, files: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(files)
    keys = sorted(k for k in files if k != "meta")
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(keys))
        if draw(st.booleans()) and key in out:
            del out[key]
        elif key in out:
            out[key] = mutate_array(draw, out[key])
    if draw(st.booleans()):
        top = meta = json.loads(str(files["meta"]))
        *path, section = draw(st.sampled_from(META_SECTIONS))
        for k in path:
            meta = meta[k]
        value = meta.get(section)
        if isinstance(value, list) and value:
            i = draw(st.integers(0, len(value) - 1))
            if isinstance(value[i], dict):
                k = draw(st.sampled_from(sorted(value[i])))
                value[i][k] = draw(st.sampled_from([None, -1, "x", [], 1e308, [999999]]))
            else:
                value[i] = draw(st.sampled_from([None, 3, "", value[0]]))
        else:
            meta[section] = draw(st.sampled_from([None, -1.0, "x", [], {}]))
        out["meta"] = np.array(json.dumps(top))
    return out


@settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=True)  # fmt: skip
@given(data=st.data())
def test_the_model_loader_gives_model_errors_or_a_working_model(
    saved: tuple[dict[str, np.ndarray], Model], tmp_path_factory: pytest.TempPathFactory,
    data: st.DataObject,
) -> None:  # fmt: skip
    files, _model = saved
    arrays = data.draw(broken_model(files))
    path = tmp_path_factory.mktemp("fuzz") / "m.npz"
    np.savez(path, **arrays)  # type: ignore[arg-type]
    try:
        loaded = Model.load(path)
    except ModelError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    # it loaded: it must also recognize (a few seconds of a take) without a traceback
    take, _ = synthesize_session(1, exercises=["squat"], reps=(1, 1))
    take = take.frames(0, 600)
    try:
        r = Recognizer(loaded)
        r.update_block(take.positions, take.times)
        r.flush()
    except StreamrecError:
        pass


# -- the CLI on bad files --------------------------------------------------------------------


def bad_files(folder: Path) -> dict[str, Path]:
    files = {
        "text.npz": b"hello, this is not a model\n",
        "empty.npz": b"",
        "zip.npz": b"PK\x03\x04" + b"\x00" * 40,
        "text.c3d": b"not a c3d file at all" * 10,
        "nan.csv": b"time,a_x,a_y,a_z\n0.0,nan,nan,nan\n0.1,nan,nan,nan\n",
        "bad.csv": b"time,a_x\n0,1\n1,zz\n",
        "noext": b"x",
    }
    out = {}
    for name, content in files.items():
        out[name] = folder / name
        out[name].write_bytes(content)
    np.savez(folder / "foreign.npz", x=np.zeros(3))
    out["foreign.npz"] = folder / "foreign.npz"
    return out


def test_no_cli_command_gives_a_traceback_on_a_bad_file(
    tmp_path: Path, saved: tuple[dict[str, np.ndarray], Model], capsys: pytest.CaptureFixture[str]
) -> None:
    _, model = saved
    good_model = tmp_path / "good.npz"
    model.save(good_model)
    take = tmp_path / "take.npz"
    from streamrec.formats import write_recording

    write_recording(take, synthesize_session(2, exercises=["squat"], reps=(1, 1))[0].frames(0, 300))
    for name, path in bad_files(tmp_path).items():
        p = str(path)
        commands = [
            ["recognize", p, str(take)], ["recognize", str(good_model), p],
            ["evaluate", p, str(take)], ["evaluate", str(good_model), p],
            ["train", p, "-o", str(tmp_path / "out.npz")], ["segment", p],
            ["run", p, "--source", f"file:{take}?rate=0"],
            ["run", str(good_model), "--source", f"file:{p}?rate=0"],
        ]  # fmt: skip
        for argv in commands:
            code = cli_main(argv)
            err = capsys.readouterr().err
            assert code == 2, (name, argv, err)
            assert "Traceback" not in err and err.count("error:") == 1, (name, argv, err)
            assert len(err.strip().splitlines()) <= 3, (name, argv, err)
