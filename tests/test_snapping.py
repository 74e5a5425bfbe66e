"""Snapping of whole-body detections to the breakpoints of moving parts."""

from __future__ import annotations

import pytest

from streamrec.errors import ConfigError
from streamrec.events import Detection, Symbol
from streamrec.stages.snapping import BoundarySnapper


def sym(start: float, end: float, *, rest: bool = False, part: str = "wrist") -> Symbol:
    return Symbol(part, 1, 0, 0, start, end, 0.0, rest, 0)


def det(start: float, end: float) -> Detection:
    return Detection("wave", "body", start, end, 0.1, end + 1.0)


def test_boundaries_move_to_the_nearest_moving_breakpoint_within_the_window() -> None:
    snap = BoundarySnapper(0.4, 10.0)
    for s in [sym(0.9, 1.5), sym(1.5, 2.1), sym(2.1, 3.2), sym(1.0, 3.0, rest=True)]:
        snap.add(s)
    out = snap.snap(det(1.2, 3.0))
    assert (out.start, out.end) == (0.9, 3.2)  # 0.3 s and 0.2 s away; the still one ignored
    assert (out.label, out.score, out.decided_at) == ("wave", 0.1, 4.0)


def test_nothing_within_the_window_leaves_the_boundary() -> None:
    snap = BoundarySnapper(0.1, 10.0)
    snap.add(sym(0.5, 1.0))
    d = det(2.0, 3.0)
    assert snap.snap(d) is d


def test_a_span_that_would_collapse_is_left_as_it_was() -> None:
    snap = BoundarySnapper(0.5, 10.0)
    snap.add(sym(1.3, 1.35))
    d = det(1.0, 1.1)  # both ends move: start -> 1.3, end -> 1.35 (a valid span)
    assert snap.snap(d).start == 1.3 and snap.snap(d).end == 1.35
    snap2 = BoundarySnapper(0.5, 10.0)
    snap2.add(sym(1.3, 2.0))
    assert snap2.snap(det(1.0, 1.1)) == det(1.0, 1.1)  # 1.3 > 1.1: would reverse


def test_zero_window_disables_and_old_breakpoints_are_forgotten() -> None:
    off = BoundarySnapper(0.0, 10.0)
    off.add(sym(1.0, 2.0))
    assert off.snap(det(1.05, 2.05)) == det(1.05, 2.05)
    short = BoundarySnapper(0.2, 1.0)
    short.add(sym(1.0, 2.0))
    short.add(sym(5.0, 6.0))  # keeps breakpoints back to 6.0 - 1.0 only
    assert short.snap(det(1.1, 2.1)) == det(1.1, 2.1)
    short.reset()
    assert short.snap(det(5.1, 6.1)) == det(5.1, 6.1)


def test_ties_go_to_the_earlier_breakpoint_and_bad_options_are_refused() -> None:
    for order in ([(1.0, 4.0), (2.0, 6.0)], [(2.0, 6.0), (1.0, 4.0)]):  # decision order
        snap = BoundarySnapper(0.5, 10.0)
        for start, end in order:
            snap.add(sym(start, end, part=f"p{start}"))
        assert snap.snap(det(1.5, 5.0)).start == 1.0
    for window, keep in [(-0.1, 1.0), (float("nan"), 1.0), (0.1, float("inf"))]:
        with pytest.raises(ConfigError):
            BoundarySnapper(window, keep)
