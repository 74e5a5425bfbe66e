"""Whole-activity matching: the tracker, its DTW kernel against a plain recursion, and the
spotter preferring the reference that explains the whole activity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from naive_body_cdp import as_stored, cdp_table

from streamrec import ConfigError
from streamrec.events import Detection
from streamrec.spotting.body.activity import Activity, ActivityTracker
from streamrec.spotting.body.cdp import PoseCdp
from streamrec.spotting.body.spotter import BodyReference, BodySpotter
from streamrec.training.body import _longest_pause


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt(sum((float(u) - float(v)) ** 2 for u, v in zip(a, b, strict=True)) / len(a))


def plain_anchored_dtw(x: np.ndarray, ref: np.ndarray) -> float:
    """Symmetric DTW, both ends anchored, by the textbook recursion over the full table."""

    def d(i: int, j: int) -> float:
        return rms(x[i], ref[j])

    m, n = len(x), len(ref)
    g = [[math.inf] * (n + 1) for _ in range(m + 1)]
    g[0][0] = 0.0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            c = d(i - 1, j - 1)
            g[i][j] = min(g[i - 1][j - 1] + 2 * c, g[i - 1][j] + c, g[i][j - 1] + c)
    return g[m][n] / (m + n)


@pytest.mark.parametrize("seed", range(6))
def test_anchored_dtw_matches_the_plain_recursion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dims = int(rng.integers(1, 6))
    refs = as_stored([rng.normal(size=(int(rng.integers(1, 9)), dims)) for _ in range(4)])
    window = rng.normal(size=(int(rng.integers(1, 12)), dims))
    got = PoseCdp(refs).anchored(window)
    want = [plain_anchored_dtw(window, r) for r in refs]
    assert got == pytest.approx(want, rel=1e-9)
    among = np.array([True, False, True, False])
    some = PoseCdp(refs).anchored(window, among)
    assert some[among] == pytest.approx(np.array(want)[among], rel=1e-9)
    assert np.isinf(some[~among]).all()
    # the references of one range of lengths (as an activity asks): one span of rows
    ranged = np.array([2 <= len(r) <= 5 for r in refs])
    part = PoseCdp(refs).anchored(window, ranged)
    assert part[ranged] == pytest.approx(np.array(want)[ranged], rel=1e-9)
    assert np.isinf(part[~ranged]).all()
    assert np.isinf(PoseCdp(refs).anchored(window[:0])).all()


@pytest.mark.parametrize("seed", range(6))
def test_follower_cdp_is_cdp_with_every_path_from_its_first_step(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dims = int(rng.integers(1, 4))
    refs = as_stored([rng.normal(size=(int(rng.integers(1, 7)), dims)) for _ in range(3)])
    x = rng.normal(size=(int(rng.integers(2, 14)), dims))
    skip = int(rng.integers(0, len(x)))  # the leader has run these steps already
    leader = PoseCdp(refs)
    leader.run(x[:skip])
    follower = leader.follower()
    for k in range(skip, len(x)):
        leader.step(x[k])
        scores, starts = follower.follow(leader)
        t = k - skip + 1
        for r, ref in enumerate(refs):
            S, L, _ = cdp_table(list(x[skip : k + 1]), list(ref), rms, free_start=False)
            n = len(ref)
            if S[t][n] == math.inf:
                assert scores[r] == math.inf
            else:
                assert scores[r] == pytest.approx(S[t][n] / L[t][n], rel=1e-12)
                assert starts[r] == 0


def test_tracker_closes_after_more_than_gap_still_steps_and_skips_short_and_long() -> None:
    tr = ActivityTracker(gap=2, max_steps=6, min_steps=3)
    flags = [0, 1, 1, 0, 0, 1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0]
    closed = [(k, a) for k, f in enumerate(flags) if (a := tr.step(k, bool(f))) is not None]
    # steps 1-6 (two stills inside are merged), closed at the third still step (9); the
    # two-step run 10-11 is too short; the seven-step run 15-21 too long
    assert closed == [(9, Activity(1, 6))]
    tr.step(30, True)
    assert tr.waits_for(30) and not tr.waits_for(29)
    assert tr.close() is None  # one step: too short
    assert not tr.waits_for(30)
    with pytest.raises(ConfigError, match="gap"):
        ActivityTracker(gap=-1, max_steps=5)
    with pytest.raises(ConfigError, match="lengths"):
        ActivityTracker(gap=1, max_steps=2, min_steps=3)


def spot(refs: list[BodyReference], x: np.ndarray, moving: list[bool], **kw) -> list[Detection]:
    sp = BodySpotter(refs, cdp=PoseCdp([r.states for r in refs]), step_s=0.1, horizon=2,
                     rank="score", **kw)  # fmt: skip
    out = []
    for k, (xk, mk) in enumerate(zip(x, moving, strict=True)):
        out += sp.update(xk, 0.1 * k, moving=mk)
    out += sp.flush(0.1 * len(x))
    return [e for e in out if isinstance(e, Detection)]


def test_the_whole_activity_beats_a_perfect_match_of_its_first_part() -> None:
    motion = np.stack([np.sin(np.linspace(0, 3, 8)), np.linspace(0, 1, 8)], axis=1)
    refs = [BodyReference("start only", motion[:4], 0.2, whole=True),
            BodyReference("whole", motion + 0.05, 0.2, whole=True)]  # fmt: skip
    x = np.concatenate([motion, np.full((6, 2), [0.2, 1.0])])
    moving = [True] * 8 + [False] * 6
    plain = spot(refs, x, moving)
    assert [d.label for d in plain][:1] == ["start only"]  # CDP: its first half, exactly
    anchored = spot(refs, x, moving, anchor_gap=2)
    assert [(d.label, d.start, d.end) for d in anchored] == [("whole", 0.0, pytest.approx(0.7))]
    assert anchored[0].score == pytest.approx(PoseCdp([refs[1].states]).anchored(motion)[0])
    # too far from every reference: the activity is given up at its first step, and
    # CDP's matches go on exactly as without anchoring
    assert spot(refs, x, moving, anchor_gap=2, anchor_factor=0.01) == plain
    # references that were no whole activity in training (repetitions of a bout): nothing
    # waits, nothing changes
    parts = [dataclasses.replace(r, whole=False) for r in refs]
    assert spot(parts, x, moving, anchor_gap=2) == spot(parts, x, moving)


def test_a_whole_activity_match_is_confirmed_when_its_activity_closes() -> None:
    motion = np.stack([np.sin(np.linspace(0, 3, 8)), np.linspace(0, 1, 8)], axis=1)
    refs = [BodyReference("whole", motion + 0.05, 0.2, whole=True)]
    x = np.concatenate([motion, np.full((8, 2), [0.2, 1.0])])
    moving = [True] * 8 + [False] * 8

    def decided(**kw) -> list[tuple[str, float]]:
        sp = BodySpotter(refs, cdp=PoseCdp([r.states for r in refs]), step_s=0.1,
                         horizon=5, rank="score", **kw)  # fmt: skip
        out = []
        for k, (xk, mk) in enumerate(zip(x, moving, strict=True)):
            out += sp.update(xk, 0.1 * k, moving=mk)
        return [(e.label, e.decided_at) for e in out if isinstance(e, Detection)]

    # the third still step (10) closes the activity: the pause is its horizon
    assert decided(anchor_gap=2) == [("whole", pytest.approx(1.0))]
    # CDP's own match (ending at step 7 or later) waits its 5-step horizon
    ((label, at),) = decided()
    assert label == "whole" and at >= 1.2 - 1e-9


def test_a_longer_motion_holds_a_match_no_longer_than_twice_its_pause() -> None:
    # "b" is "a", a pause of 2 still steps, then more: after "a" the body rests, and
    # "b" is no longer under way once the rest outlasts twice b's own pause
    first, more, rest = (
        np.array([[1.0, 0], [2, 0], [3, 0], [4, 0]]),
        np.eye(2)[::-1],
        np.zeros((1, 2)),
    )
    x = np.concatenate([rest, rest, rest, first] + [rest] * 14)
    moving = [False] * 3 + [True] * 4 + [False] * 14

    def decided(pause: int) -> list[tuple[str, float]]:
        refs = [BodyReference("a", first, 0.2, whole=True),
                BodyReference("b", np.concatenate([first, rest, rest, more]), 0.2, whole=True,
                              pause=pause)]  # fmt: skip
        return [(d.label, d.decided_at) for d in spot(refs, x, moving, anchor_gap=1, hold=True)]

    # the last moving step is 6: still steps 7-10 are within 2 x 2, step 11 is not
    assert decided(2) == [("a", pytest.approx(1.1))]
    assert decided(-1) == [("a", pytest.approx(1.3))]  # not known: held as long as before
    assert _longest_pause(np.array([0, 1, 0, 0, 1, 1, 0, 1, 0, 0, 0], dtype=bool)) == 2
    assert _longest_pause(np.array([0, 1, 1, 0], dtype=bool)) == 0


def test_an_activity_at_the_end_of_the_stream_is_matched_at_flush() -> None:
    motion = np.stack([np.linspace(0, 1, 8), np.linspace(1, 0, 8)], axis=1)
    refs = [BodyReference("m", motion, 0.2, whole=True)]
    found = spot(refs, motion, [True] * 8, anchor_gap=3)
    assert [(d.label, d.end) for d in found] == [("m", pytest.approx(0.7))]
    assert found[0].score == pytest.approx(0.0, abs=1e-6)  # (states stored in float32)


def test_anchoring_needs_pose_references_and_sane_options() -> None:
    refs = [BodyReference("m", np.zeros((3, 2)), 0.2)]
    with pytest.raises(ConfigError, match="anchor_gap"):
        BodySpotter(refs, cdp=PoseCdp([r.states for r in refs]), step_s=0.1, anchor_gap=-1)
    with pytest.raises(ConfigError, match="anchor_factor"):
        BodySpotter(refs, cdp=PoseCdp([r.states for r in refs]), step_s=0.1, anchor_gap=2,
                    anchor_factor=0.0)  # fmt: skip
    sym = [BodyReference("m", np.zeros((3, 2), dtype=np.int64), 0.2)]
    with pytest.raises(ConfigError, match="pose references"):
        BodySpotter(sym, np.zeros((2, 1, 1)), np.zeros(2, dtype=np.int64), step_s=0.1,
                    anchor_gap=2)  # fmt: skip


def test_excursion_is_the_mean_distance_to_the_nearer_end_pose() -> None:
    from streamrec.spotting.body.spotter import excursion

    x = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [1.0, 0.0]])
    # to first / last: 0, 2, 4, 1 / 1, 1, 3, 0 -> nearer: 0, 1, 3, 0
    assert excursion(x) == pytest.approx((0 + 1 / math.sqrt(2) + 3 / math.sqrt(2) + 0) / 4)
    assert excursion(np.zeros((0, 2))) == 0.0


def test_a_match_that_moves_far_less_than_its_reference_is_no_motion() -> None:
    """A posture change (a straight move from one pose to another) close to a reference
    that goes out and back is refused; the motion itself is found."""
    out_and_back = np.stack([np.sin(np.linspace(0, np.pi, 9)), np.zeros(9)], axis=1)
    refs = [BodyReference("reach", out_and_back, 0.5)]
    shift = np.stack([np.linspace(0, 0.4, 9), np.zeros(9)], axis=1)  # within the threshold
    still = np.zeros((6, 2))
    for x, found in ((shift, []), (out_and_back, ["reach"])):
        stream = np.concatenate([still, x, still + x[-1]])
        moving = [False] * 6 + [True] * 9 + [False] * 6
        assert [d.label for d in spot(refs, stream, moving, min_excursion=0.5)] == found
    stream = np.concatenate([still, shift, still + shift[-1]])
    unchecked = spot(refs, stream, [False] * 6 + [True] * 9 + [False] * 6)
    assert {d.label for d in unchecked} == {"reach"}  # without the check, it passes
    with pytest.raises(ConfigError, match="min_excursion"):
        spot(refs, stream, [True] * len(stream), min_excursion=-1.0)


@pytest.mark.parametrize("seed", range(8))
def test_any_match_under_is_partial_starts_or_a_full_match(seed: int) -> None:
    rng = np.random.default_rng(seed)
    refs = [rng.normal(size=(int(rng.integers(1, 6)), 2)) for _ in range(5)]
    cdp = PoseCdp(refs)
    inv = 1.0 / rng.uniform(0.3, 1.5, 5)
    among = rng.random(5) < 0.6
    for x in rng.normal(size=(12, 2)):
        scores, _ = cdp.step(x)
        partial = cdp.partial_starts(inv)
        expected = bool(np.any(among & ((partial >= 0) | (scores * inv < 1.0))))
        assert cdp.any_under(inv, among) == expected


def test_excursion_kernel_equals_numpy() -> None:
    from streamrec.spotting.body.spotter import excursion

    rng = np.random.default_rng(5)
    for n in (1, 2, 7):
        x = rng.normal(size=(n, 4))
        a = np.sqrt(((x - x[0]) ** 2).mean(axis=1))
        b = np.sqrt(((x - x[-1]) ** 2).mean(axis=1))
        assert excursion(x) == pytest.approx(float(np.minimum(a, b).mean()), rel=1e-12)


def test_reject_drops_the_pieces_of_an_activity_no_reference_matches_whole() -> None:
    """A performer starts a long motion and stops half way (an activity of 9 steps that
    matches the first 9 of a 16-step reference): a short reference matches its first 4
    steps exactly (and is too short to match the activity whole). Whole, no reference
    explains the activity; with ``reject`` the piece is not taken for a motion, without
    it, it is. A taught motion is found either way."""
    t = np.linspace(0, 1, 16)
    long = np.stack([np.sin(3 * t), t], axis=1)
    half = long[:9]
    refs = [BodyReference("long", long, 0.05, whole=True),
            BodyReference("piece", half[:4], 0.05, whole=True)]  # fmt: skip
    still = np.zeros((6, 2))
    stream = np.concatenate([still + half[0], half, still + half[-1]])
    moving = [False] * 6 + [True] * 9 + [False] * 6
    loose = spot(refs, stream, moving, anchor_gap=2)
    assert [d.label for d in loose] == ["piece"]
    assert spot(refs, stream, moving, anchor_gap=2, reject=True) == []
    whole = np.concatenate([still + long[0], long, still + long[-1]])
    moving = [False] * 6 + [True] * 16 + [False] * 6
    found = spot(refs, whole, moving, anchor_gap=2, reject=True)
    assert [d.label for d in found] == ["long"]
