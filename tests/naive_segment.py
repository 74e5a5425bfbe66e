"""Plain offline reference for ``docs/SEGMENTATION.md``: whole arrays, Python lists, slow.

Written from the document, section by section, without the kernel's streaming machinery,
so that agreement between the two is evidence that both follow the document.
"""

from __future__ import annotations

import itertools

import numpy as np

from streamrec.kernels.breakpoints import (
    FORCED,
    REST_OFF,
    REST_ON,
    RUN_END,
    RUN_START,
    SOFT,
)


def runs_and_fill(x: np.ndarray, times: np.ndarray, max_gap: int, max_gap_s: float):
    """Section 1: ``[(r0, e)]`` runs of one part and the gap-filled copy of ``x`` (T, 3)."""
    filled = np.array(x, dtype=np.float64)
    valid = [bool(np.all(np.isfinite(row))) for row in x]
    runs = []
    r0 = None
    last = None
    for t in range(len(x)):
        if not valid[t]:
            continue
        if last is None:
            r0 = t
        elif t - last - 1 > max_gap or times[t] - times[last] > max_gap_s:
            runs.append((r0, last))
            r0 = t
        else:
            for j in range(last + 1, t):
                w = (times[j] - times[last]) / (times[t] - times[last])
                for k in range(3):
                    filled[j, k] = x[last, k] + w * (x[t, k] - x[last, k])
        last = t
    if last is not None:
        runs.append((r0, last))
    return runs, filled


def smooth_and_velocity(filled: np.ndarray, times: np.ndarray, r0: int, e: int, h: int):
    """Section 2 on one run: dicts frame -> 3-vector."""
    s = {}
    for t in range(r0, e + 1):
        lo, hi = max(t - h, r0), min(t + h, e)
        row = []
        for k in range(3):
            acc = 0.0
            for j in range(lo, hi + 1):
                acc += filled[j, k]
            row.append(acc / (hi - lo + 1))
        s[t] = row
    v = {}
    for t in range(r0, e + 1):
        if r0 == e:
            v[t] = [0.0, 0.0, 0.0]
            continue
        a = t - 1 if t > r0 else t
        b = t + 1 if t < e else t
        v[t] = [(s[b][k] - s[a][k]) / (times[b] - times[a]) for k in range(3)]
    return s, v


def hard_boundaries(v, r0: int, e: int, v_min: float, rest_frames: int, max_segment: int):
    """Section 3: dict frame -> flags, for one run."""
    hard = {r0: RUN_START}
    hard[e] = hard.get(e, 0) | RUN_END
    still = [all(abs(c) < v_min for c in v[t]) for t in range(r0, e + 1)]
    t = 0
    n = len(still)
    while t < n:
        if not still[t]:
            t += 1
            continue
        u = t
        while u < n and still[u]:
            u += 1
        if u - t >= rest_frames:
            hard[r0 + t] = hard.get(r0 + t, 0) | REST_ON
            if u < n:
                hard[r0 + u] = hard.get(r0 + u, 0) | REST_OFF
        t = u
    last = r0
    for f in range(r0 + 1, e + 1):
        if f in hard:
            last = f
        elif f - last == max_segment:
            hard[f] = FORCED
            last = f
    return hard


def axis_breakpoints(s, v, a: int, b: int, k: int, v_min: float, var_min: float):
    """Section 4 on one axis of one piece ``a..b`` (hard at both ends): soft frames."""
    cands = []  # (frame, kind)
    for t in range(a + 1, b):
        m, pm = abs(v[t][k]) >= v_min, abs(v[t - 1][k]) >= v_min
        if m and not pm:
            cands.append((t, "start"))
        elif pm and not m:
            cands.append((t, "stop"))
        elif m and pm and v[t][k] * v[t - 1][k] < 0:
            cands.append((t, "reversal"))
    dropped = set()
    for (c0, kind0), (c1, _) in itertools.pairwise(cands):
        if kind0 not in ("start", "reversal"):
            continue
        ref = s[c0][k]
        n, acc, acc2 = 0, 0.0, 0.0
        for t in range(c0, c1 + 1):
            d = s[t][k] - ref
            n += 1
            acc += d
            acc2 += d * d
        mean = acc / n
        if acc2 / n - mean * mean < var_min:
            dropped.update((c0, c1))
    chain = [a] + [c for c, _ in cands if c not in dropped] + [b]
    kept = []
    f = chain[0]
    for i in range(1, len(chain) - 1):
        m, l_ = chain[i], chain[i + 1]
        sf, sm, sl = s[f][k], s[m][k], s[l_][k]
        if abs(sm - sf) >= abs(sl - sf) or abs(sm - sl) > abs(sf - sl):
            kept.append(m)
            f = m
    return kept


def merge(hard: dict[int, int], soft: set[int], min_gap: int):
    """Section 5 on one run: [(frame, kind)] kept, in time order."""
    hard_frames = sorted(hard)
    kept = []
    last = None
    for f in sorted(set(hard) | soft):
        if f in hard:
            kept.append((f, hard[f]))
            last = f
            continue
        if last is not None and f - last < min_gap:
            continue
        if any(f < h <= f + min_gap for h in hard_frames):
            continue
        kept.append((f, SOFT))
        last = f
    return kept


def naive_breakpoints(positions: np.ndarray, times: np.ndarray, opts, fps: float):
    """Kept breakpoints of every part: list per part of ``(frame, kind)``."""
    fr = opts.frames(fps)
    result = []
    for p in range(positions.shape[1]):
        runs, filled = runs_and_fill(
            positions[:, p, :], times, fr["max_gap"], opts.max_gap_s + 0.5 / fps
        )
        part = []
        for r0, e in runs:
            s, v = smooth_and_velocity(filled, times, r0, e, fr["h"])
            hard = hard_boundaries(v, r0, e, opts.v_min, fr["rest_frames"], fr["max_segment"])
            bounds = sorted(hard)
            soft: set[int] = set()
            for a, b in itertools.pairwise(bounds):
                for k in range(3):
                    soft.update(axis_breakpoints(s, v, a, b, k, opts.v_min, opts.var_min))
            part.extend(merge(hard, soft, fr["min_gap"]))
        result.append(part)
    return result


def naive_segments(positions: np.ndarray, times: np.ndarray, opts, fps: float):
    """``[(part, start_frame, end_frame)]`` of every segment, sorted."""
    out = []
    for p, bps in enumerate(naive_breakpoints(positions, times, opts, fps)):
        for (a, ka), (b, _) in itertools.pairwise(bps):
            if not ka & RUN_END:
                out.append((p, a, b))
    return sorted(out)
