"""Plain, slow restatement of the spotter's decision rules on symbol indices.

No clock, ring, incremental CDP or replay machinery: for each restart point the whole
CDP table of the rest of the string is recomputed with ``naive_cdp`` and the stream is
walked symbol by symbol; the end of the string confirms what is pending (flush). Returns
``(ref, start, end, score)`` per detection, indices 0-based and inclusive.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import naive_cdp


@dataclass(frozen=True)
class Cand:
    ref: int
    start: int
    end: int
    score: float
    ref_len: int

    @property
    def span(self) -> int:
        return self.end - self.start + 1


def beats(c: Cand, d: Cand) -> bool:
    """Lower score; then longer span; then longer reference; then earlier end; then
    earlier reference."""
    if c.score != d.score:
        return c.score < d.score
    if c.span != d.span:
        return c.span > d.span
    if c.ref_len != d.ref_len:
        return c.ref_len > d.ref_len
    if c.end != d.end:
        return c.end < d.end
    return c.ref < d.ref


def overlaps(c: Cand, d: Cand) -> bool:
    return c.start <= d.end and d.start <= c.end


def naive_spot(
    x: Sequence[int],
    refs: Sequence[Sequence[int]],
    thresholds: Sequence[float],
    *,
    mode: str = "spotting",
    horizon: int = 2,
    min_len: int = 1,
) -> list[tuple[int, int, int, float]]:
    out: list[tuple[int, int, int, float]] = []
    order = functools.cmp_to_key(lambda a, b: -1 if beats(a, b) else (1 if beats(b, a) else 0))
    restart = 0
    while restart < len(x):
        tail = list(x[restart:])
        tables = [naive_cdp.cdp_scores(tail, ref) for ref in refs]
        pending: list[Cand] = []
        confirmed = None
        for k in range(restart, len(x)):
            cands = []
            for r, ref in enumerate(refs):
                score, start = tables[r][k - restart]
                if score == math.inf or score > thresholds[r]:
                    continue
                c = Cand(r, start + restart, k, score, len(ref))
                if c.span >= min_len:
                    cands.append(c)
            cands.sort(key=order)
            if mode == "sequential":
                if cands and (not pending or cands[0].score < pending[0].score):
                    pending = [cands[0]]
            else:
                for c in cands:
                    rivals = [p for p in pending if overlaps(c, p)]
                    if all(beats(c, p) for p in rivals):
                        pending = [p for p in pending if not overlaps(c, p)] + [c]
            ripe = [p for p in pending if k - p.end >= horizon]
            if ripe:
                confirmed = min(ripe, key=lambda p: p.end)
                break
        if confirmed is None:
            if not pending:
                break
            confirmed = min(pending, key=lambda p: p.end)
        out.append((confirmed.ref, confirmed.start, confirmed.end, confirmed.score))
        restart = confirmed.end + 1
    return out
