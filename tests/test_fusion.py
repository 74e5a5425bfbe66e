"""Fusion of per-part detections into body events: voting, windows, stream == batch."""

from __future__ import annotations

import copy
import pickle
import random
from collections.abc import Sequence

import pytest

from streamrec import ConfigError, InputError
from streamrec.events import Detection
from streamrec.spotting.parts.fusion import BODY, Fusion, fuse, overlap, weighted_median

PARTS = ("L", "R", "H")


def vote(
    part: str,
    label: str,
    start: float,
    end: float,
    score: float = 0.1,
    decided_at: float | None = None,
    frames: tuple[int, int] = (-1, -1),
) -> Detection:
    at = end if decided_at is None else decided_at
    return Detection(label, part, start, end, score, at, *frames)


def run(fusion: Fusion, dets: Sequence[Detection], ticks: Sequence[float] = ()) -> list[Detection]:
    """Feed ``dets`` at their decided_at times with ``ticks`` in between, then flush."""
    out: list[Detection] = []
    pending = sorted(ticks)
    for d in dets:
        while pending and pending[0] < d.decided_at:
            out.extend(fusion.tick(pending.pop(0)))
        out.extend(fusion.update(d))
    for t in pending:
        out.extend(fusion.tick(t))
    out.extend(fusion.flush())
    return out


def check_accounting(f: Fusion) -> None:
    s = f.stats
    lost = s["late"] + s["dropped_votes"] + s["winning_votes"] + s["outvoted_votes"]
    assert s["detections"] == lost + f.n_pending


# -- helpers -------------------------------------------------------------------------------


def test_overlap_is_relative_to_the_shorter_span() -> None:
    assert overlap(0, 4, 1, 2) == 1.0
    assert overlap(0, 2, 1, 3) == 0.5
    assert overlap(0, 1, 1, 2) == 0.0
    assert overlap(1, 1, 0, 2) == 1.0 and overlap(0, 2, 2, 2) == 1.0
    assert overlap(3, 3, 0, 2) == 0.0


def test_weighted_median() -> None:
    assert weighted_median([3.0, 1.0, 2.0], [1, 1, 1]) == 2.0
    assert weighted_median([1.0, 2.0], [1, 1]) == 1.5  # exactly half: the mean of the two
    assert weighted_median([1.0, 2.0], [0.9, 0.8]) == 1.0
    assert weighted_median([1.0, 2.0, 10.0], [1, 1, 5]) == 10.0


# -- voting --------------------------------------------------------------------------------


def test_two_parts_agree_one_disagrees() -> None:
    f = Fusion(PARTS, window_s=0.5)
    dets = [
        vote("L", "wave", 0.0, 2.0, 0.1, 2.0),
        vote("H", "clap", 0.0, 2.0, 0.0, 2.1),
        vote("R", "wave", 0.1, 2.1, 0.2, 2.2),
    ]
    (e,) = run(f, dets)
    assert (e.label, e.part, e.start, e.end, e.decided_at) == ("wave", BODY, 0.0, 2.0, 2.2)
    assert e.score == pytest.approx(0.15)
    assert f.stats["winning_votes"] == 2 and f.stats["outvoted_votes"] == 1
    check_accounting(f)


def test_weights_can_overturn_the_majority() -> None:
    dets = [
        vote("L", "wave", 0.0, 2.0, 0.1),
        vote("R", "wave", 0.0, 2.0, 0.2),
        vote("H", "clap", 0.0, 2.0, 0.0),
    ]
    # wave: 0.9 + 0.8 = 1.7; clap: 3 * 1.0 = 3.0
    (e,) = fuse(dets, PARTS, weights={"H": 3.0})
    assert e.label == "clap" and e.score == 0.0
    (e,) = fuse(dets, PARTS, weights={"H": 1.6})  # 1.6 < 1.7
    assert e.label == "wave"


def test_score_weights_the_vote() -> None:
    # one good clap beats a poor wave; score 0 = exact, 1 = all wrong
    dets = [vote("L", "wave", 0, 2, 0.9), vote("R", "clap", 0, 2, 0.0)]
    (e,) = fuse(dets, ["L", "R"])
    assert e.label == "clap"


def test_score_weighted_mean_and_median_span() -> None:
    dets = [
        vote("L", "wave", 0.0, 2.0, 0.0, 3.0, frames=(0, 200)),
        vote("R", "wave", 0.4, 2.4, 0.5, 3.0, frames=(40, 240)),
        vote("H", "wave", 1.0, 3.0, 0.5, 3.0, frames=(100, 300)),
    ]
    (e,) = fuse(dets, PARTS, weights={"L": 2.0})
    # strengths 2.0, 0.5, 0.5: L's span holds the weighted median
    assert (e.start, e.end) == (0.0, 2.0) and (e.start_frame, e.end_frame) == (0, 200)
    assert e.score == pytest.approx((2 * 0.0 + 0.5 + 0.5) / 4)
    (e,) = fuse(dets, PARTS)  # strengths 1, .5, .5: cumulative 1 = half: mean of 0 and 0.4
    assert (e.start, e.end) == pytest.approx((0.2, 2.2))
    assert (e.start_frame, e.end_frame) == (20, 220)
    (e,) = fuse([*dets[:2], vote("H", "wave", 1.0, 3.0, 0.5, 3.0)], PARTS)
    assert (e.start_frame, e.end_frame) == (-1, -1)  # not every vote has frames


def test_ties_go_to_more_parts_then_lower_score_then_name() -> None:
    # clap: one vote, strength 1.0; wave: two votes, 0.5 + 0.5
    dets = [
        vote("L", "clap", 0, 2, 0.0),
        vote("R", "wave", 0, 2, 0.5),
        vote("H", "wave", 0, 2, 0.5),
    ]
    assert fuse(dets, PARTS)[0].label == "wave"
    assert fuse([vote("L", "b", 0, 2), vote("R", "a", 0, 2)], ["L", "R"])[0].label == "a"


def test_votes_of_score_one_still_give_an_event() -> None:
    dets = [vote("L", "wave", 0, 2, 1.0, 3.0), vote("R", "wave", 1, 3, 1.0, 3.0)]
    (e,) = fuse(dets, ["L", "R"])
    assert (e.label, e.start, e.end, e.score) == ("wave", 0.5, 2.5, 1.0)


def test_min_parts_drops_and_counts() -> None:
    f = Fusion(PARTS, min_parts=2)
    dets = [
        vote("L", "wave", 0, 2, decided_at=2.0),  # alone: dropped
        vote("L", "clap", 5, 7, decided_at=7.0),
        vote("R", "clap", 5, 7, decided_at=7.1),
        vote("H", "kick", 10, 12, decided_at=12.0),  # alone: dropped
    ]
    out = run(f, dets)
    assert [e.label for e in out] == ["clap"]
    s = f.stats
    assert (s["groups"], s["events"], s["dropped_groups"], s["dropped_votes"]) == (3, 1, 2, 2)
    check_accounting(f)


def test_min_parts_counts_the_winning_label_only() -> None:
    # three votes but the winner has only one: dropped under min_parts=2
    dets = [
        vote("L", "clap", 0, 2, 0.0),
        vote("R", "wave", 0, 2, 0.6),
        vote("H", "kick", 0, 2, 0.6),
    ]
    f = Fusion(PARTS, min_parts=2)
    assert run(f, dets) == []
    assert f.stats["dropped_votes"] == 3


def test_min_parts_as_a_fraction() -> None:
    assert Fusion(PARTS, min_parts=0.5).required_parts == 2
    assert Fusion(PARTS, min_parts=1.0).required_parts == 3
    assert Fusion(PARTS, min_parts=0.01).required_parts == 1
    assert Fusion(["a", "b", "c", "d"], min_parts=0.75).required_parts == 3


# -- windows -------------------------------------------------------------------------------


def test_votes_within_the_window_join_and_the_event_waits_for_it() -> None:
    f = Fusion(PARTS, window_s=0.5)
    assert f.update(vote("L", "wave", 0, 2, decided_at=2.0)) == []
    assert f.tick(2.3) == []
    assert f.update(vote("R", "wave", 0.1, 2.1, decided_at=2.5)) == []  # 2.5 <= close 2.5
    assert f.tick(2.5) == []  # close 2.5 is not before 2.5
    (e,) = f.tick(2.51)
    assert e.decided_at == 2.5 and e.label == "wave"
    assert f.stats["winning_votes"] == 2
    assert f.flush() == []


def test_group_closes_early_when_every_part_has_voted() -> None:
    f = Fusion(["L", "R"], window_s=5.0)
    assert f.next_close is None
    f.update(vote("L", "wave", 0, 2, decided_at=2.0))
    assert f.next_close == 7.0
    f.update(vote("R", "wave", 0, 2, decided_at=2.2))
    assert f.next_close == 2.2
    (e,) = f.tick(2.21)
    assert e.decided_at == 2.2 and f.next_close is None


def test_vote_after_the_window_overlapping_the_motion_is_late() -> None:
    f = Fusion(PARTS, window_s=0.5)
    out = run(
        f,
        [
            vote("L", "wave", 0, 2, decided_at=2.0),
            vote("R", "wave", 0.2, 2.2, decided_at=3.0),  # after close 2.5: late, dropped
            vote("H", "clap", 2.9, 4.0, decided_at=4.0),  # no overlap with [0, 2]: new group
        ],
        ticks=[2.6],
    )
    assert [(e.label, e.decided_at) for e in out] == [("wave", 2.5), ("clap", 4.5)]
    assert f.stats["late"] == 1 and f.stats["events"] == 2
    check_accounting(f)


def test_late_vote_is_dropped_even_if_no_tick_came() -> None:
    # the same stream without ticks: update() advances the stream time itself
    f = Fusion(PARTS, window_s=0.5)
    f.update(vote("L", "wave", 0, 2, decided_at=2.0))
    (e,) = f.update(vote("R", "wave", 0.2, 2.2, decided_at=3.0))
    assert e.decided_at == 2.5 and f.stats["late"] == 1


def test_vote_later_than_late_s_opens_a_new_group() -> None:
    f = Fusion(PARTS, window_s=0.5, late_s=1.0)
    out = run(f, [vote("L", "wave", 0, 2, decided_at=2.0), vote("R", "wave", 0, 2, decided_at=4.0)])
    assert len(out) == 2 and f.stats["late"] == 0


def test_late_vote_for_a_dropped_group_does_not_revive_it() -> None:
    f = Fusion(PARTS, min_parts=2, window_s=0.5)
    assert (
        run(f, [vote("L", "a", 0, 2, decided_at=2.0), vote("R", "a", 0, 2, decided_at=3.0)]) == []
    )
    assert f.stats["dropped_groups"] == 1 and f.stats["late"] == 1


def test_a_part_votes_once_per_label_per_group() -> None:
    # one part may vote for two motions that share its stroke: both votes join the group
    dets = [vote("L", "wave", 0, 2, 0.1), vote("L", "clap", 0.5, 2.5, 0.0, decided_at=2.0)]
    out = fuse(dets, PARTS)
    assert [e.label for e in out] == ["clap"]
    # a second vote for the same label from the same part starts a group of its own
    dets = [vote("L", "wave", 0, 2, 0.1), vote("L", "wave", 0.5, 2.5, 0.0, decided_at=2.0)]
    assert len(fuse(dets, PARTS)) == 2


def test_active_parts_rank_by_coverage_minus_intrusion() -> None:
    # arms vote for both motions (a shared stroke); the legs vote only for the jump
    active = {"raise": ["L", "R"], "jump": ["L", "R", "H"]}
    jump = [vote(p, lab, 0, 2, 0.0) for p in ("L", "R") for lab in ("raise", "jump")]
    out = fuse([*jump, vote("H", "jump", 0, 2, 0.0)], PARTS, active_parts=active)
    assert [e.label for e in out] == ["jump"]
    # without the legs the raise covers all its parts, the jump only two of three
    assert [e.label for e in fuse(jump, PARTS, active_parts=active)] == ["raise"]


def test_min_parts_by_label_counts_active_supporters() -> None:
    active = {"jump": ["L", "R", "H"]}
    one = [vote("L", "jump", 0, 2, 0.0)]
    assert fuse(one, PARTS, active_parts=active, min_parts_by_label={"jump": 2}) == []
    two = [*one, vote("R", "jump", 0, 2, 0.0)]
    assert len(fuse(two, PARTS, active_parts=active, min_parts_by_label={"jump": 2})) == 1


def test_groups_do_not_chain() -> None:
    dets = [
        vote("L", "a", 0, 2, decided_at=2.0),
        vote("R", "a", 1, 3, decided_at=2.0),  # overlaps L by 0.5: joins
        vote("H", "a", 2, 4, decided_at=2.0),  # overlaps R by 0.5 but L by 0: new group
    ]
    out = fuse(dets, PARTS, window_s=1.0)
    assert [(e.start, e.end) for e in out] == [(0.5, 2.5), (2.0, 4.0)]


def test_vote_joins_the_group_it_overlaps_most() -> None:
    dets = [
        vote("L", "a", 0, 2, decided_at=4.0),
        vote("R", "b", 1.5, 4, decided_at=4.0),  # overlaps L by 0.25: a group of its own
        vote("H", "b", 1.2, 3, decided_at=4.1),  # overlaps L by 0.44, R by 1
    ]
    out = fuse(dets, PARTS, min_overlap=0.3)
    assert [(e.label, e.start) for e in out] == [("a", 0.0), ("b", pytest.approx(1.35))]


def test_window_zero_still_groups_votes_of_the_same_instant() -> None:
    dets = [vote("L", "a", 0, 2, decided_at=2.0), vote("R", "a", 0, 2, decided_at=2.0)]
    f = Fusion(PARTS, window_s=0.0, min_parts=2)
    assert [e.label for e in run(f, dets)] == ["a"]


def test_single_part_passes_votes_through() -> None:
    f = Fusion(["L"], window_s=1.0)
    f.update(vote("L", "a", 0, 2, 0.3, decided_at=2.0))
    (e,) = f.tick(2.01)
    assert e == Detection("a", BODY, 0, 2, 0.3, 2.0)


# -- stream == batch ------------------------------------------------------------------------


def random_votes(seed: int, n_motions: int = 30) -> list[Detection]:
    rng = random.Random(seed)
    labels = ["a", "b", "c"]
    dets = []
    t = 0.0
    for _ in range(n_motions):
        t += rng.uniform(0.5, 3.0)
        true = rng.choice(labels)
        start, end = t, t + rng.uniform(0.5, 2.0)
        for part in PARTS:
            if rng.random() < 0.2:
                continue
            lab = true if rng.random() < 0.7 else rng.choice(labels)
            s = round(start + rng.uniform(-0.3, 0.3), 2)
            e = round(max(s, end + rng.uniform(-0.3, 0.3)), 2)
            delay = rng.uniform(0, 0.8) if rng.random() < 0.9 else rng.uniform(1, 3)
            dets.append(vote(part, lab, s, e, round(rng.uniform(0, 0.7), 3), round(e + delay, 2)))
        t = end
    rank = {p: i for i, p in enumerate(PARTS)}
    return sorted(dets, key=lambda d: (d.decided_at, rank[d.part], d.start, d.end, d.label))


OPTIONS = [
    {"window_s": 0.5},
    {"window_s": 0.0},
    {"window_s": 1.0, "min_parts": 2, "weights": {"H": 2.0}},
    {"window_s": 0.3, "min_overlap": 0.2, "late_s": 1.0},
]


@pytest.mark.parametrize("opts", OPTIONS)
@pytest.mark.parametrize("seed", range(6))
def test_stream_equals_batch_whatever_the_ticks(seed: int, opts: dict) -> None:
    dets = random_votes(seed)
    want = fuse(dets, PARTS, **opts)
    assert len(want) > 5  # not trivial
    end = dets[-1].decided_at + 5
    rng = random.Random(seed)
    grids = {
        "none": [],
        "frames_100hz": [i / 100 for i in range(round(end * 100))],
        "coarse": [i * 0.37 for i in range(round(end / 0.37))],
        "random": sorted(rng.uniform(0, end) for _ in range(50)),
        "at_each_decision": sorted({d.decided_at for d in dets}),
    }
    for name, ticks in grids.items():
        f = Fusion(PARTS, **opts)
        got = run(f, dets, ticks)
        assert got == want, name
        check_accounting(f)
        assert f.n_pending == 0
    # ties fed after the tick of their own time are fine too
    f = Fusion(PARTS, **opts)
    out: list[Detection] = []
    for d in dets:
        out.extend(f.tick(d.decided_at))
        out.extend(f.update(d))
    out.extend(f.flush())
    assert out == want


@pytest.mark.parametrize("seed", range(4))
def test_events_are_emitted_once_in_order_and_never_overlap_much(seed: int) -> None:
    out = fuse(random_votes(seed), PARTS, window_s=0.5)
    keys = [(e.decided_at, e.start, e.end, e.label) for e in out]
    assert keys == sorted(keys)
    assert all(e.part == BODY and e.start <= e.end for e in out)


def test_fuse_is_independent_of_input_order() -> None:
    dets = random_votes(3)
    shuffled = dets[:]
    random.Random(0).shuffle(shuffled)
    assert fuse(shuffled, PARTS) == fuse(dets, PARTS)


# -- the stage contract -------------------------------------------------------------------


def test_reset_behaves_like_new_and_replay_is_identical() -> None:
    dets = random_votes(1)
    f = Fusion(PARTS)
    first = run(f, dets, [i / 10 for i in range(400)])
    stats = f.stats
    f.reset()
    assert f.stats == dict.fromkeys(stats, 0) and f.n_pending == 0
    assert run(f, dets) == first
    assert f.stats == stats


def test_flush_contract() -> None:
    f = Fusion(PARTS, window_s=10.0)
    f.update(vote("L", "a", 0, 2))
    (e,) = f.flush()
    assert e.decided_at == 12.0  # the close time, even at end of stream
    assert f.flush() == []
    with pytest.raises(InputError, match="flushed"):
        f.update(vote("L", "a", 3, 4))
    with pytest.raises(InputError, match="flushed"):
        f.tick(20.0)
    f.reset()
    assert f.update(vote("L", "a", 3, 4)) == []


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda f: pickle.loads(pickle.dumps(f))])
def test_copy_mid_stream_continues_identically(clone) -> None:
    dets = random_votes(2)
    ticks = [i / 20 for i in range(2000)]
    whole = run(Fusion(PARTS, window_s=0.7, min_parts=2), dets, ticks)
    f = Fusion(PARTS, window_s=0.7, min_parts=2)
    half = len(dets) // 2
    cut = dets[half].decided_at
    head: list[Detection] = []
    for d in dets[:half]:
        head.extend(f.update(d))
    head.extend(f.tick(cut - 1e-9))
    assert f.n_pending > 0  # the copy is taken with groups open
    twin = clone(f)
    rest = [t for t in ticks if t >= cut]
    tail_a = run(f, dets[half:], rest)
    tail_b = run(twin, dets[half:], rest)
    assert tail_a == tail_b
    assert head + tail_a == whole
    assert twin.stats == f.stats
    assert repr(twin) == repr(f)


def test_repr_shows_the_parameters() -> None:
    r = repr(Fusion(["L"], min_parts=1, window_s=0.25, weights={"L": 2.0}))
    assert r.startswith("Fusion(parts=['L']") and "window_s=0.25" in r and "'L': 2.0" in r


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"parts": []}, "at least one"),
        ({"parts": ["L", "L"]}, "distinct"),
        ({"parts": ["body"]}, "body"),
        ({"min_parts": 0}, "min_parts"),
        ({"min_parts": 4}, "min_parts"),
        ({"min_parts": 1.5}, "min_parts"),
        ({"min_parts": True}, "min_parts"),
        ({"window_s": -1}, "window_s"),
        ({"window_s": float("inf")}, "window_s"),
        ({"late_s": float("nan")}, "late_s"),
        ({"min_overlap": 0}, "min_overlap"),
        ({"weights": {"X": 1.0}}, "X"),
        ({"weights": {"L": 0.0}}, "weight"),
    ],
)
def test_bad_parameters(kwargs: dict, match: str) -> None:
    args = {"parts": PARTS, **kwargs}
    with pytest.raises(ConfigError, match=match):
        Fusion(**args)


def test_bad_input() -> None:
    f = Fusion(PARTS)
    with pytest.raises(InputError, match="part 'X'"):
        f.update(vote("X", "a", 0, 1))
    with pytest.raises(InputError, match="precedes"):
        f.update(vote("L", "a", 2, 1, decided_at=2))
    with pytest.raises(InputError, match="not finite"):
        f.update(vote("L", "a", 0, 1, float("nan")))
    f.tick(5.0)
    with pytest.raises(InputError, match="go back"):
        f.tick(4.0)
    with pytest.raises(InputError, match="finite"):
        f.tick(float("nan"))
    assert f.stats["detections"] == 0
