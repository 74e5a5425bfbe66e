"""End to end: training, the model file, and the incremental recognizer."""

from __future__ import annotations

import copy
import dataclasses
import json
import zipfile
from itertools import pairwise

import numpy as np
import pytest

from streamrec import ConfigError, InputError, ModelError
from streamrec.evaluation.metrics import event_scores
from streamrec.events import Detection, Symbol
from streamrec.model import Model
from streamrec.model_options import BodyMethodOptions
from streamrec.recognizer import Recognizer, recognize
from streamrec.stages.symbolizer import Codebook, SymbolizerOptions
from streamrec.synth import synthesize_session
from streamrec.training.trainer import TrainOptions, train

EXERCISES = ["jumping_jack", "squat", "left_punch", "arm_circle"]
UNTRAINED = ["toe_touch", "torso_twist", "march", "overhead_clap"]


@pytest.fixture(scope="module")
def model() -> Model:
    takes = [synthesize_session(s, exercises=EXERCISES, reps=(2, 3)) for s in range(3)]
    return train(takes, TrainOptions(methods=("pose", "body", "parts")))


@pytest.fixture(scope="module")
def held_out():
    return synthesize_session(50, exercises=EXERCISES, reps=(2, 3))


def key(e):
    if isinstance(e, Symbol):
        return ("s", e.part, e.symbol, e.start_frame, e.end_frame, e.decided_frame)
    return ("m", e.label, e.part, e.start, e.end, e.score, e.decided_at)


METHODS = ["pose", "body", "parts"]


# Three training performers are few for the body spotter: on this held-out performer it
# finds a third of the motions (its arm circles fall into other primitives) but makes no
# false event; with six performers it finds 98 % (bench/eval_synth.py). The pose method's
# decoder finds seven of the nine here, with no false event: this performer's two jumping
# jacks match every reference worse than the filler (fitted low on the training takes,
# whose distractors it must not report) costs, and are left unexplained.
@pytest.mark.parametrize("method, recall", [("pose", 0.75), ("body", 0.3), ("parts", 0.5)])
def test_recognizes_trained_motions_of_an_unseen_performer(model, held_out, method, recall) -> None:
    rec, labels = held_out
    events = recognize(model, rec.positions, rec.times, method=method)
    body = [e for e in events if isinstance(e, Detection)]
    assert all(d.part == "body" for d in body)
    scores = event_scores(body, labels)
    assert scores["event_recall"] >= recall and scores["event_precision"] >= 0.8


def test_the_default_method_is_the_pose_spotter(model) -> None:
    assert model.method == "pose" and Recognizer(model).method == "pose"
    assert Recognizer(model, mode="sequential").method == "parts"
    with pytest.raises(ConfigError, match="method"):
        Recognizer(model, method="votes")


@pytest.mark.parametrize("method", METHODS)
def test_stays_silent_on_a_still_performer(model, held_out, method) -> None:
    rec, _ = held_out
    rng = np.random.default_rng(0)
    still = np.repeat(rec.positions[:1], 2400, axis=0) + rng.normal(0, 0.0015, (2400, 24, 3))
    events = recognize(model, still, np.arange(2400) / 120.0, method=method)
    assert not [e for e in events if isinstance(e, Detection)]


@pytest.mark.parametrize("method", METHODS)
def test_mostly_silent_on_motions_it_was_never_taught(model, method) -> None:
    rec, labels = synthesize_session(51, exercises=UNTRAINED, reps=(2, 3))
    events = recognize(model, rec.positions, rec.times, method=method)
    body = [e for e in events if isinstance(e, Detection)]
    assert len(body) <= len(labels) // 2


def test_body_states_while_streaming_equal_those_of_the_final_segments(model, held_out) -> None:
    """Resting parts are taken as resting before their rest segment is decided; that
    guess must be what the decided segments say."""
    from streamrec.stages.body_states import body_states

    rec, _ = held_out
    r = Recognizer(model, method="body")
    rows: list[np.ndarray] = []
    update = r._method._states.update  # type: ignore[attr-defined]

    def spy(symbols: list[Symbol], rest_known: float, *, checked: bool = False) -> list[np.ndarray]:
        out = update(symbols, rest_known, checked=checked)
        rows.extend(out)
        return out

    r._method._states.update = spy  # type: ignore[attr-defined]
    events = r.update_block(rec.positions, rec.times) + r.flush()
    symbols = [e for e in events if isinstance(e, Symbol)]
    rest = {p: model.body.rest for p in model.parts}
    offline = body_states(
        symbols, model.parts, rest, model.body.options.step_s, rec.times[0], rec.times[-1]
    )
    np.testing.assert_array_equal(np.stack(rows), offline)


@pytest.mark.parametrize("method", METHODS)
def test_frame_by_frame_equals_one_call(model, held_out, method) -> None:
    rec, _ = held_out
    rec = rec.frames(0, 4000)
    batch = recognize(model, rec.positions, rec.times, method=method)
    assert any(isinstance(e, Detection) for e in batch)
    r = Recognizer(model, method=method)
    stream = []
    for i in range(rec.n_frames):
        stream.extend(r.update(rec.positions[i], rec.times[i]))
    stream.extend(r.flush())
    assert [key(e) for e in stream] == [key(e) for e in batch]


@pytest.mark.parametrize("most", [20, 900])  # (a live pipeline's few frames; big blocks)
@pytest.mark.parametrize(
    "opts", [{"method": "pose"}, {"method": "body"}, {"method": "parts", "parts_events": True}]
)
def test_random_blocks_equal_one_call(model, held_out, opts, most) -> None:
    rec, _ = held_out
    batch = recognize(model, rec.positions, rec.times, **opts)
    r = Recognizer(model, **opts)
    rng = np.random.default_rng(1)
    out, i = [], 0
    while i < rec.n_frames:
        n = int(rng.integers(1, most))
        out.extend(r.update_block(rec.positions[i : i + n], rec.times[i : i + n]))
        i += n
    out.extend(r.flush())
    assert [key(e) for e in out] == [key(e) for e in batch]


@pytest.mark.parametrize("method", METHODS)
def test_reset_flush_and_copies(model, held_out, method) -> None:
    rec, _ = held_out
    rec = rec.frames(0, 3000)
    r = Recognizer(model, method=method)
    first = r.update_block(rec.positions, rec.times) + r.flush()
    assert r.flush() == []
    with pytest.raises(InputError, match="flushed"):
        r.update(rec.positions[0], 1e6)
    r.reset()
    head = r.update_block(rec.positions[:1500], rec.times[:1500])
    twin = copy.deepcopy(r)
    tail = r.update_block(rec.positions[1500:], rec.times[1500:]) + r.flush()
    twin_tail = twin.update_block(rec.positions[1500:], rec.times[1500:]) + twin.flush()
    assert [key(e) for e in head + tail] == [key(e) for e in first]
    assert [key(e) for e in twin_tail] == [key(e) for e in tail]


def test_bad_frames(model) -> None:
    r = Recognizer(model)
    with pytest.raises(InputError, match=r"expected \(24, 3\)"):
        r.update(np.zeros((3, 3)), 0.0)
    with pytest.raises(InputError, match=r"5 frames but times has shape \(3,\)"):
        r.update_block(np.zeros((5, 24, 3)), np.arange(3.0))
    assert r.update_block(np.zeros((0, 24, 3)), np.zeros(0)) == []


@pytest.mark.parametrize("method", METHODS)
def test_a_refused_frame_leaves_the_recognizer_as_it_was(model, held_out, method) -> None:
    """Bad input raises an InputError naming the fault and changes no state: the frames
    after it give what they give to a recognizer that never saw it."""
    rec, _ = held_out
    rec = rec.frames(0, 2400)
    half = 1200
    clean = Recognizer(model, method=method)
    want = clean.update_block(rec.positions[:half], rec.times[:half])
    want += clean.update_block(rec.positions[half:], rec.times[half:]) + clean.flush()
    r = Recognizer(model, method=method)
    got = r.update_block(rec.positions[:half], rec.times[:half])
    turned = rec.positions[half] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0, 0, 1]])
    bad = [
        (turned * 2.0, rec.times[half - 10], "does not increase"),  # back, another pose
        (np.full((24, 3), np.inf), rec.times[half], "beyond 1000 m from the origin, or infinite"),
        (rec.positions[half] + [0.0, 0.0, 1500.0], rec.times[half], "beyond 1000 m"),  # as run
        (np.zeros((23, 3)), rec.times[half], r"expected \(24, 3\)"),
    ]
    for pos, t, why in bad:
        with pytest.raises(InputError, match=why):
            r.update(pos, float(t))
    with pytest.raises(InputError):  # a block with one bad frame inside is refused whole
        block = rec.positions[half : half + 5].copy()
        block[3] = turned * 2.0
        times = rec.times[half : half + 5].copy()
        times[3] = rec.times[half - 10]
        r.update_block(block, times)
    got += r.update_block(rec.positions[half:], rec.times[half:]) + r.flush()
    assert [key(e) for e in got] == [key(e) for e in want]


@pytest.mark.parametrize("method", METHODS)
def test_frames_checked_by_the_caller_give_the_same_events_and_restarts(
    model, held_out, method
) -> None:
    """``checked=True`` (the pipeline checked each frame) skips the recognizer's own
    checks only: the same events, the same restarts at a time jump."""
    rec, _ = held_out
    rec = rec.frames(0, 2400)
    times = rec.times.copy()
    times[1200:] += 100.0  # a new take
    a, b = Recognizer(model, method=method), Recognizer(model, method=method)
    want = a.update_block(rec.positions[:1800], times[:1800])
    got = b.update_block(rec.positions[:1800], times[:1800], checked=True)
    for i in range(1800, 1900):
        want += a.update(rec.positions[i], float(times[i]))
        got += b.update(rec.positions[i], float(times[i]), checked=True)
    want += a.flush()
    got += b.flush()
    assert [key(e) for e in got] == [key(e) for e in want] and a.restarts == b.restarts == 1


def test_sequential_mode_runs(model, held_out) -> None:
    rec, _ = held_out
    events = recognize(model, rec.positions, rec.times, mode="sequential")
    body = [e for e in events if isinstance(e, Detection)]
    assert body and all(d.label in EXERCISES for d in body)


# --- model file ----------------------------------------------------------------------


def test_model_round_trip_gives_the_same_events(model, held_out, tmp_path) -> None:
    rec, _ = held_out
    rec = rec.frames(0, 5000)
    path = tmp_path / "m.npz"
    model.save(path)
    loaded = Model.load(path)
    assert loaded.per_part.references == model.per_part.references and loaded.parts == model.parts
    assert len(loaded.body.references) == len(model.body.references) > 0
    for a, b in zip(loaded.body.references, model.body.references, strict=True):
        assert (a.label, a.threshold, a.source) == (b.label, b.threshold, b.source)
        np.testing.assert_array_equal(a.states, b.states)
    a = recognize(model, rec.positions, rec.times)
    b = recognize(loaded, rec.positions, rec.times)
    assert [key(e) for e in a] == [key(e) for e in b]
    with zipfile.ZipFile(path) as z:
        assert all(not n.endswith(".pkl") for n in z.namelist())


def test_bad_model_files(model, tmp_path) -> None:
    with pytest.raises(ModelError, match="no such model"):
        Model.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(ModelError, match=r"not an \.npz file: it starts with b'not '"):
        Model.load(junk)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.zeros(3))
    with pytest.raises(ModelError, match="no 'meta'"):
        Model.load(foreign)
    path = tmp_path / "m.npz"
    model.save(path)
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    meta = json.loads(str(files["meta"]))
    meta["version"] = 99
    newer = tmp_path / "newer.npz"
    np.savez(newer, **{**files, "meta": np.array(json.dumps(meta))})
    with pytest.raises(ModelError, match="version 99 is not supported"):
        Model.load(newer)
    small = tmp_path / "small_tables.npz"  # body tables with fewer rows than symbols
    tables, zeros = files["body_tables"][:, :2, :2], np.zeros_like(files["body_states"])
    np.savez(small, **{**files, "body_tables": tables, "body_states": zeros})
    with pytest.raises(ModelError, match="symbols but the body tables only 1"):
        Model.load(small)
    bad_symbol = dict(files)
    bad_symbol["codebook0_cluster"] = files["codebook0_cluster"].copy()
    bad_symbol["codebook0_cluster"][0] = len(files["codebook0_sizes"])
    odd = tmp_path / "odd_symbol.npz"
    np.savez(odd, **bad_symbol)
    with pytest.raises(ModelError, match="member symbols outside"):
        Model.load(odd)
    del files["codebook0_data"]
    broken = tmp_path / "broken.npz"
    np.savez(broken, **files)
    with pytest.raises(ModelError, match="incomplete"):
        Model.load(broken)


def _rewritten(path, tmp_path, name, change) -> object:
    """``path``'s model with its JSON metadata changed by ``change(meta)``."""
    with np.load(path) as z:
        files = {k: z[k] for k in z.files}
    meta = json.loads(str(files["meta"]))
    change(meta)
    out = tmp_path / name
    np.savez(out, **{**files, "meta": np.array(json.dumps(meta))})
    return out


def _as_version(meta: dict, version: int) -> None:
    """A version-4 ``meta`` laid out as a version-2 or -3 file's: the methods' sections side
    by side, the default method in the body section."""
    methods, method = meta.pop("methods"), meta.pop("method")
    meta.update(
        version=version,
        pose=methods["pose"]["options"], pose_references=methods["pose"]["references"],
        body={**methods["body"]["options"], "method": method},
        body_references=methods["body"]["references"],
        spotter=methods["parts"]["spotter"], fusion=methods["parts"]["fusion"],
        references=methods["parts"]["references"],
    )  # fmt: skip


def _sections(m: Model) -> tuple:
    return (m.pose.options, m.body.options, m.per_part.spotter, m.per_part.fusion)


def test_pose_references_keep_their_longest_pause(model, tmp_path) -> None:
    pauses = [r.pause for r in model.pose.references]
    assert min(pauses) >= 0 and max(pauses) > 0  # (holds inside the synthetic exercises)
    path = tmp_path / "m.npz"
    model.save(path)
    assert [r.pause for r in Model.load(path).pose.references] == pauses

    def without(meta: dict) -> None:  # a model from before the pause was kept
        for r in meta["methods"]["pose"]["references"]:
            del r["pause"]

    old = Model.load(_rewritten(path, tmp_path, "old.npz", without))
    assert {r.pause for r in old.pose.references} == {-1}  # not known: no bound

    def bad(meta: dict) -> None:
        meta["methods"]["pose"]["references"][0]["pause"] = -2

    with pytest.raises(ModelError, match="pose reference 0 has a pause of -2 steps"):
        Model.load(_rewritten(path, tmp_path, "bad.npz", bad))


def test_version_4_keeps_each_method_in_its_own_section(model, tmp_path) -> None:
    path = tmp_path / "m.npz"
    model.save(path)
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
    assert meta["version"] == 4 and meta["method"] == "pose"
    assert set(meta["methods"]) == {"pose", "body", "parts"}
    assert len(meta["methods"]["pose"]["references"]) == len(model.pose.references)
    assert "method" not in meta["methods"]["body"]["options"]

    def unknown(meta: dict) -> None:
        meta["method"] = "paper"

    with pytest.raises(ModelError, match="default method 'paper' is not one of pose, body, parts"):
        Model.load(_rewritten(path, tmp_path, "unknown.npz", unknown))

    def lacking(meta: dict) -> None:
        del meta["methods"]["body"]

    with pytest.raises(ModelError, match=r"model methods must be \['pose', 'body', 'parts'\]"):
        Model.load(_rewritten(path, tmp_path, "lacking.npz", lacking))


def test_a_version_3_file_reads_as_version_4(model, held_out, tmp_path) -> None:
    """A version-3 file (sections side by side, the default method in the body section)
    gives the same model as version 4, and its recognizer the same events."""
    path = tmp_path / "m.npz"
    model.save(path)
    v3 = Model.load(_rewritten(path, tmp_path, "v3.npz", lambda m: _as_version(m, 3)))
    assert _sections(v3) == _sections(model) and v3.default_method == "pose"
    assert v3.per_part.references == model.per_part.references
    assert [r.label for r in v3.pose.references] == [r.label for r in model.pose.references]

    def body_default(meta: dict) -> None:
        _as_version(meta, 3)
        meta["body"]["method"] = "body"

    assert Model.load(_rewritten(path, tmp_path, "v3b.npz", body_default)).method == "body"
    rec, _ = held_out
    rec = rec.frames(0, 3000)
    for method in ("pose", "body", "parts"):
        a = recognize(model, rec.positions, rec.times, method=method)
        b = recognize(v3, rec.positions, rec.times, method=method)
        assert [key(e) for e in a] == [key(e) for e in b]


def test_a_version_2_file_reads_as_its_recognizer_read_it(model, held_out, tmp_path) -> None:
    """Version 2 had untyped sections, and the recognizer filled a missing key itself
    (hold off, no excursion check, ...); its reader fills them the same way, and a file
    with every key gives the same model as version 4."""
    path = tmp_path / "m.npz"
    model.save(path)

    def old_v2(meta: dict) -> None:
        _as_version(meta, 2)
        for key in ("hold", "min_excursion", "rank"):
            del meta["pose"][key]
        del meta["body"]["method"]

    full = Model.load(_rewritten(path, tmp_path, "v2.npz", lambda m: _as_version(m, 2)))
    assert _sections(full) == _sections(model)
    old = Model.load(_rewritten(path, tmp_path, "old.npz", old_v2))
    o = old.pose.options
    assert (o.hold, o.min_excursion, o.rank) == (False, 0.0, "ratio")
    assert old.default_method == "body" and old.method == "body"
    assert model.pose.options.hold is True and model.method == "pose"  # (what is written now)
    rec, _ = held_out
    rec = rec.frames(0, 3000)
    a = recognize(model, rec.positions, rec.times)
    b = recognize(full, rec.positions, rec.times)
    assert [key(e) for e in a] == [key(e) for e in b]


def test_a_version_3_file_from_before_reject_keeps_its_behaviour(model, tmp_path) -> None:
    """Version-3 files written before the pose section had ``reject`` recognized without
    it; they still do, and a new file writes it (on)."""
    path = tmp_path / "m.npz"
    model.save(path)
    assert model.pose.options.reject is True and Model.load(path).pose.options.reject is True

    def before(meta: dict) -> None:
        _as_version(meta, 3)
        del meta["pose"]["reject"]

    old = Model.load(_rewritten(path, tmp_path, "before.npz", before))
    assert old.pose.options.reject is False
    assert dataclasses.replace(old.pose.options, reject=True) == model.pose.options


def test_model_sections_are_typed_and_checked(model, tmp_path) -> None:
    from streamrec.model_options import BodyMethodOptions, PoseMethodOptions, SpotterOptions

    assert isinstance(model.pose.options, PoseMethodOptions) and model.pose.parts
    with pytest.raises(ConfigError, match="hold must be true or false"):
        PoseMethodOptions(hold="yes")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="overlap must be a number"):
        BodyMethodOptions(overlap=-1.0)
    with pytest.raises(ConfigError, match="mode must be spotting or sequential"):
        SpotterOptions(mode="greedy")
    path = tmp_path / "m.npz"
    model.save(path)

    def unknown(meta: dict) -> None:
        meta["methods"]["pose"]["options"]["hold_forever"] = True

    def bad_value(meta: dict) -> None:
        meta["methods"]["body"]["options"]["step_s"] = -0.1

    with pytest.raises(ModelError, match=r"unknown options \['hold_forever'\]"):
        Model.load(_rewritten(path, tmp_path, "unknown.npz", unknown))
    with pytest.raises(ModelError, match="body option step_s must be a number > 0"):
        Model.load(_rewritten(path, tmp_path, "bad.npz", bad_value))


def test_training_builds_only_the_methods_a_model_uses() -> None:
    takes = [synthesize_session(s, exercises=EXERCISES[:2], reps=(2, 2)) for s in range(2)]
    plain = train(takes)  # the default method alone
    assert plain.method == "pose" and plain.training["methods"] == ["pose"]
    assert plain.pose.references and not plain.per_part.references and not plain.body.references
    for method in ("body", "parts"):
        with pytest.raises(ConfigError, match=f"not trained for the {method} method"):
            Recognizer(plain, method=method)
    both = train(takes, TrainOptions(methods=("parts",)))
    assert both.training["methods"] == ["pose", "parts"] and both.per_part.references
    assert not both.body.references
    Recognizer(both, method="parts")
    with pytest.raises(ConfigError, match="among"):
        train(takes, TrainOptions(methods=("poses",)))


def test_training_errors() -> None:
    from streamrec.errors import ConfigError

    with pytest.raises(ConfigError, match="at least one"):
        train([])
    rec, labels = synthesize_session(1, exercises=["squat"], reps=(2, 2))
    with pytest.raises(ConfigError, match="no labels"):
        train([(rec, [])])
    with pytest.raises(ConfigError, match=r"\['nose'\] are not among"):
        train([(rec, labels)], TrainOptions(parts=("nose",)))
    for body, message in [
        ({"snap_s": -1.0}, "snap_s must be a number >= 0"),
        ({"hold": "no"}, "hold must be true or false"),
        ({"step_s": 0}, "step_s must be a number > 0"),
    ]:
        with pytest.raises(ConfigError, match=message):
            train([(rec, labels)], TrainOptions(method="body", body=BodyMethodOptions(**body)))
    with pytest.raises(ConfigError, match=r"TrainOptions\.body must be a BodyMethodOptions"):
        TrainOptions(body={"hold": False})  # type: ignore[arg-type]


# --- codebook ------------------------------------------------------------------------


def test_codebook_clusters_by_distance_and_round_trips() -> None:
    rng = np.random.default_rng(0)
    base = np.cumsum(rng.normal(0, 0.01, (40, 3)), axis=0)
    book = Codebook("p", SymbolizerOptions(theta=0.02))
    a = book.learn(base)
    b = book.learn(base + 0.001)  # within theta: same primitive
    c = book.learn(base + 0.5)  # far: a new one
    assert a == b != c and book.n_clusters == 2 and book.n_members == 3
    assert book.symbolize(base + 0.0005) == (a, pytest.approx(0.0005, abs=2e-4))
    assert book.symbolize(base + 0.49, "brute")[0] == c
    again = Codebook.from_arrays("p", book.to_arrays(), book.options)
    assert again.symbolize(base + 0.49) == book.symbolize(base + 0.49)
    paper = Codebook("p", SymbolizerOptions(theta=0.0))
    assert len({paper.learn(base + d) for d in (0.0, 0.001, 0.002)}) == 3


def test_one_take_of_few_examples_recognizes_another_performer() -> None:
    """A capture stage: one performer, two examples of each of two motions in one take."""
    takes = [synthesize_session(s, exercises=["squat", "left_punch"], reps=(2, 2)) for s in (0, 1)]
    model = train(takes[:1])
    rec, labels = takes[1]
    found = [e for e in recognize(model, rec.positions, rec.times) if isinstance(e, Detection)]
    scores = event_scores(found, labels)
    assert scores["event_recall"] >= 0.75 and scores["event_precision"] >= 0.75


def test_an_unknown_marker_set_is_taken_relative_to_its_centre(held_out) -> None:
    """Markers named nothing streamrec knows: no body frame, so the pose method takes
    positions relative to the markers' mean, and a new performer is still recognized."""
    import dataclasses

    def renamed(take):
        rec, labels = take
        names = tuple(f"M{i:02d}" for i in range(rec.n_markers))
        return dataclasses.replace(rec, markers=names), labels

    takes = [renamed(synthesize_session(s, exercises=EXERCISES, reps=(2, 3))) for s in range(3)]
    model = train(takes)
    assert model.body_frame.root is None and model.pose.options.center is True
    rec, labels = renamed(held_out)
    moved = rec.positions + np.array([1.5, -0.8, 0.0])  # elsewhere in the room
    found = [e for e in recognize(model, moved, rec.times) if isinstance(e, Detection)]
    scores = event_scores(found, labels)
    assert scores["event_recall"] >= 0.6 and scores["event_precision"] >= 0.6


def test_every_method_has_its_part_recognizer_and_trainer(model) -> None:
    """One name per method keys its model part, how it recognizes and how it is trained
    (no if / elif); each part tells whether a model was trained for it."""
    from streamrec.model import METHOD_PARTS, METHODS
    from streamrec.recognizer import METHOD_REGISTRY
    from streamrec.training.trainer import TRAINERS

    assert tuple(METHOD_REGISTRY) == METHODS == tuple(METHOD_PARTS)
    assert set(TRAINERS) == set(METHODS)
    assert [m for m in METHODS if not METHOD_REGISTRY[m].candidates] == ["parts"]
    for name, cls in METHOD_PARTS.items():
        part = model.part(name)
        assert isinstance(part, cls) and part.method == name and part.trained
        assert not cls().trained  # (a part nothing was trained for)
    with pytest.raises(ConfigError, match="unknown method 'paper'"):
        model.part("paper")


def test_a_spread_symbolizer_searches_once_a_frame(model, held_out) -> None:
    """Segments closed at one frame are searched at that frame and the next ones, one a
    frame, each symbol decided where it was searched; fed in blocks as in one; the pose
    method's recognizer makes at most one search a frame and gives one call's events."""
    from streamrec.stages.body_frame import BodyFrame
    from streamrec.stages.segmenter import Segmenter
    from streamrec.stages.symbolizer import Symbolizer

    rec, _ = held_out
    rec = rec.frames(0, 2400)
    bf = BodyFrame(model.canonical, model.parts, model.fps, model.body_frame)
    seg = Segmenter(model.parts, model.fps, model.segmenter)
    body = bf.update_block(rec.positions, rec.times)
    segments = seg.update_block(body, rec.times) + seg.flush()
    plain = Symbolizer(model.codebooks, model.symbolizer.still_m)
    want = [plain.symbol(s) for s in segments]
    assert max(np.unique([s.decided_frame for s in segments], return_counts=True)[1]) > 1
    last = rec.n_frames - 1
    whole = Symbolizer(model.codebooks, model.symbolizer.still_m, spread=True)
    at_once = whole.flush(segments, last)
    frames = [s.decided_frame for s in at_once]
    assert all(b > a or b == last for a, b in pairwise(frames))  # (one search a frame,
    # but at the end of the stream, where no frame is left)
    assert all(f >= s.decided_frame for f, s in zip(frames, segments, strict=True))
    assert [dataclasses.replace(s, decided_frame=0) for s in at_once] == [
        dataclasses.replace(s, decided_frame=0) for s in want
    ]
    blocks = Symbolizer(model.codebooks, model.symbolizer.still_m, spread=True)
    got = []
    for end in range(99, last + 1, 100):  # (the segments as the segmenter decided them)
        got += blocks.update_block([s for s in segments if end - 100 < s.decided_frame <= end], end)
    got += blocks.flush([s for s in segments if s.decided_frame > end], last)
    assert got == at_once
    r = Recognizer(model, method="pose")
    events = []
    for i in range(rec.n_frames):
        events += r.update(rec.positions[i], float(rec.times[i]))
    events += r.flush()
    searched = [e.decided_frame for e in events if isinstance(e, Symbol) and e.decided_frame < last]
    assert len(searched) == len(set(searched)) > 0.9 * len(segments)
    assert [key(e) for e in events] == [key(e) for e in recognize(model, rec.positions, rec.times)]
