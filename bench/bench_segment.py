"""Benchmark: online breakpoint segmentation throughput, per-frame cost and decision latency.

Run ``python bench/bench_segment.py``. It builds a 24-marker 120 Hz recording of at least
``--seconds`` (default 60) from :func:`streamrec.synth.synthesize_session` (or, if that
package is not importable, :func:`streamrec.testing.random_motion`), warms up numba, then
prints:

a. one-call segmentation (``Segmenter.update_block`` + ``flush``) in frames/s, median of
   ``--repeats`` runs (target: >= 200,000 frames/s for 24 markers);
b. the numba kernel alone (``kernels.breakpoints.segment_frames`` + ``segment_flush`` on the
   arrays ``update_block`` passes it), so the Python overhead is visible;
c. frame-by-frame ``Segmenter.update``: median and p99 microseconds per frame;
d. whether frame-by-frame feeding gives exactly the one-call segments;
e. decision latency ``decided_frame - frame`` of every breakpoint, soft and hard, against
   the structural minimum ``SegmenterOptions().min_latency_frames(fps)``;

and (a)/(b) again on the MSRC-12 sequences in ``/work/shared/data/msrc12_subset`` (20 Kinect
joints at 30 Hz, concatenated), if that folder exists. Timings use ``time.perf_counter``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.events import Segment  # noqa: E402
from streamrec.kernels import breakpoints as kb  # noqa: E402
from streamrec.recording import Recording  # noqa: E402
from streamrec.stages.segmenter import Segmenter, SegmenterOptions  # noqa: E402

MSRC12_DIR = Path("/work/shared/data/msrc12_subset")
TARGET_FPS = 200_000


def concat(recordings: list[Recording], name: str) -> Recording:
    """Recordings one after another; each starts one nominal frame after the last ended."""
    pos, times, t0 = [], [], 0.0
    for rec in recordings:
        times.append(rec.times - rec.times[0] + t0)
        pos.append(rec.positions)
        t0 = times[-1][-1] + 1.0 / rec.fps
    first = recordings[0]
    return Recording(
        np.concatenate(pos), np.concatenate(times), first.markers, first.fps, name=name
    )


def synthetic_recording(seconds: float) -> tuple[Recording, str]:
    """At least ``seconds`` of 24 markers at 120 Hz, and a description of where it came from."""
    try:
        from streamrec.synth import synthesize_session
    except ImportError as exc:
        from streamrec.testing import random_motion

        n = int(np.ceil(seconds * 120.0))
        rec = random_motion(0, n_frames=n, n_parts=24)
        return rec, f"streamrec.testing.random_motion(0, {n}, n_parts=24) (synth: {exc})"
    recs, total, seed = [], 0.0, 0
    while total < seconds:
        rec, _ = synthesize_session(seed, fps=120.0)
        recs.append(rec)
        total += rec.duration
        seed += 1
    src = f"streamrec.synth.synthesize_session(seed) for seeds 0..{seed - 1}"
    return (recs[0] if len(recs) == 1 else concat(recs, "synth-tiled")), src


def msrc12_recording() -> Recording | None:
    if not MSRC12_DIR.is_dir():
        return None
    from streamrec.formats.datasets import read_msrc12

    files = sorted(MSRC12_DIR.glob("*.csv"))
    if not files:
        return None
    return concat([read_msrc12(f) for f in files], f"msrc12 ({len(files)} sequences)")


def one_call(rec: Recording, keep: bool = False) -> tuple[list[Segment], Segmenter]:
    seg = Segmenter(rec.markers, rec.fps, keep_breakpoints=keep)
    out = seg.update_block(rec.positions, rec.times)
    out.extend(seg.flush())
    return out, seg


def time_one_call(rec: Recording, repeats: int) -> list[float]:
    """Seconds per ``update_block`` + ``flush`` over the whole recording (fresh segmenter)."""
    runs = []
    for _ in range(repeats):
        seg = Segmenter(rec.markers, rec.fps)
        t0 = time.perf_counter()
        seg.update_block(rec.positions, rec.times)
        seg.flush()
        runs.append(time.perf_counter() - t0)
    return runs


def time_kernel(rec: Recording, repeats: int) -> tuple[list[float], int]:
    """Seconds per kernel pass over the recording, as ``update_block`` calls it; rows out."""
    opts = SegmenterOptions()
    ip, fp = opts.kernel_params(rec.fps)
    n = len(rec.markers)
    parts = np.ascontiguousarray(rec.positions, dtype=np.float64)
    times = np.array(rec.times, dtype=np.float64)
    out = np.empty((kb.out_rows_needed(n, ip) + (1 << 15), 4), np.int64)
    runs, rows = [], 0
    for _ in range(repeats):
        state = kb.new_state(n, ip)
        rows = 0
        t0 = time.perf_counter()
        done = 0
        while done < times.size:
            used, r = kb.segment_frames(parts[done:], times[done:], ip, fp, *state, out)
            done += used
            rows += r
        rows += kb.segment_flush(ip, fp, *state, out)
        runs.append(time.perf_counter() - t0)
    return runs, rows


def frame_by_frame(rec: Recording) -> tuple[list[Segment], np.ndarray, Segmenter]:
    """Segments from ``update`` per frame, and the seconds each call took."""
    seg = Segmenter(rec.markers, rec.fps, keep_breakpoints=True)
    out: list[Segment] = []
    cost = np.empty(rec.times.size)
    pos, times = rec.positions, rec.times.tolist()
    clock = time.perf_counter
    for i, t in enumerate(times):
        t0 = clock()
        got = seg.update(pos[i], t)
        cost[i] = clock() - t0
        out.extend(got)
    out.extend(seg.flush())
    return out, cost, seg


def compare(a: list[Segment], b: list[Segment]) -> tuple[bool, str]:
    """Exactly the same segments, in the same order, with identical positions and times?"""
    if len(a) != len(b):
        return False, f"{len(a)} vs {len(b)} segments"
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        same = (
            (x.part, x.start_frame, x.end_frame, x.decided_frame, x.rest, x.start, x.end)
            == (y.part, y.start_frame, y.end_frame, y.decided_frame, y.rest, y.start, y.end)
            and np.array_equal(x.positions, y.positions, equal_nan=True)
            and np.array_equal(x.times, y.times)
        )
        if not same:
            return False, (
                f"segment {i} differs: {x.part} {x.start_frame}-{x.end_frame} "
                f"decided {x.decided_frame} vs {y.part} {y.start_frame}-{y.end_frame} "
                f"decided {y.decided_frame}"
            )
    return True, f"{len(a)} segments identical (part, frames, decided, rest, positions, times)"


def warm_up() -> float:
    """Compile (or load from cache) the kernels on a small recording; seconds taken."""
    from streamrec.testing import random_motion

    rec = random_motion(1, n_frames=400, n_parts=2)
    t0 = time.perf_counter()
    one_call(rec)
    seg = Segmenter(rec.markers, rec.fps)
    for i in range(50):
        seg.update(rec.positions[i], float(rec.times[i]))
    seg.flush()
    return time.perf_counter() - t0


def print_throughput(rec: Recording, repeats: int, target: bool) -> None:
    n = rec.times.size
    rows = [
        ("(a) update_block + flush", time_one_call(rec, repeats)),
        ("(b) kernel alone", time_kernel(rec, repeats)[0]),
    ]
    head = (
        f"{'':<26} {'frames/s':>12} {'ms / pass':>10} {'min ms':>8} {'max ms':>8} "
        f"{'us / frame':>11}"
    )
    print(head)
    print("-" * len(head))
    for name, runs in rows:
        sec = statistics.median(runs)
        print(
            f"{name:<26} {n / sec:>12,.0f} {sec * 1e3:>10.2f} {min(runs) * 1e3:>8.2f} "
            f"{max(runs) * 1e3:>8.2f} {sec / n * 1e6:>11.3f}"
        )
    one, kern = (statistics.median(r) for _, r in rows)
    segments, seg = one_call(rec, keep=True)
    lengths = np.array([s.n_frames for s in segments])
    overhead = one - kern
    print(
        f"Python overhead of update_block: {overhead * 1e3:.2f} ms per pass ({overhead / one:.0%}"
        f" of (a)), {overhead / max(1, len(segments)) * 1e6:.1f} us per segment emitted; "
        f"median of {repeats} passes"
    )
    print(
        f"output: {len(seg.breakpoints):,} breakpoints, {len(segments):,} segments "
        f"({len(segments) / n:.2f} per frame; median {np.median(lengths):.0f} frames = "
        f"{np.median(lengths) / rec.fps * 1e3:.0f} ms long, per part "
        f"{len(segments) / len(rec.markers) / rec.duration:.2f} segments/s)"
    )
    if target:
        ok = n / one >= TARGET_FPS
        print(f"target >= {TARGET_FPS:,} frames/s for 24 markers: {'met' if ok else 'NOT met'}")


def latency_table(seg: Segmenter, rec: Recording) -> None:
    fps = rec.fps
    opts = seg.options
    min_lat = opts.min_latency_frames(fps)
    fr = opts.frames(fps)
    times = rec.times
    last = rec.times.size - 1
    groups: dict[str, list[tuple[int, float]]] = {}
    at_flush = 0
    for bp in seg.breakpoints:
        if bp.decided_frame >= last:  # confirmed by flush at the end of the stream
            at_flush += 1
            continue
        lat = bp.decided_frame - bp.frame
        ms = (times[bp.decided_frame] - times[bp.frame]) * 1e3
        if bp.kind & kb.SOFT:
            groups.setdefault("soft", []).append((lat, ms))
        else:
            groups.setdefault("hard (all)", []).append((lat, ms))
            for name in bp.kinds:
                groups.setdefault(f"  hard: {name}", []).append((lat, ms))
    print(
        f"structural minimum SegmenterOptions().min_latency_frames({fps:g}) = {min_lat} frames "
        f"({min_lat / fps * 1e3:.0f} ms): h={fr['h']} + 1 + rest_frames-1={fr['rest_frames'] - 1}"
    )
    head = (
        f"{'breakpoints':<20} {'n':>6} {'median':>7} {'p90':>6} {'max':>6} {'min':>5} "
        f"{'<min':>5} {'median ms':>10} {'p90 ms':>8} {'max ms':>8}"
    )
    print(head)
    print("-" * len(head))
    order = ["soft", "hard (all)", *sorted(k for k in groups if k.startswith("  "))]
    for name in order:
        if name not in groups:
            continue
        lat = np.array([x[0] for x in groups[name]])
        ms = np.array([x[1] for x in groups[name]])
        print(
            f"{name:<20} {lat.size:>6} {np.median(lat):>7.0f} {np.percentile(lat, 90):>6.0f} "
            f"{lat.max():>6} {lat.min():>5} {(lat < min_lat).sum():>5} {np.median(ms):>10.0f} "
            f"{np.percentile(ms, 90):>8.0f} {ms.max():>8.0f}"
        )
    print(
        "latency = decided_frame - frame in frames (ms from the frame times; a hard boundary may\n"
        "carry several kinds, so the kinds add up to more than 'hard (all)'); '<min': how many\n"
        f"are below the structural minimum; {at_flush} breakpoints confirmed by flush() at the\n"
        "end of the stream are left out. A breakpoint can have less than the minimum when a\n"
        "long gap ends its run: the run is closed and drained once the gap exceeds max_gap\n"
        f"({fr['max_gap']} frames), so RUN_END is decided max_gap+1 frames after it. A short\n"
        "(filled) gap delays decisions by up to its length: frames after it wait for the fill."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="least recording length")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    t0 = time.perf_counter()
    rec, source = synthetic_recording(args.seconds)
    t_build = time.perf_counter() - t0
    n = rec.times.size
    nan_share = float(np.isnan(rec.positions[..., 0]).mean())
    print(f"data: {source}  (built in {t_build:.1f} s)")
    print(
        f"      {n:,} frames x {len(rec.markers)} markers at {rec.fps:g} Hz nominal, "
        f"{rec.duration:.1f} s, {nan_share:.2%} of marker samples missing"
    )
    print(f"warm-up (numba compile or cache load): {warm_up():.1f} s\n")

    print(f"== throughput, {rec.name}: {len(rec.markers)} markers at {rec.fps:g} Hz ==")
    print_throughput(rec, args.repeats, target=len(rec.markers) == 24)

    print("\n== (c) frame-by-frame Segmenter.update ==")
    block_segments, block_seg = one_call(rec, keep=True)
    fbf_segments, cost, fbf_seg = frame_by_frame(rec)
    us = cost * 1e6
    print(
        f"per frame: median {np.median(us):.2f} us, p99 {np.percentile(us, 99):.2f} us, "
        f"max {us.max():.0f} us, mean {us.mean():.2f} us -> {n / cost.sum():,.0f} frames/s"
    )

    print("\n== (d) frame-by-frame == one call ==")
    same, detail = compare(block_segments, fbf_segments)
    same_bp = block_seg.breakpoints == fbf_seg.breakpoints
    print(f"segments: {'EQUAL' if same else 'DIFFERENT'}: {detail}")
    print(
        f"breakpoints: {'EQUAL' if same_bp else 'DIFFERENT'} "
        f"({len(block_seg.breakpoints)} one call, {len(fbf_seg.breakpoints)} frame by frame)"
    )

    print("\n== (e) decision latency (default options) ==")
    n_soft = sum(1 for b in block_seg.breakpoints if b.kind & kb.SOFT)
    print(
        f"{len(block_seg.breakpoints)} breakpoints over {len(rec.markers)} parts "
        f"({n_soft} soft), {len(block_segments)} segments"
    )
    latency_table(block_seg, rec)

    real = msrc12_recording()
    print()
    if real is None:
        print(f"== MSRC-12: skipped, {MSRC12_DIR} is absent (or holds no .csv) ==")
        return
    print(
        f"== throughput, {real.name}: {len(real.markers)} joints at {real.fps:g} Hz, "
        f"{real.times.size:,} frames, {real.times[-1]:.1f} s concatenated =="
    )
    print_throughput(real, args.repeats, target=False)


if __name__ == "__main__":
    main()
