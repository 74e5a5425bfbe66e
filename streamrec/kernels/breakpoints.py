"""Online breakpoint detection for many body parts at once (numba).

Implements ``docs/SEGMENTATION.md`` exactly (ALGORITHM.md section 1, paper section 3):
gap filling, centred smoothing, speed-change candidates, the vibration filter, the F-M-L
spatial filter per axis, rest / run / forced hard boundaries and the merge of the three
axes. Frames go in one at a time or in blocks; kept breakpoints come out as rows
``(part, frame, kind, decided_frame)``. The state lives in preallocated arrays made by
:func:`new_state`; nothing is allocated per frame. The plain reference is
``tests/naive_segment.py``.
"""

import numpy as np

from streamrec.kernels.config import jit_noalloc, jit_noalloc_inline, jit_noalloc_shared

# Breakpoint kinds (bit flags; a hard boundary may carry several).
SOFT = 1
RUN_START = 2
RUN_END = 4
REST_ON = 8
REST_OFF = 16
FORCED = 32
HARD = RUN_START | RUN_END | REST_ON | REST_OFF | FORCED

# Candidate kinds.
START = 1
STOP = 2
REVERSAL = 3

# Integer parameters.
IP_H = 0
IP_REST = 1
IP_MINGAP = 2
IP_MAXGAP = 3
IP_MAXSEG = 4
IP_RING = 5
N_IPARAMS = 6
# Float parameters.
FP_VMIN = 0
FP_VARMIN = 1
FP_MAXGAP_S = 2
N_FPARAMS = 3

# Per-part integer state.
S_RUN = 0  # 1 while a run is open
S_R0 = 1  # first frame of the run
S_LASTVALID = 2  # last valid (or filled) frame of the run
S_NEXTS = 3  # next frame to smooth
S_NEXTV = 4  # next frame to get a velocity
S_NEXTR = 5  # next frame for the rest detector
S_NEXTB = 6  # next frame for the per-axis stage
S_STILLN = 7
S_STILL0 = 8
S_INREST = 9
S_LASTHARD = 10
S_LASTKEPT = 11  # -1: none in this run
S_NPEND = 12
S_END = 13  # run end frame once known, else -1
S_AXIS = 14  # per-axis block starts here
# Per-axis integer fields (offset S_AXIS + axis * A_STRIDE).
A_VIBPEND = 0
A_VIBFRAME = 1
A_HASLAST = 2
A_LASTKIND = 3
A_F = 4
A_HASM = 5
A_M = 6
A_N = 7
A_STRIDE = 8
N_ISTATE = S_AXIS + 3 * A_STRIDE
# Per-axis float fields (offset axis * B_STRIDE).
B_VIBVAL = 0
B_FVAL = 1
B_MVAL = 2
B_REF = 3
B_SUM = 4
B_SUMSQ = 5
B_VPREV = 6
B_STRIDE = 7
N_FSTATE = 3 * B_STRIDE

# Global state.
G_FRAME = 0  # frames seen so far
G_DONE = 1  # flushed
N_GSTATE = 2


def ring_size(h: int, rest_frames: int, max_gap: int) -> int:
    """Smallest power of two that holds every frame the pipeline may still look at."""
    need = max_gap + 2 * h + rest_frames + 8
    size = 16
    while size < need:
        size *= 2
    return size


def new_state(n_parts: int, iparams: np.ndarray) -> tuple[np.ndarray, ...]:
    """Fresh state arrays ``(gstate, istate, fstate, ring_t, ring_x, ring_s, ring_v,
    ring_flag, pend)`` for ``n_parts`` parts."""
    ring = int(iparams[IP_RING])
    pend_cap = int(iparams[IP_MAXSEG]) + 2
    gstate = np.zeros(N_GSTATE, np.int64)
    istate = np.zeros((n_parts, N_ISTATE), np.int64)
    istate[:, S_LASTKEPT] = -1
    istate[:, S_END] = -1
    fstate = np.zeros((n_parts, N_FSTATE), np.float64)
    ring_t = np.zeros(ring, np.float64)
    ring_x = np.zeros((ring, n_parts, 3), np.float64)
    ring_s = np.zeros((ring, n_parts, 3), np.float64)
    ring_v = np.zeros((ring, n_parts, 3), np.float64)
    ring_flag = np.zeros((ring, n_parts), np.int64)
    pend = np.zeros((n_parts, pend_cap), np.int64)
    return gstate, istate, fstate, ring_t, ring_x, ring_s, ring_v, ring_flag, pend


def out_rows_needed(n_parts: int, iparams: np.ndarray) -> int:
    """Rows of output a single frame (or a flush) can produce at most: the kernel stops
    before a frame when fewer rows than this are left in ``out``."""
    ring = int(iparams[IP_RING])
    return n_parts * (7 * (ring + 2) + int(iparams[IP_MAXSEG]) + 2)


@jit_noalloc_inline
def _emit(out, n_out, part, frame, kind, decided):
    out[n_out, 0] = part
    out[n_out, 1] = frame
    out[n_out, 2] = kind
    out[n_out, 3] = decided
    return n_out + 1


@jit_noalloc_inline
def _emit_soft(istate, pend, p, frame):
    """Queue a soft breakpoint for the merge, sorted, each frame once."""
    n = istate[p, S_NPEND]
    i = n
    while i > 0 and pend[p, i - 1] > frame:
        i -= 1
    if i > 0 and pend[p, i - 1] == frame:
        return
    for j in range(n, i, -1):
        pend[p, j] = pend[p, j - 1]
    pend[p, i] = frame
    istate[p, S_NPEND] = n + 1


@jit_noalloc_inline
def _fml_push(istate, fstate, pend, p, k, frame, val):
    """F-M-L spatial filter: ``(frame, val)`` arrives as the next element L."""
    ia = S_AXIS + k * A_STRIDE
    fa = k * B_STRIDE
    if istate[p, ia + A_HASM] == 0:
        istate[p, ia + A_HASM] = 1
        istate[p, ia + A_M] = frame
        fstate[p, fa + B_MVAL] = val
        return
    f_val = fstate[p, fa + B_FVAL]
    m_val = fstate[p, fa + B_MVAL]
    if abs(m_val - f_val) >= abs(val - f_val) or abs(m_val - val) > abs(f_val - val):
        _emit_soft(istate, pend, p, istate[p, ia + A_M])
        istate[p, ia + A_F] = istate[p, ia + A_M]
        fstate[p, fa + B_FVAL] = m_val
    istate[p, ia + A_M] = frame
    fstate[p, fa + B_MVAL] = val


@jit_noalloc_shared
def _piece_start(istate, fstate, ring_s, slot, p, frame):
    for k in range(3):
        ia = S_AXIS + k * A_STRIDE
        istate[p, ia + A_VIBPEND] = 0
        istate[p, ia + A_HASLAST] = 0
        istate[p, ia + A_HASM] = 0
        istate[p, ia + A_F] = frame
        fstate[p, k * B_STRIDE + B_FVAL] = ring_s[slot, p, k]


@jit_noalloc_shared
def _axis_candidate(istate, fstate, pend, iparams, fparams, p, k, frame, kind, val):
    """Vibration filter on a new candidate, then hand survivors to the F-M-L filter."""
    ia = S_AXIS + k * A_STRIDE
    fa = k * B_STRIDE
    dropped = False
    if istate[p, ia + A_HASLAST] == 1:
        last_kind = istate[p, ia + A_LASTKIND]
        if last_kind == START or last_kind == REVERSAL:
            n = istate[p, ia + A_N]
            mean = fstate[p, fa + B_SUM] / n
            var = fstate[p, fa + B_SUMSQ] / n - mean * mean
            if var < fparams[FP_VARMIN]:
                istate[p, ia + A_VIBPEND] = 0
                dropped = True
    if istate[p, ia + A_VIBPEND] == 1:
        _fml_push(istate, fstate, pend, p, k, istate[p, ia + A_VIBFRAME], fstate[p, fa + B_VIBVAL])
        istate[p, ia + A_VIBPEND] = 0
    if not dropped:
        if kind == STOP:
            _fml_push(istate, fstate, pend, p, k, frame, val)
        else:
            istate[p, ia + A_VIBPEND] = 1
            istate[p, ia + A_VIBFRAME] = frame
            fstate[p, fa + B_VIBVAL] = val
    istate[p, ia + A_HASLAST] = 1
    istate[p, ia + A_LASTKIND] = kind
    istate[p, ia + A_N] = 1
    fstate[p, fa + B_REF] = val
    fstate[p, fa + B_SUM] = 0.0
    fstate[p, fa + B_SUMSQ] = 0.0


@jit_noalloc_shared
def _axis_piece_end(istate, fstate, pend, p, k, frame, val):
    ia = S_AXIS + k * A_STRIDE
    fa = k * B_STRIDE
    if istate[p, ia + A_VIBPEND] == 1:
        _fml_push(istate, fstate, pend, p, k, istate[p, ia + A_VIBFRAME], fstate[p, fa + B_VIBVAL])
        istate[p, ia + A_VIBPEND] = 0
    if istate[p, ia + A_HASM] == 1:
        _fml_push(istate, fstate, pend, p, k, frame, val)
        istate[p, ia + A_HASM] = 0
    istate[p, ia + A_HASLAST] = 0


@jit_noalloc_inline
def _merge_decide(istate, pend, iparams, out, n_out, p, frame, decided):
    """Decide queued soft breakpoints that nothing can remove any more (frame not hard)."""
    w = frame + 1
    for k in range(3):
        ia = S_AXIS + k * A_STRIDE
        if istate[p, ia + A_VIBPEND] == 1 and istate[p, ia + A_VIBFRAME] < w:
            w = istate[p, ia + A_VIBFRAME]
        if istate[p, ia + A_HASM] == 1 and istate[p, ia + A_M] < w:
            w = istate[p, ia + A_M]
    min_gap = iparams[IP_MINGAP]
    n = istate[p, S_NPEND]
    i = 0
    while i < n and pend[p, i] < w and pend[p, i] + min_gap <= frame:
        b = pend[p, i]
        last = istate[p, S_LASTKEPT]
        if last < 0 or b - last >= min_gap:
            n_out = _emit(out, n_out, p, b, SOFT, decided)
            istate[p, S_LASTKEPT] = b
        i += 1
    if i > 0:
        for j in range(i, n):
            pend[p, j - i] = pend[p, j]
        istate[p, S_NPEND] = n - i
    return n_out


@jit_noalloc_shared
def _merge_hard(istate, pend, iparams, out, n_out, p, frame, kind, decided):
    """A hard boundary: settle every queued soft breakpoint, then keep the boundary."""
    min_gap = iparams[IP_MINGAP]
    for i in range(istate[p, S_NPEND]):
        b = pend[p, i]
        if frame - b <= min_gap:
            continue
        last = istate[p, S_LASTKEPT]
        if last < 0 or b - last >= min_gap:
            n_out = _emit(out, n_out, p, b, SOFT, decided)
            istate[p, S_LASTKEPT] = b
    istate[p, S_NPEND] = 0
    n_out = _emit(out, n_out, p, frame, kind, decided)
    istate[p, S_LASTKEPT] = frame
    istate[p, S_LASTHARD] = frame
    return n_out


@jit_noalloc_inline
def _stage_b(st, iparams, fparams, out, n_out, p, decided):
    """Per-axis candidates, filters and merge for the part's next frame."""
    istate, fstate, _, _, ring_s, ring_v, ring_flag, pend = st
    mask = iparams[IP_RING] - 1
    f = istate[p, S_NEXTB]
    slot = f & mask
    fl = ring_flag[slot, p]
    vmin = fparams[FP_VMIN]
    if fl & RUN_START:
        _piece_start(istate, fstate, ring_s, slot, p, f)
        for k in range(3):
            fstate[p, k * B_STRIDE + B_VPREV] = ring_v[slot, p, k]
        istate[p, S_LASTKEPT] = -1
        istate[p, S_NPEND] = 0
        n_out = _merge_hard(istate, pend, iparams, out, n_out, p, f, fl, decided)
        istate[p, S_NEXTB] = f + 1
        return n_out
    if (fl & HARD) == 0 and f - istate[p, S_LASTHARD] >= iparams[IP_MAXSEG]:
        fl |= FORCED
        ring_flag[slot, p] = fl
    hard = (fl & HARD) != 0
    for k in range(3):
        ia = S_AXIS + k * A_STRIDE
        fa = k * B_STRIDE
        v = ring_v[slot, p, k]
        vp = fstate[p, fa + B_VPREV]
        mv = abs(v) >= vmin
        pmv = abs(vp) >= vmin
        kind = 0
        if mv and not pmv:
            kind = START
        elif pmv and not mv:
            kind = STOP
        elif mv and pmv and v * vp < 0.0:
            kind = REVERSAL
        val = ring_s[slot, p, k]
        if istate[p, ia + A_HASLAST] == 1:
            d = val - fstate[p, fa + B_REF]
            istate[p, ia + A_N] += 1
            fstate[p, fa + B_SUM] += d
            fstate[p, fa + B_SUMSQ] += d * d
        if hard:
            _axis_piece_end(istate, fstate, pend, p, k, f, val)
        elif kind != 0:
            _axis_candidate(istate, fstate, pend, iparams, fparams, p, k, f, kind, val)
        fstate[p, fa + B_VPREV] = v
    if hard:
        n_out = _merge_hard(istate, pend, iparams, out, n_out, p, f, fl, decided)
        if (fl & RUN_END) == 0:
            _piece_start(istate, fstate, ring_s, slot, p, f)
    else:
        n_out = _merge_decide(istate, pend, iparams, out, n_out, p, f, decided)
    istate[p, S_NEXTB] = f + 1
    return n_out


@jit_noalloc_inline
def _rest_detect(istate, ring_v, ring_flag, iparams, fparams, p):
    """Mark REST_ON / REST_OFF for the part's next frame with a velocity."""
    mask = iparams[IP_RING] - 1
    c = istate[p, S_NEXTR]
    slot = c & mask
    vmin = fparams[FP_VMIN]
    if c == istate[p, S_R0]:
        istate[p, S_STILLN] = 0
        istate[p, S_INREST] = 0
    still = True
    for k in range(3):
        if abs(ring_v[slot, p, k]) >= vmin:
            still = False
    if still:
        if istate[p, S_STILLN] == 0:
            istate[p, S_STILL0] = c
        istate[p, S_STILLN] += 1
        if istate[p, S_STILLN] == iparams[IP_REST]:
            ring_flag[istate[p, S_STILL0] & mask, p] |= REST_ON
            istate[p, S_INREST] = 1
    else:
        if istate[p, S_INREST] == 1:
            ring_flag[slot, p] |= REST_OFF
            istate[p, S_INREST] = 0
        istate[p, S_STILLN] = 0
    istate[p, S_NEXTR] = c + 1


@jit_noalloc_inline
def _smooth(istate, ring_t, ring_x, ring_s, iparams, p, hi_limit):
    """Smoothed position of the part's next frame, window clipped to ``r0..hi_limit``."""
    mask = iparams[IP_RING] - 1
    h = iparams[IP_H]
    c = istate[p, S_NEXTS]
    lo = max(c - h, istate[p, S_R0])
    hi = min(c + h, hi_limit)
    slot = c & mask
    for k in range(3):
        acc = 0.0
        for j in range(lo, hi + 1):
            acc += ring_x[j & mask, p, k]
        ring_s[slot, p, k] = acc / (hi - lo + 1)
    istate[p, S_NEXTS] = c + 1


@jit_noalloc_inline
def _velocity(istate, ring_t, ring_s, ring_v, ring_flag, iparams, p, end):
    """Velocity of the part's next frame (``end`` = run end or -1 while open)."""
    mask = iparams[IP_RING] - 1
    c = istate[p, S_NEXTV]
    r0 = istate[p, S_R0]
    slot = c & mask
    if c == r0 and c == end:
        for k in range(3):
            ring_v[slot, p, k] = 0.0
    else:
        lo = c - 1 if c > r0 else c
        hi = c + 1 if c != end else c
        dt = ring_t[hi & mask] - ring_t[lo & mask]
        for k in range(3):
            ring_v[slot, p, k] = (ring_s[hi & mask, p, k] - ring_s[lo & mask, p, k]) / dt
    ring_flag[slot, p] = RUN_START if c == r0 else 0
    istate[p, S_NEXTV] = c + 1


@jit_noalloc_inline
def _advance(st, iparams, fparams, out, n_out, p, decided):
    """Run every stage of the part as far as the filled frames allow (run still open).

    ``st`` is the state tuple ``(istate, fstate, ring_t, ring_x, ring_s, ring_v, ring_flag,
    pend)``."""
    istate, _, ring_t, ring_x, ring_s, ring_v, ring_flag, _ = st
    h = iparams[IP_H]
    d = iparams[IP_REST] - 1
    k = istate[p, S_LASTVALID]
    while istate[p, S_NEXTS] + h <= k:
        _smooth(istate, ring_t, ring_x, ring_s, iparams, p, k)
    while istate[p, S_NEXTV] + 2 <= istate[p, S_NEXTS]:
        _velocity(istate, ring_t, ring_s, ring_v, ring_flag, iparams, p, -1)
    while istate[p, S_NEXTR] < istate[p, S_NEXTV]:
        _rest_detect(istate, ring_v, ring_flag, iparams, fparams, p)
    while istate[p, S_NEXTB] + d < istate[p, S_NEXTR]:
        n_out = _stage_b(st, iparams, fparams, out, n_out, p, decided)
    return n_out


@jit_noalloc_shared
def _end_run(st, iparams, fparams, out, n_out, p, decided):
    """Close the part's run at its last valid frame and drain every stage."""
    istate, _, ring_t, ring_x, ring_s, ring_v, ring_flag, _ = st
    mask = iparams[IP_RING] - 1
    e = istate[p, S_LASTVALID]
    while istate[p, S_NEXTS] <= e:
        _smooth(istate, ring_t, ring_x, ring_s, iparams, p, e)
    while istate[p, S_NEXTV] <= e:
        _velocity(istate, ring_t, ring_s, ring_v, ring_flag, iparams, p, e)
    while istate[p, S_NEXTR] <= e:
        _rest_detect(istate, ring_v, ring_flag, iparams, fparams, p)
    ring_flag[e & mask, p] |= RUN_END
    while istate[p, S_NEXTB] <= e:
        n_out = _stage_b(st, iparams, fparams, out, n_out, p, decided)
    istate[p, S_RUN] = 0
    return n_out


@jit_noalloc_inline
def _start_run(istate, p, g):
    istate[p, S_RUN] = 1
    istate[p, S_R0] = g
    istate[p, S_LASTVALID] = g
    istate[p, S_NEXTS] = g
    istate[p, S_NEXTV] = g
    istate[p, S_NEXTR] = g
    istate[p, S_NEXTB] = g
    istate[p, S_LASTHARD] = g
    istate[p, S_LASTKEPT] = -1
    istate[p, S_NPEND] = 0


@jit_noalloc
def segment_frames(
    positions,
    times,
    iparams,
    fparams,
    gstate,
    istate,
    fstate,
    ring_t,
    ring_x,
    ring_s,
    ring_v,
    ring_flag,
    pend,
    out,
):
    """Feed frames ``positions`` (n, P, 3) at ``times`` (n,); write kept breakpoints to ``out``.

    Returns ``(frames consumed, rows written)``. It stops early, before a frame, when
    ``out`` could overflow: call again with the remaining frames.
    """
    st = (istate, fstate, ring_t, ring_x, ring_s, ring_v, ring_flag, pend)
    mask = iparams[IP_RING] - 1
    max_gap = iparams[IP_MAXGAP]
    max_gap_s = fparams[FP_MAXGAP_S]
    n_parts = positions.shape[1]
    per_frame = n_parts * (7 * (mask + 3) + iparams[IP_MAXSEG] + 2)
    n_out = 0
    for i in range(positions.shape[0]):
        if n_out + per_frame > out.shape[0]:
            return i, n_out
        g = gstate[G_FRAME]
        t = times[i]
        ring_t[g & mask] = t
        for p in range(n_parts):
            x0 = positions[i, p, 0]
            x1 = positions[i, p, 1]
            x2 = positions[i, p, 2]
            valid = np.isfinite(x0) and np.isfinite(x1) and np.isfinite(x2)
            running = istate[p, S_RUN] == 1
            if running:
                a = istate[p, S_LASTVALID]
                # The gap a+1..g-1 (valid) or a+1..g and beyond (invalid) is too long to fill.
                missing = g - a - 1 if valid else g - a
                too_long = missing > max_gap or t - ring_t[a & mask] > max_gap_s
                if too_long:
                    n_out = _end_run(st, iparams, fparams, out, n_out, p, g)
                    running = False
                elif valid and g - a > 1:
                    ta = ring_t[a & mask]
                    span = t - ta
                    for j in range(a + 1, g):
                        w = (ring_t[j & mask] - ta) / span
                        for k in range(3):
                            xa = ring_x[a & mask, p, k]
                            ring_x[j & mask, p, k] = xa + w * (positions[i, p, k] - xa)
            if not valid:
                continue
            ring_x[g & mask, p, 0] = x0
            ring_x[g & mask, p, 1] = x1
            ring_x[g & mask, p, 2] = x2
            if not running:
                _start_run(istate, p, g)
            istate[p, S_LASTVALID] = g
            n_out = _advance(st, iparams, fparams, out, n_out, p, g)
        gstate[G_FRAME] = g + 1
    return positions.shape[0], n_out


@jit_noalloc
def segment_flush(
    iparams, fparams, gstate, istate, fstate, ring_t, ring_x, ring_s, ring_v, ring_flag, pend, out
):
    """End of stream: close every open run. Returns rows written."""
    st = (istate, fstate, ring_t, ring_x, ring_s, ring_v, ring_flag, pend)
    n_out = 0
    decided = gstate[G_FRAME] - 1
    for p in range(istate.shape[0]):
        if istate[p, S_RUN] == 1:
            n_out = _end_run(st, iparams, fparams, out, n_out, p, decided)
    gstate[G_DONE] = 1
    return n_out
