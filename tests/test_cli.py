"""The command line: exact output shapes, real files, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from streamrec.cli import main
from streamrec.formats import read_recording, write_recording
from streamrec.testing import random_motion


def test_segment_prints_one_json_line_per_segment(tmp_path, capsys) -> None:
    rec = random_motion(0, n_frames=1200, n_parts=2)
    path = tmp_path / "take.csv"
    write_recording(path, rec)
    assert main(["segment", str(path)]) == 0
    out = capsys.readouterr()
    lines = [json.loads(line) for line in out.out.splitlines()]
    assert lines and all(set(d) == {"type", "part", "start", "end", "n_frames"} for d in lines)
    assert {d["part"] for d in lines} == {"m0", "m1"}
    assert all(d["type"] == "segment" and d["end"] > d["start"] for d in lines)
    assert "segments of 2 parts" in out.err


def test_segment_parts_option(tmp_path, capsys) -> None:
    path = tmp_path / "take.npz"
    write_recording(path, random_motion(1, n_frames=900, n_parts=3))
    assert main(["segment", str(path), "--parts", "m2"]) == 0
    assert {json.loads(x)["part"] for x in capsys.readouterr().out.splitlines()} == {"m2"}


def test_segment_errors_name_the_problem(tmp_path, capsys) -> None:
    assert main(["segment", str(tmp_path / "missing.csv")]) == 2
    assert "missing.csv" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("time,a_x,a_y\n0,1,2\n")
    assert main(["segment", str(bad)]) == 2
    assert "bad.csv" in capsys.readouterr().err
    path = tmp_path / "take.npz"
    write_recording(path, random_motion(1, n_frames=300, n_parts=1))
    assert main(["segment", str(path), "--parts", "nose"]) == 2
    assert "nose" in capsys.readouterr().err


def test_synth_is_deterministic_and_readable(tmp_path, capsys) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["synth", str(a), "--sessions", "1", "--seed", "3", "--format", "npz"]) == 0
    assert main(["synth", str(b), "--sessions", "1", "--seed", "3", "--format", "npz"]) == 0
    ra = read_recording(a / "session_000.npz")
    rb = read_recording(b / "session_000.npz")
    np.testing.assert_array_equal(ra.positions, rb.positions)
    labels = "session_000.labels.csv"
    assert (a / labels).read_bytes() == (b / labels).read_bytes()
    assert ra.n_markers == 24


def test_bad_option_values_are_refused(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["synth", "x", "--sessions", "0"])
    assert "--sessions" in capsys.readouterr().err


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two short synthetic sessions written to disk, and a model trained on the first."""
    from streamrec.formats import write_labels
    from streamrec.synth import synthesize_session

    root = tmp_path_factory.mktemp("cli")
    paths = []
    for seed in (0, 1):
        rec, labels = synthesize_session(seed, exercises=["squat", "left_punch"], reps=(2, 2))
        path = root / f"take{seed}.npz"
        write_recording(path, rec)
        write_labels(root / f"take{seed}.labels.csv", labels)
        paths.append(path)
    model = root / "model.npz"
    assert main(["train", str(paths[0]), "-o", str(model)]) == 0
    return model, paths


def test_train_and_recognize_print_the_documented_lines(trained, capsys) -> None:
    model, paths = trained
    capsys.readouterr()
    assert main(["recognize", str(model), str(paths[1])]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    motions = [d for d in lines if d["type"] == "motion"]
    segments = [d for d in lines if d["type"] == "segment"]
    assert motions and segments
    assert all(
        set(d) == {"type", "label", "start", "end", "score", "part", "decided_at"} for d in motions
    )
    assert all(set(d) == {"type", "part", "symbol", "start", "end"} for d in segments)
    assert {d["label"] for d in motions} <= {"squat", "left_punch"}
    assert all(d["decided_at"] >= d["end"] for d in motions)
    assert main(["recognize", str(model), str(paths[1]), "--motions-only"]) == 0
    only = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert only == motions


def test_labels_prints_stable_ids(trained, capsys) -> None:
    from streamrec.model import Model

    model, _ = trained
    capsys.readouterr()
    assert main(["labels", str(model)]) == 0
    assert capsys.readouterr().out.splitlines() == ["0\tleft_punch", "1\tsquat"]
    assert Model.load(model).label_ids == {"left_punch": 0, "squat": 1}


def test_train_takes_body_options(trained, tmp_path, capsys) -> None:
    from streamrec.model import Model

    _, paths = trained
    plain = tmp_path / "plain.npz"
    args = ["train", str(paths[0]), "-o", str(plain), "--body", "snap_s=0", "--body", "hold=off"]
    assert main(args) == 0
    body = Model.load(plain).body.options
    assert body.snap_s == 0.0 and body.hold is False and body.cover is True
    for bad, message in [
        ("hold=maybe", "hold must be true or false"),
        ("window=2.5", "window takes a whole number"),
        ("snap=1", "KEY one of"),
        ("snap_s=-1", "snap_s must be a number >= 0"),
    ]:
        assert main(["train", str(paths[0]), "-o", str(tmp_path / "x.npz"), "--body", bad]) == 2
        assert message in capsys.readouterr().err


def test_recognize_errors(trained, tmp_path, capsys) -> None:
    model, paths = trained
    assert main(["recognize", str(tmp_path / "none.npz"), str(paths[1])]) == 2
    assert "no such model" in capsys.readouterr().err
    other = tmp_path / "other.npz"
    write_recording(other, random_motion(0, n_frames=300, n_parts=2))
    assert main(["recognize", str(model), str(other)]) == 2
    assert "lacks the model's markers" in capsys.readouterr().err


def test_evaluate_prints_a_table_and_writes_the_documented_json(trained, tmp_path, capsys) -> None:
    from streamrec.evaluation.report import RESULT_KEYS

    model, paths = trained
    out = tmp_path / "scores.json"
    assert main(["evaluate", str(model), str(paths[1]), "--json", str(out)]) == 0
    assert "precision" in capsys.readouterr().out.lower()
    result = json.loads(out.read_text())
    assert set(result) == set(RESULT_KEYS)
    assert 0.0 <= result["event_f1"] <= 1.0
    parts = set(result["table1"]["per_part"])
    assert parts and set(result["segment_accuracy"]["per_part"]) == parts
    assert all(row["clusters"] >= 1 for row in result["table1"]["per_part"].values())


def test_plot_writes_a_png(trained, tmp_path, capsys) -> None:
    pytest.importorskip("matplotlib", reason="streamrec plot needs the plot extra")
    model, paths = trained
    png = tmp_path / "take.png"
    assert main(["plot", str(model), str(paths[1]), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_cli_methods_match_the_model() -> None:
    from streamrec import cli, model

    assert cli.METHODS == model.METHODS


def test_train_takes_pose_options_and_refuses_bad_ones(tmp_path, trained, capsys) -> None:
    _, paths = trained
    out = tmp_path / "m.npz"
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "horizon_s=0.5"]) == 0
    from streamrec.model import Model

    assert Model.load(out).pose.options.horizon_s == 0.5
    err = capsys.readouterr().err
    assert "squat" in err and "examples in 1 takes" in err
    from streamrec.training.pose import is_tempo_variant

    examples = [r for r in Model.load(out).pose.references if not is_tempo_variant(r)]
    whole = sum(r.whole for r in examples)
    assert f"  {whole} of {len(examples)} examples had rest" in err
    assert "tempo variants" in err  # (one take: every motion has few examples)
    # one take: nothing to learn a distance from, and train says so
    assert "pose metric: not learned (0 pairs of one motion in different recordings" in err
    assert main(["train", *map(str, paths), "-o", str(out), "--pose", "metric_shrink=0.5"]) == 0
    err = capsys.readouterr().err
    assert "pose metric: learned from" in err
    assert (
        Model.load(out).training["pose_metric"] in err
        and Model.load(out).pose.options.metric_shrink == 0.5
    )
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "metric_shrink=2"]) == 2
    assert "metric_shrink must be a number in [0, 1]" in capsys.readouterr().err
    assert main(["train", str(paths[0]), "-o", str(out), "--method", "body"]) == 0
    assert Model.load(out).method == "body"
    assert main(["train", str(paths[0]), "-o", str(out), "--method", "pose,parts"]) == 0
    both = Model.load(out)
    assert both.method == "pose" and both.per_part.references and not both.body.references
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["train", str(paths[0]), "-o", str(out), "--method", "pose,paper"])
    assert "a comma list of them, got 'pose,paper'" in capsys.readouterr().err
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "horizon=1"]) == 2
    assert "pose option wants KEY=VALUE" in capsys.readouterr().err
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "min_moving=3"]) == 2
    assert "min_moving must be a number in [0, 1]" in capsys.readouterr().err


def test_train_picks_the_pose_grid_by_the_frame_rate(tmp_path, trained, capsys) -> None:
    from streamrec.model import Model

    _, paths = trained
    out = tmp_path / "m.npz"
    assert main(["train", str(paths[0]), "-o", str(out)]) == 0  # 120 Hz: the fine grid
    assert Model.load(out).pose.options.step_s == 0.05
    err = capsys.readouterr().err
    assert "pose grid: 0.05 s steps, activities end after 0.15 s still (the fine grid" in err
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "step_s=0.2"]) == 0
    assert Model.load(out).pose.options.step_s == 0.2
    err = capsys.readouterr().err
    assert "0.2 s steps, activities end after 0.1 s still (step_s as given)" in err
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "fine_rate_hz=200"]) == 0
    assert (
        Model.load(out).pose.options.step_s == 0.1
        and Model.load(out).pose.options.fine_rate_hz == 200
    )
    assert "(a 120 Hz source, under fine_rate_hz 200)" in capsys.readouterr().err
    assert main(["train", str(paths[0]), "-o", str(out), "--pose", "fine_rate_hz=-1"]) == 2
    assert "fine_rate_hz must be a number >= 0" in capsys.readouterr().err


def test_help_imports_no_numpy() -> None:
    """``streamrec --help`` and the parser load no numpy (nor numba): it stays quick."""
    import subprocess
    import sys

    code = (
        "import sys, contextlib, io\n"
        "from streamrec.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['run', '--help'])\n"
        "heavy = sorted(m for m in ('numpy', 'numba', 'aiomqtt') if m in sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_progress_bars_show_on_a_terminal_only(tmp_path) -> None:
    """synth on a pseudo-terminal draws a tqdm bar on stderr; into a pipe, nothing."""
    import os
    import pty
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "streamrec.cli", "synth", str(tmp_path / "a"), "--sessions", "2"]
    import fcntl
    import select
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a real size
    proc = subprocess.Popen(cmd, stderr=slave, stdout=subprocess.DEVNULL)
    os.close(slave)
    seen = b""
    while True:  # read while it runs: a closed pty may drop what was not read
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    proc.wait(timeout=120)
    os.close(master)
    assert proc.returncode == 0
    assert b"synth" in seen and b"2/2" in seen, seen
    piped = subprocess.run([*cmd[:4], str(tmp_path / "b"), "--sessions", "2"],
                           capture_output=True, timeout=120)  # fmt: skip
    assert piped.returncode == 0 and piped.stderr == b""


def test_train_counts_the_references_of_the_methods_it_trained(tmp_path, capsys) -> None:
    """The counts `train` prints are those of the methods the model has (not the per-part
    patterns alone, which read 0 for a pose-only model)."""
    from streamrec.formats import write_labels
    from streamrec.model import Model
    from streamrec.synth import synthesize_session

    rec, labels = synthesize_session(0, exercises=["squat", "left_punch"], reps=(2, 2))
    write_recording(tmp_path / "t.npz", rec)
    write_labels(tmp_path / "t.labels.csv", labels)
    out = tmp_path / "m.npz"
    capsys.readouterr()
    assert main(["train", str(tmp_path / "t.npz"), "-o", str(out)]) == 0
    model = Model.load(out)
    n = len(model.pose.references)
    assert n > 0 and not model.per_part.references
    assert f"{n} pose references (the default method)" in capsys.readouterr().err
    assert model.references_text() == f"{n} pose references (the default method)"


def test_every_source_scheme_has_its_parser_options_and_builder() -> None:
    """One registry per step of a source URL (parse, options, build), keyed alike."""
    from streamrec.live.url_options import SOURCE_DEFAULTS, SOURCE_OPTIONS
    from streamrec.live.url_parsing import SOURCE_PARSERS
    from streamrec.live.urls import SOURCE_BUILDERS

    assert set(SOURCE_PARSERS) == set(SOURCE_OPTIONS) == set(SOURCE_BUILDERS)
    assert set(SOURCE_DEFAULTS) == set(SOURCE_OPTIONS)


def test_every_sink_scheme_has_its_parser_options_and_builder() -> None:
    from streamrec.live.url_options import SINK_DEFAULTS, SINK_OPTIONS
    from streamrec.live.url_parsing import SINK_PARSERS
    from streamrec.live.urls import SINK_BUILDERS

    assert set(SINK_PARSERS) == set(SINK_OPTIONS) == set(SINK_BUILDERS) == set(SINK_DEFAULTS)
