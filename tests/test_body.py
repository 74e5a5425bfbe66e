"""The whole-body spotter: kernel against the plain reference, body states, decisions."""

from __future__ import annotations

import math

import naive_body_cdp
import numpy as np
import pytest

from streamrec.errors import ConfigError
from streamrec.events import Symbol
from streamrec.kernels import breakpoints as kb
from streamrec.kernels.body_cdp import least_ratio
from streamrec.spotting.body.cdp import BodyCdp, pack_states
from streamrec.spotting.body.matches import Match as Candidate
from streamrec.spotting.body.matches import covers_better
from streamrec.spotting.body.spotter import BodyReference, BodySpotter
from streamrec.stages.body_states import BodyStates, body_states


def random_tables(rng: np.random.Generator, parts: int, k: int) -> tuple[np.ndarray, int]:
    """Symmetric tables over symbols 0..k-1 plus the rest symbol k."""
    t = rng.uniform(0.0, 1.0, (parts, k + 1, k + 1))
    t = np.minimum(1.0, (t + t.transpose(0, 2, 1)) / 2)
    t[:, np.arange(k + 1), np.arange(k + 1)] = 0.0
    return t, k


def random_states(rng, n: int, parts: int, k: int) -> np.ndarray:
    x = rng.integers(0, k + 1, (n, parts))
    x[rng.random((n, parts)) < 0.4] = k  # plenty of rest
    return x


@pytest.mark.parametrize("seed", range(30))
def test_kernel_equals_plain_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    parts, k = int(rng.integers(1, 5)), int(rng.integers(1, 5))
    tables, rest = random_tables(rng, parts, k)
    refs = [random_states(rng, int(rng.integers(1, 7)), parts, k) for _ in range(3)]
    refs.append(refs[0][: max(1, len(refs[0]) // 2)])  # shared states across references
    x = random_states(rng, int(rng.integers(0, 30)), parts, k)
    rests = [rest] * parts
    scores, starts = BodyCdp(refs, tables, np.array(rests)).run(x)
    for r, ref in enumerate(refs):
        expected = naive_body_cdp.body_cdp_scores(x.tolist(), ref.tolist(), tables, rests)
        for t, (a, s) in enumerate(expected):
            if math.isinf(a):
                assert math.isinf(scores[t, r])
            else:
                assert scores[t, r] == a  # the same sums in the same order: bit for bit
            assert starts[t, r] == s


def test_local_distance_ignores_parts_resting_in_both() -> None:
    tables = np.ones((3, 3, 3))
    tables[:, np.arange(3), np.arange(3)] = 0.0
    rest = [2, 2, 2]
    # one part moves the same way, two rest in both: a perfect match
    assert naive_body_cdp.local_distance([0, 2, 2], [0, 2, 2], tables, rest) == 0.0
    # one arm moving where the reference rests counts fully, not diluted by idle parts
    assert naive_body_cdp.local_distance([0, 2, 2], [2, 2, 2], tables, rest) == 1.0
    x = np.array([[0, 2, 2]] * 4)
    ref = np.array([[0, 2, 2]] * 4)
    scores, _ = BodyCdp([ref], tables, np.array(rest)).run(x)
    assert scores[-1, 0] == 0.0


@pytest.mark.parametrize("seed", range(15))
def test_partial_starts_equal_plain_reference(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    parts, k = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    tables, rest = random_tables(rng, parts, k)
    refs = [random_states(rng, int(rng.integers(1, 8)), parts, k) for _ in range(3)]
    x = random_states(rng, int(rng.integers(1, 25)), parts, k)
    inv = 1.0 / rng.uniform(0.2, 0.8, len(refs))
    cdp = BodyCdp(refs, tables, np.array([rest] * parts))
    got = []
    for row in x:
        cdp.step(row)
        got.append(cdp.partial_starts(inv).tolist())
    for r, ref in enumerate(refs):
        expected = naive_body_cdp.partial_starts(
            x.tolist(), ref.tolist(), tables, [rest] * parts, float(inv[r])
        )
        assert [g[r] for g in got] == expected


def test_least_ratio_matches_numpy_argmin() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        scores = rng.uniform(0.0, 1.0, int(rng.integers(1, 20)))
        scores[rng.random(scores.size) < 0.3] = np.inf
        inv = 1.0 / rng.uniform(0.1, 1.0, scores.size)
        r, q = least_ratio(scores, inv)
        assert r == int(np.argmin(scores * inv)) and q == float(np.min(scores * inv))
    assert least_ratio(np.array([np.inf, np.inf]), np.ones(2)) == (0, np.inf)
    assert least_ratio(np.array([0.7, 0.5, 0.5]), np.ones(3)) == (1, 0.5)  # tie: lowest r


def test_cover_cost_and_its_tie_rule() -> None:
    short, long = Candidate(0.2, 0, 0, 3), Candidate(0.5, 1, 0, 9)  # 4 and 10 steps
    # union 10 steps: short costs 0.2*4 + 6 = 6.8, long 0.5*10 = 5.0
    assert covers_better(long, short) and not covers_better(short, long)
    a, b = Candidate(0.5, 0, 0, 3), Candidate(0.5, 1, 0, 3)  # same span, same q
    assert not covers_better(a, b) and not covers_better(b, a)  # tie, and _better ties too
    longer = Candidate(0.6, 1, 0, 4)  # union 5: 0.6*5 = 3.0 vs 0.5*4 + 1 = 3.0: tie
    assert not covers_better(longer, a)  # falls back to the lower q


def test_pack_states_stores_each_distinct_state_once() -> None:
    a = np.array([[0, 1], [0, 1], [1, 1]])
    b = np.array([[1, 1], [0, 1]])
    ustates, cell, lengths = pack_states([a, b])
    assert ustates.shape == (2, 2)
    assert lengths.tolist() == [3, 2]
    assert cell.tolist() == [[0, 0, 1], [1, 0, -1]]
    with pytest.raises(ConfigError):
        pack_states([])
    rng = np.random.default_rng(8)
    refs = [rng.integers(0, 3, (int(rng.integers(1, 9)), 4)) for _ in range(20)]
    ustates, cell, lengths = pack_states(refs)
    assert len({tuple(u) for u in ustates.tolist()}) == len(ustates)  # distinct
    for r, ref in enumerate(refs):
        assert np.array_equal(ustates[cell[r, : lengths[r]]], ref)
    with pytest.raises(ConfigError, match="outside"):
        BodyCdp([a], np.zeros((2, 1, 1)), np.array([0, 0]))
    with pytest.raises(ConfigError, match="one rest symbol per part"):
        BodyCdp([a], np.zeros((2, 2, 2)), np.array([1]))


def sym(part: str, s: int, start: float, end: float, *, rest=False, kind=0) -> Symbol:
    return Symbol(part, s, 0, 0, start, end, 0.0, rest, 0, kind)


def test_body_states_sample_the_segments_on_the_grid() -> None:
    symbols = [
        sym("a", 1, 0.0, 0.25),
        sym("a", 2, 0.25, 0.5, kind=kb.REST_ON),
        sym("a", 0, 0.5, 0.9, rest=True),
        sym("b", 3, 0.15, 0.9),
    ]
    x = body_states(symbols, ["a", "b"], {"a": 9, "b": 9}, 0.1, 0.0, 0.9)
    assert x[:, 0].tolist() == [1, 1, 1, 2, 2, 2, 9, 9, 9, 9]
    assert x[:, 1].tolist() == [9, 9, 3, 3, 3, 3, 3, 3, 3, 3]  # rest before its first segment


def test_a_resting_part_does_not_hold_the_others_up() -> None:
    states = BodyStates(["a", "b"], {"a": 9, "b": 9}, 0.1)
    states.start(0.0)
    symbols = [sym("a", 1, 0.0, 0.3, kind=kb.REST_ON), sym("b", 2, 0.0, 0.45)]  # a rests
    # from 0.3 on; it is known at rest up to 0.35: steps 0..3 are known
    rows = states.update(symbols, 0.35)
    assert [r.tolist() for r in rows] == [[1, 2], [1, 2], [1, 2], [1, 2]]
    assert states.waiting_for_segments() is False  # (step 4, at 0.4: b is known to 0.45)
    rows = states.update([], 0.8)  # b only known to 0.45
    assert [r.tolist() for r in rows] == [[9, 2]]
    assert states.waiting_for_segments() is True


def test_body_states_errors() -> None:
    with pytest.raises(ConfigError, match="step_s"):
        BodyStates(["a"], {"a": 0}, 0.0)
    with pytest.raises(ConfigError, match="rest symbol"):
        BodyStates(["a", "b"], {"a": 0}, 0.1)
    with pytest.raises(ConfigError, match="origin"):
        BodyStates(["a"], {"a": 0}, 0.1).step_time(0)


def spotter(refs, horizon=2, thresholds=None, hold=False, cover=False):
    tables = np.ones((1, 4, 4))
    tables[0, np.arange(4), np.arange(4)] = 0.0
    thresholds = thresholds or [0.3] * len(refs)
    body_refs = [
        BodyReference(f"m{i}", np.array(r)[:, None], th)
        for i, (r, th) in enumerate(zip(refs, thresholds, strict=True))
    ]
    return BodySpotter(
        body_refs, tables, np.array([3]), step_s=0.1, horizon=horizon, hold=hold, cover=cover
    )


def feed(sp, xs):
    out = []
    for k, x in enumerate(xs):
        out += sp.update(np.array([x]), decided_at=k * 0.1)
    return out + sp.flush(decided_at=len(xs) * 0.1)


def test_spotter_fires_once_per_motion_after_the_horizon() -> None:
    sp = spotter([[0, 1, 2]], horizon=2)
    events = feed(sp, [3, 3, 0, 1, 2, 3, 3, 3, 0, 1, 2, 3, 3, 3])
    assert [(e.label, e.start, e.end) for e in events] == [
        ("m0", pytest.approx(0.2), pytest.approx(0.4)),
        ("m0", pytest.approx(0.8), pytest.approx(1.0)),
    ]
    assert events[0].decided_at == pytest.approx(0.6)  # two steps after the end
    assert all(e.part == "body" and e.score == 0.0 for e in events)


def test_the_composite_motion_beats_the_motion_it_contains() -> None:
    # m1 = m0 followed by more: when the whole of m1 is performed, m1 wins
    sp = spotter([[0, 1], [0, 1, 2, 2]], horizon=3)
    events = feed(sp, [3, 0, 1, 2, 2, 3, 3, 3, 3])
    assert [e.label for e in events] == ["m1"]
    # ... and m0 alone still fires m0
    sp = spotter([[0, 1], [0, 1, 2, 2]], horizon=3)
    assert [e.label for e in feed(sp, [3, 0, 1, 3, 3, 3, 3])] == ["m0"]


def test_hold_waits_for_a_longer_motion_under_way() -> None:
    # m1 = m0 and three more steps; the horizon (1 step) passes before m1 can end
    refs = [[0, 1], [0, 1, 2, 2, 2]]
    stream = [3, 0, 1, 2, 2, 2, 3, 3, 3, 3]
    assert [e.label for e in feed(spotter(refs, horizon=1), stream)] == ["m0"]
    held = feed(spotter(refs, horizon=1, hold=True), stream)
    assert [e.label for e in held] == ["m1"]
    # the longer motion breaks off: m0 fires once its partial match has failed
    broke = feed(spotter(refs, horizon=1, hold=True), [3, 0, 1, 3, 3, 3, 3, 3, 3, 3])
    assert [e.label for e in broke] == ["m0"]
    assert broke[0].decided_at > 0.3  # later than without the hold (0.3 s)
    # a longer reference of the same label holds only while its partial match, begun
    # with the short one's, stays under its threshold: one step here, then it breaks off
    same = [BodyReference("m", np.array(r)[:, None], 0.3) for r in refs]
    tables = np.ones((1, 4, 4))
    tables[0, np.arange(4), np.arange(4)] = 0.0
    sp = BodySpotter(same, tables, np.array([3]), step_s=0.1, horizon=1, hold=True)
    first = feed(sp, [3, 0, 1, 3, 3, 3, 3, 3])
    assert len(first) == 1 and first[0].decided_at == pytest.approx(0.4)
    assert (first[0].start, first[0].end) == pytest.approx((0.1, 0.2))


def test_hold_waits_for_the_rest_of_its_own_motion() -> None:
    # one label performed two ways: a short form, and one that goes on after a pause in
    # the middle (a squat held at the bottom). The short form matches first; while the
    # longer form, begun with it, is still under way, the event waits and covers it all.
    same = [BodyReference("m", np.array(r)[:, None], 0.3) for r in ([0, 1], [0, 1, 2, 2, 2])]
    tables = np.ones((1, 4, 4))
    tables[0, np.arange(4), np.arange(4)] = 0.0
    stream = [3, 0, 1, 2, 2, 2, 3, 3, 3, 3]
    sp = BodySpotter(same, tables, np.array([3]), step_s=0.1, horizon=1, hold=True)
    (whole,) = feed(sp, stream)
    assert (whole.start, whole.end) == pytest.approx((0.1, 0.5))
    # without the hold the short form fires alone, and the rest clashes with it
    sp = BodySpotter(same, tables, np.array([3]), step_s=0.1, horizon=1, hold=False)
    (short,) = feed(sp, stream)
    assert (short.start, short.end) == pytest.approx((0.1, 0.2))


def test_cover_prefers_the_composite_that_explains_more_of_the_span() -> None:
    # m1 = m0 and four more steps, performed with one wrong step: m1's q is worse than
    # m0's exact match, but m0 leaves four steps unexplained
    refs, thresholds = [[0, 1], [0, 1, 2, 2, 0, 0]], [0.3, 0.5]
    stream = [3, 0, 1, 2, 2, 1, 0, 3, 3, 3, 3, 3, 3]
    plain = feed(spotter(refs, 1, thresholds, hold=True), stream)
    assert [e.label for e in plain] == ["m0"]
    covered = feed(spotter(refs, 1, thresholds, hold=True, cover=True), stream)
    assert [e.label for e in covered] == ["m1"]
    assert covered[0].score > 0.0  # the worse match, yet the better explanation
    # m0 alone (nothing after it) still fires m0
    alone = feed(spotter(refs, 1, thresholds, hold=True, cover=True), [3, 0, 1] + [3] * 8)
    assert [e.label for e in alone] == ["m0"]


def test_spotter_stays_silent_on_rest_and_on_unknown_motions() -> None:
    sp = spotter([[0, 1, 2]], thresholds=[0.15])
    assert feed(sp, [3] * 20 + [2, 1, 0] * 3 + [3] * 5) == []


def test_spotter_errors() -> None:
    with pytest.raises(ConfigError):
        spotter([[0]], thresholds=[0.0])
    with pytest.raises(ConfigError):
        spotter([[0]], horizon=-1)
    with pytest.raises(ConfigError):
        BodySpotter([], np.zeros((1, 2, 2)), np.array([1]), step_s=0.1)
