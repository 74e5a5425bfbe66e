"""The segment decoder: its kernel against the plain table (``naive_onepass``), and the
decoder's decisions on streams of known motions."""

from __future__ import annotations

import numpy as np
import pytest
from naive_body_cdp import as_stored
from naive_onepass import best_segments, onepass_table

from streamrec.errors import ConfigError, InputError
from streamrec.events import Cancel, Candidate, Detection
from streamrec.kernels.onepass import decode_rows, decode_step, onepass_step
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.decoder import SegmentDecoder
from streamrec.spotting.body.spotter import BodyReference


def run_kernel(x, refs, fill, segment, hold, skip, stretch):
    cdp = PoseCdp(refs)
    n_refs = len(refs)
    G = np.full((len(cdp.counts), n_refs), np.inf)
    S = np.zeros((len(cdp.counts), n_refs), dtype=np.int64)
    du = np.zeros(cdp.n_states)
    exits = np.zeros(n_refs)
    starts = np.zeros(n_refs, dtype=np.int64)
    out = np.zeros(7)
    B = [0.0]
    rows, choice = [], []
    for t in range(len(x)):
        cdp.distances(np.ascontiguousarray(x[t]), du)
        onepass_step(du, cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths,
                     np.ones(n_refs), G, S, B[-1], t, fill[t], segment, hold, skip, stretch,
                     exits, starts, out)  # fmt: skip
        B.append(out[0])
        rows.append([(float(c), int(s)) for c, s in zip(exits, starts, strict=True)])
        choice.append((int(out[1]), int(out[2]) if out[1] >= 0 else t))
        # the least cell: no finite cell has less
        finite = G[np.isfinite(G)]
        assert out[3] == (finite.min() if finite.size else np.inf)
    return B, rows, choice


@pytest.mark.parametrize("seed", range(12))
def test_onepass_kernel_matches_the_plain_table(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dims = int(rng.integers(1, 6))
    refs = [rng.normal(size=(int(rng.integers(1, 10)), dims)) for _ in range(rng.integers(1, 6))]
    refs = as_stored(refs)
    x = rng.normal(size=(int(rng.integers(1, 70)), dims))
    fill = rng.uniform(0.2, 2.0, size=len(x))
    fill[rng.random(len(x)) < 0.3] = 0.01  # still steps
    segment, hold, skip = (
        float(rng.uniform(0, 3)),
        float(rng.uniform(0, 0.5)),
        float(rng.uniform(0, 0.5)),
    )
    stretch = float(rng.choice([1.0, 1.5, 2.0, 3.0]))
    B, rows, choice = run_kernel(x, refs, fill, segment, hold, skip, stretch)
    B0, rows0, choice0 = onepass_table(x, refs, fill, segment, hold, skip, stretch)
    np.testing.assert_allclose(B, B0, rtol=1e-9, atol=1e-9)
    assert choice == choice0
    for got, want in zip(rows, rows0, strict=True):
        for (c, s), (c0, s0) in zip(got, want, strict=True):
            assert (c == np.inf) == (c0 == np.inf)
            if c0 < np.inf:
                assert c == pytest.approx(c0, rel=1e-9, abs=1e-9) and s == s0
    assert best_segments(choice) == best_segments(choice0)


def test_the_fused_step_is_the_distances_then_the_step() -> None:
    rng = np.random.default_rng(7)
    refs = [rng.normal(size=(int(rng.integers(1, 9)), 4)) for _ in range(5)]
    cdp = PoseCdp(refs)
    shape = (len(cdp.counts), len(refs))
    state = [np.full(shape, np.inf), np.zeros(shape, dtype=np.int64)]
    fused = [np.full(shape, np.inf), np.zeros(shape, dtype=np.int64)]
    split = [np.full(shape, np.inf), np.zeros(shape, dtype=np.int64)]
    du, du2, du3 = np.zeros(cdp.n_states), np.zeros(cdp.n_states), np.zeros(cdp.n_states)
    w = rng.uniform(0.5, 2.0, size=len(refs))
    out, out2, out3 = np.zeros(7), np.zeros(7), np.zeros(7)
    b = b2 = b3 = 0.0
    halves = {at: [np.full(shape, np.inf), np.zeros(shape, dtype=np.int64)]
              for at in range(1, len(cdp.counts) + 1)}  # fmt: skip
    bh = dict.fromkeys(halves, 0.0)
    outh = np.zeros(7)
    for t in range(40):
        x = np.ascontiguousarray(rng.normal(size=4))
        cdp.distances(x, du)
        onepass_step(du, cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths, w, *state, b, t,
                     0.7, 1.0, 0.1, 0.1, 2.0, np.zeros(5), np.zeros(5, np.int64), out)  # fmt: skip
        decode_step(cdp.row_poses, cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths, w,
                    *fused, x, du2, b2, t, 0.7, 1.0, 0.1, 0.1, 2.0, out2)  # fmt: skip
        assert np.array_equal(out, out2) and np.array_equal(state[0], fused[0])
        # the same step in two calls, as the pose method spreads it: distances, then rows
        cdp.distances(x, du3)
        decode_rows(du3, cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths, w, *split,
                    b3, t, 0.7, 1.0, 0.1, 0.1, 2.0, out3)  # fmt: skip
        assert np.array_equal(out, out3) and np.array_equal(state[0], split[0])
        # and the rows in two halves, the upper ones first (every split row)
        for at in range(1, len(cdp.counts) + 1):
            g, s_ = halves[at]
            args = (cdp.counts, cdp.offsets, cdp.rank, cdp.row_lengths, w, g, s_, bh[at], t,
                    0.7, 1.0, 0.1, 0.1, 2.0, outh)  # fmt: skip
            decode_rows(du3, *args, at, True)
            decode_rows(du3, *args, at, False)
            assert np.array_equal(out, outh) and np.array_equal(state[0], g), at
            bh[at] = outh[0]
        b, b2, b3 = out[0], out2[0], out3[0]


# -- the decoder ------------------------------------------------------------------------


def motions(rng: np.random.Generator, dims: int = 6) -> dict[str, np.ndarray]:
    """Three distinct smooth motions of 8-14 steps."""
    out = {}
    for name, n in (("a", 10), ("b", 14), ("c", 8)):
        t = np.linspace(0, 1, n)[:, None]
        freq = rng.uniform(0.5, 2.0, size=dims)
        phase = rng.uniform(0, 6.3, size=dims)
        out[name] = np.sin(2 * np.pi * freq * t + phase)
    return out


def decoder(refs: dict[str, np.ndarray], **kw) -> SegmentDecoder:
    references = [BodyReference(k, v, 0.3, source=k) for k, v in refs.items()]
    options = {"step_s": 0.1, "filler": 0.6, "rest": 0.01, "segment": 1.0, "hold": 0.05,
               "skip": 0.05, "confirm": 3, "tolerance": 2, **kw}  # fmt: skip
    return SegmentDecoder(references, PoseCdp([r.states for r in references]), **options)


Truth = list[tuple[str, int, int]]


def stream(refs: dict[str, np.ndarray], order: list[str], rng: np.random.Generator,
           gap: int = 0, noise: float = 0.05) -> tuple[np.ndarray, Truth]:  # fmt: skip
    """The motions in ``order`` back to back (``gap`` filler steps of random movement
    between them), with noise; the truth as (label, first step, last step)."""
    dims = next(iter(refs.values())).shape[1]
    pieces, truth, t = [], [], 0
    for name in order:
        if gap:
            pieces.append(rng.normal(scale=2.0, size=(gap, dims)))
            t += gap
        m = refs[name]
        pieces.append(m + rng.normal(scale=noise, size=m.shape))
        truth.append((name, t, t + len(m) - 1))
        t += len(m)
    return np.concatenate(pieces), truth


def feed(dec: SegmentDecoder, x: np.ndarray) -> list:
    out = []
    for t, v in enumerate(x):
        out += dec.update(v, 0.1 * t)
    return out + dec.flush(0.1 * len(x))


@pytest.mark.parametrize("gap", [0, 6])
def test_motions_back_to_back_or_with_filler_between_are_found_with_their_spans(gap: int) -> None:
    rng = np.random.default_rng(1)
    refs = motions(rng)
    order = ["a", "b", "c", "b", "a", "c", "c"]
    x, truth = stream(refs, order, rng, gap=gap)
    got = [e for e in feed(decoder(refs), x) if isinstance(e, Detection)]
    assert [d.label for d in got] == order
    for d, (_, s, e) in zip(got, truth, strict=True):
        assert abs(d.start - 0.1 * s) <= 0.1 + 1e-9 and abs(d.end - 0.1 * e) <= 0.1 + 1e-9
        # decided a few steps after its end, without waiting for a pause
        assert d.decided_at - d.end <= 0.1 * (3 + 2 + 1) + 1e-9


def test_streaming_equals_one_call_and_reset_equals_new() -> None:
    rng = np.random.default_rng(2)
    refs = motions(rng)
    x, _ = stream(refs, ["b", "a", "c", "a"], rng, gap=3)
    dec = decoder(refs, candidates=True)
    first = feed(dec, x)
    dec.reset()
    assert feed(dec, x) == first
    assert feed(decoder(refs, candidates=True), x) == first


def test_untaught_movement_is_filler() -> None:
    rng = np.random.default_rng(3)
    refs = motions(rng)
    x = rng.normal(scale=2.0, size=(80, 6))
    assert [e for e in feed(decoder(refs), x) if isinstance(e, Detection)] == []


def test_candidates_end_in_their_motion_or_a_cancel() -> None:
    rng = np.random.default_rng(4)
    refs = motions(rng)
    x, _ = stream(refs, ["b", "a", "b", "c"], rng, gap=4)
    events = feed(decoder(refs, candidates=True), x)
    open_: list[Candidate] = []
    for e in events:
        if isinstance(e, Candidate):
            assert not open_, "one candidate at a time"
            open_.append(e)
        elif isinstance(e, Cancel | Detection) and open_:
            c = open_[0]
            if isinstance(e, Cancel) or (e.label == c.label and e.end >= c.start):
                open_.clear()
    assert not open_
    assert any(isinstance(e, Candidate) for e in events)


def test_bad_options_and_input_are_refused() -> None:
    rng = np.random.default_rng(5)
    refs = motions(rng)
    with pytest.raises(ConfigError, match="filler cost"):
        decoder(refs, filler=-1.0)
    with pytest.raises(ConfigError, match="stretch"):
        decoder(refs, stretch=0.5)
    dec = decoder(refs)
    with pytest.raises(InputError, match="shape"):
        dec.update(np.zeros(3), 0.0)
    with pytest.raises(InputError, match="NaN"):
        dec.update(np.full(6, np.nan), 0.0)


def test_a_run_of_repetitions_is_one_event_that_counts_them() -> None:
    """A label taught as a run (``runs``): its repetitions back to back are one event,
    ``repetitions`` of them (in the JSON too); another label's motions stay one each."""
    rng = np.random.default_rng(4)
    refs = motions(rng)
    order = ["b", "a", "a", "a", "c", "a", "a", "b"]
    x, truth = stream(refs, order, rng)
    got = [e for e in feed(decoder(refs, runs=("a",)), x) if isinstance(e, Detection)]
    assert [(d.label, d.repetitions) for d in got] == [
        ("b", 1), ("a", 3), ("c", 1), ("a", 2), ("b", 1)
    ]  # fmt: skip
    run = got[1]
    assert abs(run.start - 0.1 * truth[1][1]) <= 0.1 + 1e-9
    assert abs(run.end - 0.1 * truth[3][2]) <= 0.1 + 1e-9
    assert run.to_json()["repetitions"] == 3 and "repetitions" not in got[0].to_json()


def test_span_offsets_never_turn_a_short_segment_inside_out() -> None:
    """The fit of a few short takes can find a start offset larger than the span is long
    and a negative end one: the ends then meet in the middle (a Detection cannot end
    before it starts, and training stopped there)."""
    from streamrec.spotting.body.decoder import shifted_span

    assert shifted_span(1.0, 2.0, (0.1, -0.2)) == (1.1, 1.8)
    assert shifted_span(1.0, 1.2, (0.3, -0.3)) == pytest.approx((1.1, 1.1))
