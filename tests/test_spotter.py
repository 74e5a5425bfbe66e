"""Spotting stage: CDP candidates -> confirmed detections (ALGORITHM.md §5)."""

from __future__ import annotations

import copy
import itertools
import math
import pickle

import naive_spotter
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamrec.errors import ConfigError, InputError
from streamrec.events import Detection, Symbol
from streamrec.kernels.cdp import CdpState
from streamrec.spotting.parts.spotter import Reference, Spotter, calibrate_threshold, spot

FPS = 100.0
PER = 10  # frames per segment
LATENCY = 3  # frames from a segment's end to its symbol's emission
FILLER = tuple(range(20, 30))  # symbols no test reference uses


def make_symbols(
    x, *, part: str = "lw", rest: set[int] | None = None, lengths=None
) -> list[Symbol]:
    """Symbol ``k`` is a segment of ``lengths[k]`` frames (default PER), emitted LATENCY
    frames after its end; ``rest`` holds the indices of rest segments."""
    out, f = [], 0
    for k, s in enumerate(x):
        n = PER if lengths is None else lengths[k]
        is_rest = k in (rest or ())
        out.append(
            Symbol(part, int(s), f, f + n, f / FPS, (f + n) / FPS, 0.0, is_rest, f + n + LATENCY)
        )
        f += n
    return out


def frame_times(symbols, extra: int = 0) -> np.ndarray:
    return np.arange(symbols[-1].decided_frame + 1 + extra) / FPS


def idx(det: Detection) -> tuple[str, int, int]:
    """(label, first symbol index, last symbol index) of a detection on make_symbols data."""
    return det.label, det.start_frame // PER, det.end_frame // PER - 1


def core(dets) -> list[tuple]:
    """A detection without its decision time."""
    return [(d.label, d.part, d.start, d.end, d.score, d.start_frame, d.end_frame) for d in dets]


def embed(rng, refs, n_filler: int = 60, copies: int = 2):
    """Random filler with exact copies of ``refs`` (tuples) at random places; returns the
    string and the expected (label index, start, end) of every copy."""
    pieces = [(r, i) for i in range(copies) for r in range(len(refs))]
    rng.shuffle(pieces)
    cuts = np.sort(rng.integers(0, n_filler, len(pieces)))
    x, truth, prev = [], [], 0
    for (r, _), cut in zip(pieces, cuts, strict=True):
        x.extend(rng.choice(FILLER, int(cut) - prev).tolist())
        prev = int(cut)
        truth.append((r, len(x), len(x) + len(refs[r]) - 1))
        x.extend(refs[r])
    x.extend(rng.choice(FILLER, n_filler - prev).tolist())
    return x, truth


def labelled(refs, thresholds) -> list[Reference]:
    """References ``r0, r1, ...`` (the label says the index)."""
    return [Reference(f"r{k}", r, t) for k, (r, t) in enumerate(zip(refs, thresholds, strict=True))]


CLEAN_REFS = [(1, 2, 3, 4), (5, 6, 7), (8, 9, 10, 11, 12)]


def clean_references(threshold: float = 0.05) -> list[Reference]:
    return [Reference(f"m{k}", syms, threshold) for k, syms in enumerate(CLEAN_REFS)]


# -- behaviour ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("mode", ["spotting", "sequential"])
def test_exact_copies_are_found_with_score_zero(seed: int, mode: str) -> None:
    rng = np.random.default_rng(seed)
    x, truth = embed(rng, CLEAN_REFS)
    symbols = make_symbols(x)
    dets = spot(symbols, clean_references(), mode=mode, timeout_frames=1000, fps=FPS)
    assert [idx(d) for d in dets] == [(f"m{r}", s, e) for r, s, e in truth]
    for d, (_, s, e) in zip(dets, truth, strict=True):
        assert d.score == 0.0
        assert d.part == "lw"
        assert (d.start, d.end) == (symbols[s].start, symbols[e].end)
        assert (d.start_frame, d.end_frame) == (symbols[s].start_frame, symbols[e].end_frame)
        assert d.decided_at >= symbols[e].decided_frame / FPS


def test_stretched_copy_spans_every_repeated_primitive() -> None:
    # a slow performer: each primitive split into two segments of the same symbol
    x = [20, 21, 1, 1, 2, 3, 3, 4, 4, 22, 23]
    dets = spot(make_symbols(x), clean_references(), timeout_frames=1000)
    assert [(idx(d), d.score) for d in dets] == [(("m0", 2, 8), 0.0)]


@pytest.mark.parametrize("seed", range(3))
def test_stream_without_reference_content_gives_nothing(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    refs = [(1, 2, 3, 4, 5), (3, 1, 4, 2, 5), (5, 4, 3, 2, 1)]
    x = rng.integers(1, 6, 400).tolist()  # the references' own alphabet, but shuffled
    # thresholds from training scores: own copies score 0, random material scores high
    best_other = CdpState(refs).run(x)[0].min(axis=0)
    thresholds = [calibrate_threshold([0.0], [b]) for b in best_other]
    assert all(0.05 <= t < b for t, b in zip(thresholds, best_other, strict=True))
    references = labelled(refs, thresholds)
    assert spot(make_symbols(x), references, timeout_frames=1000) == []
    # the thresholds are what rejects: accepting every score finds plenty
    loose = [Reference(r.label, r.symbols, 1.0) for r in references]
    assert len(spot(make_symbols(x), loose, timeout_frames=1000)) > 20


def test_prefix_references_resolve_to_the_better_match() -> None:
    refs = [Reference("AB", (1, 2), 0.4), Reference("ABC", (1, 2, 3), 0.4)]
    x = [20, 1, 2, 3, 21, 22, 1, 2, 23, 24, 25, 1, 2, 4, 26]
    for horizon in (1, 2, 3):
        dets = spot(make_symbols(x), refs, horizon=horizon, timeout_frames=1000)
        # exact ABC beats the exact AB inside it (equal score, longer match); where the
        # third symbol is wrong the exact AB beats ABC's inexact match
        assert [(idx(d), d.score) for d in dets] == [
            (("ABC", 1, 3), 0.0),
            (("AB", 6, 7), 0.0),
            (("AB", 11, 12), 0.0),
        ]


def test_overlapping_references_better_score_wins() -> None:
    refs = [Reference("long", (1, 2, 3, 4, 5, 6), 0.3), Reference("mid", (3, 4, 5), 0.3)]
    x = [20, 1, 2, 3, 4, 5, 9, 21, 22]  # "long" with its last symbol wrong, "mid" exact
    dets = spot(make_symbols(x), refs, horizon=3, timeout_frames=1000)
    assert [(idx(d), d.score) for d in dets] == [(("mid", 3, 5), 0.0)]
    x = [20, 1, 2, 3, 4, 5, 6, 21, 22]  # both exact: the longer match wins the tie
    dets = spot(make_symbols(x), refs, horizon=3, timeout_frames=1000)
    assert [(idx(d), d.score) for d in dets] == [(("long", 1, 6), 0.0)]


def test_a_candidate_must_beat_every_pending_one_it_overlaps() -> None:
    refs = [
        Reference("R1", (1, 2), 0.5),
        Reference("R2", (5, 6), 0.5),
        Reference("R3", (1, 2, 5, 6), 0.3),
    ]
    # R3 (score 0.25) spans both the exact R1 and R2's inexact match (0.333): it beats R2
    # but not R1, so it may not replace either
    x = [1, 2, 5, 7, 20, 21]
    dets = spot(make_symbols(x), refs, horizon=5, timeout_frames=1000)
    assert [(idx(d), d.score) for d in dets] == [
        (("R1", 0, 1), 0.0),
        (("R2", 2, 2), pytest.approx(1 / 3)),
    ]


@pytest.mark.parametrize("horizon", [1, 2, 3, 5])
def test_no_repeated_firing_across_a_long_exact_match(horizon: int) -> None:
    long = tuple(range(1, 11))
    refs = [Reference("long", long, 0.4)]
    # a generous threshold: without suppression the tail (last primitive repeated, then
    # the reference's own end again) would fire over and over
    x = [20, 21, *long, 10, 10, 10, 9, 10, 22, 23, 24]
    dets = spot(make_symbols(x), refs, horizon=horizon, timeout_frames=1000)
    assert len(dets) == 1
    assert dets[0].label == "long" and dets[0].score == 0.0
    assert idx(dets[0])[1] == 2
    # a genuine repetition is two events
    x2 = [20, *long, *long, 21]
    dets = spot(make_symbols(x2), refs, horizon=horizon, timeout_frames=1000)
    assert [idx(d) for d in dets] == [("long", 1, 10), ("long", 11, 20)]


def test_timeout_confirms_the_last_motion_when_the_stream_stops() -> None:
    symbols = make_symbols([20, 21, 1, 2, 3, 4])  # the motion ends the stream
    timeout = 40
    spotter = Spotter("lw", clean_references(), horizon=2, timeout_frames=timeout)
    times = frame_times(symbols, extra=200)
    got: list[tuple[int, Detection]] = []
    deadlines = []
    k = 0
    for f, t in enumerate(times):  # every frame ticked, symbols fed at their frame
        got += [(f, d) for d in spotter.tick(f, float(t))]
        while k < len(symbols) and symbols[k].decided_frame == f:
            got += [(f, d) for d in spotter.update(symbols[k])]
            deadlines.append(spotter.next_deadline)
            k += 1
    due = symbols[-1].decided_frame + timeout
    assert deadlines == [None] * 5 + [due]  # a candidate exists only after the last symbol
    assert [(f, idx(d)) for f, d in got] == [(due, ("m0", 2, 5))]
    assert got[0][1].decided_at == times[due]
    assert spotter.next_deadline is None  # nothing left pending
    assert spotter.flush() == []


def test_a_rest_longer_than_the_timeout_confirms_before_it_is_matched() -> None:
    refs = [Reference("m0", (1, 2, 3, 4), 0.05), Reference("m0+rest", (1, 2, 3, 4, 7), 0.05)]
    x = [20, 1, 2, 3, 4, 7, 21]
    short = make_symbols(x, rest={5}, lengths=[PER] * 5 + [30, PER])
    long = make_symbols(x, rest={5}, lengths=[PER] * 5 + [300, PER])
    # a short rest is an ordinary symbol: the reference that ends with it wins
    assert [idx(d)[0] for d in spot(short, refs, timeout_frames=100, fps=FPS)] == ["m0+rest"]
    # a long one: the performer stopped, the motion is confirmed when the time-out passes
    spotter = Spotter("lw", refs, timeout_frames=100, fps=FPS)
    out = [spotter.update(s) for s in long]
    assert [len(o) for o in out] == [0, 0, 0, 0, 0, 1, 0]
    (det,) = out[5]
    assert idx(det) == ("m0", 1, 4)
    assert det.decided_at == pytest.approx((long[4].decided_frame + 100) / FPS)
    assert spotter.flush() == []


def test_sequential_mode_reproduces_the_paper_example() -> None:
    # Figure 4: X = AB; CDP picks A (the first pattern), restarts after it, then picks B
    refs = [Reference("A", (1, 2, 3), 1.0), Reference("B", (4, 5, 6, 7), 1.0)]
    x = [1, 2, 3, 4, 5, 6, 7]
    for horizon in (1, 2, 3):
        dets = spot(make_symbols(x), refs, mode="sequential", horizon=horizon, timeout_frames=1000)
        assert [(idx(d), d.score) for d in dets] == [(("A", 0, 2), 0.0), (("B", 3, 6), 0.0)]


def test_sequential_mode_lets_a_better_later_match_win_unlike_spotting() -> None:
    # A matched with an error, then an exact B that does not overlap it
    refs = [Reference("A", (1, 2, 3), 0.4), Reference("B", (5,), 0.3)]
    x = [1, 2, 9, 5]
    spotting = spot(make_symbols(x), refs, timeout_frames=1000)
    sequential = spot(make_symbols(x), refs, mode="sequential", timeout_frames=1000)
    assert [idx(d)[0] for d in spotting] == ["A", "B"]
    assert [idx(d)[0] for d in sequential] == ["B"]  # the paper's weakness


@pytest.mark.parametrize("seed", range(3))
def test_horizon_and_timeout_change_latency_not_events(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    x, truth = embed(rng, CLEAN_REFS, n_filler=40)
    symbols = make_symbols(x)
    expected = [(f"m{r}", s, e) for r, s, e in truth]
    times = frame_times(symbols, extra=2000)
    latency = {}
    for horizon in (1, 2, 4):
        for timeout in (5, 25, 1000):
            dets = spot(
                symbols,
                clean_references(),
                horizon=horizon,
                timeout_frames=timeout,
                frame_times=times,
            )
            assert [idx(d) for d in dets] == expected
            latency[horizon, timeout] = np.array([d.decided_at - d.end for d in dets])
    for timeout in (5, 25, 1000):
        assert np.all(latency[1, timeout] <= latency[2, timeout])
        assert np.all(latency[2, timeout] <= latency[4, timeout])
    assert latency[4, 5].mean() < latency[4, 1000].mean()  # a short time-out is faster


# -- streaming equals batch, and the stage contract ----------------------------------------


def run_with_ticks(spotter: Spotter, symbols, times, tick_frames) -> list[Detection]:
    out: list[Detection] = []
    k = 0
    for f in range(len(times)):
        if f in tick_frames:
            out += spotter.tick(f, float(times[f]))
        while k < len(symbols) and symbols[k].decided_frame == f:
            out += spotter.update(symbols[k])
            k += 1
    return out + spotter.flush()


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("mode", ["spotting", "sequential"])
def test_streaming_equals_batch(seed: int, mode: str) -> None:
    rng = np.random.default_rng(300 + seed)
    x = rng.integers(1, 6, 120).tolist()
    refs = [Reference(f"r{k}", tuple(rng.integers(1, 6, 4).tolist()), 0.35) for k in range(4)]
    lengths = rng.integers(3, 40, len(x)).tolist()  # irregular segments: time-outs fire
    symbols = make_symbols(x, lengths=lengths, rest=set(rng.choice(len(x), 10).tolist()))
    times = frame_times(symbols, extra=100)
    opts = dict(mode=mode, horizon=2, timeout_frames=25, fps=FPS)
    batch = spot(symbols, refs, frame_times=times, **opts)
    assert batch  # something to compare
    every = run_with_ticks(Spotter("lw", refs, **opts), symbols, times, set(range(len(times))))
    assert every == batch
    # ticks at random frames (and the last), or none at all: the same detections, decided
    # at the same frames (times interpolated or extrapolated with fps instead of ticked);
    # the stream ends at the last frame known, so without ticks at the last symbol
    sparse = {*rng.choice(len(times), len(times) // 7).tolist(), len(times) - 1}
    at_last_symbol = spot(symbols, refs, frame_times=frame_times(symbols), **opts)
    for got, want in (
        (run_with_ticks(Spotter("lw", refs, **opts), symbols, times, sparse), batch),
        (spot(symbols, refs, **opts), at_last_symbol),
    ):
        assert core(got) == core(want)
        np.testing.assert_allclose([d.decided_at for d in got], [d.decided_at for d in want])


def contract_stream(seed: int = 7):
    rng = np.random.default_rng(seed)
    x, _ = embed(rng, CLEAN_REFS, n_filler=50, copies=3)
    x = [s if rng.random() > 0.1 else int(rng.integers(1, 13)) for s in x]  # some errors
    refs = [Reference(f"m{k}", r, 0.3) for k, r in enumerate(CLEAN_REFS)]
    return make_symbols(x), refs


def test_reset_behaves_like_new_and_second_flush_is_empty() -> None:
    symbols, refs = contract_stream()
    fresh = Spotter("lw", refs, timeout_frames=30)
    expected = [d for s in symbols for d in fresh.update(s)] + fresh.flush()
    assert expected
    assert fresh.flush() == []
    assert fresh.tick(10_000, 100.0) == []
    with pytest.raises(InputError, match="reset"):
        fresh.update(symbols[0])
    used = Spotter("lw", refs, timeout_frames=30)
    for s in symbols[:40]:
        used.update(s)
    used.reset()
    assert used.n_symbols == 0 and used.n_buffered == 0 and used.candidates == ()
    again = [d for s in symbols for d in used.update(s)] + used.flush()
    assert again == expected


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copy_mid_stream_continues_identically(how: str) -> None:
    symbols, refs = contract_stream(8)
    times = frame_times(symbols, extra=50)
    spotter = Spotter("lw", refs, timeout_frames=12, fps=FPS)
    half = len(symbols) // 2
    for s in symbols[:half]:
        spotter.update(s)
    twin = copy.deepcopy(spotter) if how == "deepcopy" else pickle.loads(pickle.dumps(spotter))
    assert repr(twin) == repr(spotter)
    rest_frames = range(symbols[half].decided_frame, len(times))
    outs = []
    for sp in (spotter, twin):
        out = run_with_ticks(sp, symbols[half:], times, set(rest_frames[::3]))
        outs.append(out)
    assert outs[0] == outs[1]
    assert outs[0]


def test_buffer_stays_bounded_on_a_long_stream() -> None:
    rng = np.random.default_rng(9)
    x, _ = embed(rng, CLEAN_REFS, n_filler=3000, copies=20)
    refs = clean_references(0.3)
    spotter = Spotter("lw", refs, horizon=3, timeout_frames=1000)
    peak = 0
    n = 0
    for s in make_symbols(x):
        n += len(spotter.update(s))
        peak = max(peak, spotter.n_buffered)
    n += len(spotter.flush())
    assert n >= 60
    assert peak <= 2 * max(len(r) for r in CLEAN_REFS) + 3


def test_candidates_are_provisional() -> None:
    spotter = Spotter("lw", clean_references(), horizon=3, timeout_frames=1000)
    for s in make_symbols([20, 1, 2, 3, 4, 21]):
        assert spotter.update(s) == []
    (cand,) = spotter.candidates
    assert (cand.label, cand.score, cand.start_frame, cand.end_frame) == ("m0", 0.0, 10, 50)
    assert [d.label for d in spotter.flush()] == ["m0"]


# -- properties against the plain reference ------------------------------------------------


@st.composite
def cases(draw):
    alphabet = draw(st.integers(2, 5))
    sym = st.integers(0, alphabet - 1)
    x = draw(st.lists(sym, max_size=40))
    refs = draw(st.lists(st.lists(sym, min_size=1, max_size=5), min_size=1, max_size=4))
    thresholds = draw(
        st.lists(
            st.sampled_from([0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 1.0]),
            min_size=len(refs),
            max_size=len(refs),
        )
    )
    mode = draw(st.sampled_from(["spotting", "sequential"]))
    horizon = draw(st.integers(1, 4))
    min_len = draw(st.integers(1, 3))
    return x, refs, thresholds, mode, horizon, min_len


@settings(max_examples=250, deadline=None)
@given(cases())
def test_matches_plain_reference_and_never_overlaps(case) -> None:
    x, refs, thresholds, mode, horizon, min_len = case
    references = labelled(refs, thresholds)
    dets = spot(
        make_symbols(x),
        references,
        mode=mode,
        horizon=horizon,
        min_len=min_len,
        timeout_frames=10**6,
        part="lw",
    )
    expected = naive_spotter.naive_spot(
        x, refs, thresholds, mode=mode, horizon=horizon, min_len=min_len
    )
    got = [(int(d.label[1:]), *idx(d)[1:], d.score) for d in dets]
    assert got == expected
    for d in dets:
        assert d.score <= thresholds[int(d.label[1:])]
        assert idx(d)[2] - idx(d)[1] + 1 >= min_len
    spans = [idx(d)[1:] for d in dets]
    assert all(e1 < s2 for (_, e1), (s2, _) in itertools.pairwise(spans))  # ordered, disjoint


@settings(max_examples=60, deadline=None)
@given(cases(), st.integers(1, 30))
def test_timeouts_never_make_spotting_detections_overlap(case, timeout) -> None:
    x, refs, thresholds, _, horizon, _ = case
    references = labelled(refs, thresholds)
    if not x:
        return
    lengths = [PER + (7 * k) % 23 for k in range(len(x))]
    symbols = make_symbols(x, lengths=lengths)
    dets = spot(
        symbols,
        references,
        horizon=horizon,
        timeout_frames=timeout,
        frame_times=frame_times(symbols),
    )
    for d in dets:
        assert d.score <= thresholds[int(d.label[1:])]
    assert all(a.end_frame <= b.start_frame for a, b in itertools.pairwise(dets))


# -- options and inputs --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"references": []}, "references must hold at least 1"),
        ({"references": [("a", (1,), 0.1)]}, r"references\[0\] must be a Reference"),
        ({"mode": "greedy"}, "mode must be one of .*got 'greedy'"),
        ({"horizon": 0}, "horizon must be an int >= 1, got 0"),
        ({"horizon": 1.5}, "horizon must be an int >= 1, got 1.5"),
        ({"timeout_frames": 0}, "timeout_frames must be an int >= 1, got 0"),
        ({"min_len": -1}, "min_len must be an int >= 1, got -1"),
        ({"fps": 0.0}, "fps must be a number > 0"),
        ({"part": ""}, "part must be a non-empty string"),
    ],
)
def test_bad_options_raise_config_error(kwargs, match) -> None:
    args = {"part": "lw", "references": clean_references(), "timeout_frames": 10, **kwargs}
    with pytest.raises(ConfigError, match=match):
        Spotter(args.pop("part"), args.pop("references"), **args)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("a", (1, 2), -0.1), "threshold must be a score in .*got -0.1"),
        (("a", (1, 2), 1.5), "threshold must be a score in .*got 1.5"),
        (("a", (1, 2), math.nan), "threshold must be a score"),
        (("a", (), 0.1), "at least 1 symbol"),
        (("a", (1, 2.5), 0.1), "symbols must be ints, got 2.5"),
        (("", (1,), 0.1), "label must be a non-empty string"),
    ],
)
def test_bad_references_raise_config_error(args, match) -> None:
    with pytest.raises(ConfigError, match=match):
        Reference(*args)


def test_reference_coerces_symbols_to_a_tuple_of_ints() -> None:
    ref = Reference("a", np.array([3, 1, 2]), 0)
    assert ref.symbols == (3, 1, 2) and type(ref.symbols[0]) is int
    assert ref.threshold == 0.0 and isinstance(ref.threshold, float)
    assert pickle.loads(pickle.dumps(ref)) == ref


def test_bad_inputs_raise_input_error() -> None:
    spotter = Spotter("lw", clean_references(), timeout_frames=10)
    with pytest.raises(InputError, match="part 'lw' was fed a symbol of part 'rw'"):
        spotter.update(make_symbols([1], part="rw")[0])
    a, b = make_symbols([1, 2])
    spotter.update(b)
    with pytest.raises(InputError, match="time order"):
        spotter.update(a)
    spotter.tick(50, 0.5)
    with pytest.raises(InputError, match="must not go back"):
        spotter.tick(49, 0.49)


def test_calibrate_threshold() -> None:
    # half way between the worst own score and the best other score
    assert calibrate_threshold([0.0, 0.1], [0.3, 0.6]) == pytest.approx(0.2)
    assert calibrate_threshold([0.0, 0.1], [0.3], position=0.25) == pytest.approx(0.15)
    # floor and ceiling, in score units
    assert calibrate_threshold([0.0], [0.02]) == 0.05
    assert calibrate_threshold([0.0], [0.04], floor=0.0) == pytest.approx(0.02)
    assert calibrate_threshold([0.7], [0.9]) == 0.5
    assert calibrate_threshold([0.0], [math.inf]) == 0.5  # inf (no match) counts as 1
    # no other scores: half way to the ceiling
    assert calibrate_threshold([0.1]) == pytest.approx(0.3)
    # overlapping groups: still between them
    assert calibrate_threshold([0.0, 0.3], [0.1]) == pytest.approx(0.2)
    # quantiles ignore outliers
    own = [0.0] * 19 + [0.45]
    assert calibrate_threshold(own, [0.4], own_quantile=0.9) == pytest.approx(0.2)
    for bad, match in [
        ({"own_scores": []}, "own_scores must hold at least one"),
        ({"own_scores": [math.nan]}, "own_scores must be scores"),
        ({"other_scores": [-1.0]}, "other_scores must be scores"),
        ({"floor": 0.6}, r"floor \(0.6\) must not exceed ceiling"),
        ({"ceiling": 2.0}, r"ceiling must be a number in \[0, 1\]"),
        ({"own_quantile": 1.5}, "own_quantile must be a quantile"),
    ]:
        kwargs = {"own_scores": [0.0], "other_scores": [0.5], **bad}
        with pytest.raises(ConfigError, match=match):
            calibrate_threshold(kwargs.pop("own_scores"), kwargs.pop("other_scores"), **kwargs)
