"""Benchmark: the whole recognizer on a 24-marker 120 Hz synthetic stream.

Run ``python bench/bench_recognize.py``. It trains a model with default options on
``streamrec.synth.synthesize_session(seed)`` for ``--train`` seeds (default 0-2), builds a
test stream of at least ``--seconds`` (default 120) from unseen seeds (100, 101, ...),
warms up numba, then prints:

a. ``recognize(model, positions, times)`` throughput in frames/s: the least time of
   ``--repeats`` runs (and their median) (target: >= 120,000 frames/s on one core);
b. the per-frame cost of the incremental ``Recognizer.update`` (one frame per call):
   median and p99 microseconds, of the better of two passes (target: median <= 20 µs);
   then, for every method (``--methods``, default pose, body, parts), the batch cost per
   frame (one ``recognize`` call) beside the frame-by-frame mean and p99 in the same run,
   and their ratios (issue 28's targets: mean within 2x, p99 within 5x of the batch);
   the pose method twice: with every event, and motions only (no segments: as the live
   pipeline runs it where no sink wants segment events); and a capture stage's model (one
   take of three repetitions an exercise, so tempo variants of its few examples) with
   none, one and two tempo steps: what the variants cost a live frame;
c. symbol nearest-neighbour search on the test stream's segments: total time of
   ``Codebook.symbolize(..., exact_search="pruned")`` (lower bounds + early abandoning in
   ``SegmentIndex.nearest``) against ``exact_search="brute"`` on the same segments, in
   ``--repeats`` alternating rounds (least time of each), their ratio (target: pruned
   >= 10x less time) and whether they agree;
d. a cProfile summary (top 15 functions by own time) of one ``recognize`` call;
e. what the frames frame by frame cost, by what they do (pose method, every event and
   motions only): no work of a step; the pose of a grid step; its distances; a half of
   its decoder step; its decisions (a replay of the steps since, where one is decided);
   segments closed (a nearest-neighbour search each). Each class's share of the frames,
   mean and p99: what the p99 of (b) is made of (issue 28).

Timings use ``time.perf_counter`` / ``perf_counter_ns`` on one thread.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import statistics
import sys
import time
import warnings
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.model import Model  # noqa: E402
from streamrec.model_options import PoseMethodOptions  # noqa: E402
from streamrec.recognizer import Recognizer, recognize  # noqa: E402
from streamrec.recording import Recording  # noqa: E402
from streamrec.stages import symbolizer  # noqa: E402
from streamrec.stages.distance import SegmentIndex  # noqa: E402
from streamrec.synth import synthesize_session  # noqa: E402
from streamrec.training.trainer import TrainOptions, part_segments, train  # noqa: E402

TARGET_FPS = 120_000
TARGET_UPDATE_US = 20.0
TARGET_NN_RATIO = 10.0


def verdict(ok: bool) -> str:
    return "meets target" if ok else "MISSES target"


def test_stream(seconds: float) -> tuple[Recording, list[int]]:
    """Unseen sessions (seeds 100, 101, ...) one after another, at least ``seconds`` long."""
    recs: list[Recording] = []
    seeds: list[int] = []
    total = 0.0
    while total < seconds:
        seed = 100 + len(seeds)
        rec, _ = synthesize_session(seed, fps=120.0)
        recs.append(rec)
        seeds.append(seed)
        total += rec.duration
    pos, times, t0 = [], [], 0.0
    for rec in recs:
        times.append(rec.times - rec.times[0] + t0)
        pos.append(rec.positions)
        t0 = times[-1][-1] + 1.0 / rec.fps
    first = recs[0]
    stream = Recording(
        np.concatenate(pos), np.concatenate(times), first.markers, first.fps, name="synth-test"
    )
    return stream, seeds


def bench_recognize(model: Model, rec: Recording, repeats: int) -> tuple[float, float, int]:
    runs = []
    n_events = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        events = recognize(model, rec.positions, rec.times)
        runs.append(time.perf_counter() - t0)
        n_events = len(events)
    return min(runs), statistics.median(runs), n_events


def bench_update(
    model: Model, rec: Recording, method: str | None = None, symbols: bool = True
) -> np.ndarray:
    r = Recognizer(model, method=method, symbols=symbols)
    pos, times = rec.positions, rec.times.tolist()
    cost = np.empty(rec.n_frames, np.int64)
    clock = time.perf_counter_ns
    for i in range(rec.n_frames):
        frame = pos[i]
        t0 = clock()
        r.update(frame, times[i])
        cost[i] = clock() - t0
    r.flush()
    return cost / 1000.0


def bench_methods(model: Model, rec: Recording, methods: list[str], repeats: int) -> None:
    """Batch against frame by frame, per method, side by side in one run."""
    print(
        "   method         | batch µs/frame | frame by frame mean / p50 / p99 µs | mean / p99 ratio"
    )
    rows = [(m, True) for m in methods]
    if "pose" in methods:  # (as the live pipeline runs it where no sink wants segments)
        rows.insert(methods.index("pose") + 1, ("pose", False))
    for method, symbols in rows:
        name = method if symbols else f"{method} (motions)"
        bench_row(name, model, rec, method, symbols, repeats)


def bench_row(
    name: str, model: Model, rec: Recording, method: str, symbols: bool, repeats: int
) -> None:
    """One row of :func:`bench_methods`: ``model``'s batch cost beside frame by frame."""
    kw = {"method": method, "symbols": symbols}
    recognize(model, rec.positions[:2400], rec.times[:2400], **kw)  # warm-up
    batch = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        recognize(model, rec.positions, rec.times, **kw)
        batch = min(batch, time.perf_counter() - t0)
    per = 1e6 * batch / rec.n_frames
    cost = min((bench_update(model, rec, method, symbols) for _ in range(2)),
               key=lambda c: float(c.mean()))  # fmt: skip
    mean, p50, p99 = float(cost.mean()), float(np.median(cost)), float(np.percentile(cost, 99))
    ok = mean <= 2 * per and p99 <= 5 * per
    print(
        f"   {name:14s} | {per:14.1f} | {mean:8.1f} / {p50:6.1f} / {p99:7.1f}"
        f"{'':11s} | {mean / per:4.1f}x / {p99 / per:5.1f}x  {verdict(ok)}"
    )


def bench_stage_take(rec: Recording, repeats: int) -> None:
    """A capture stage's model (one take, three repetitions of each exercise: few examples,
    so tempo variants, ``tempo_steps`` 2) beside the same without variants and with one
    step, pose method, motions only: what the variants cost a live frame."""
    take = synthesize_session(1000, reps=(3, 3), fps=120.0)
    print("   a capture stage's model (one take, 3 repetitions an exercise), pose (motions), "
          "with tempo_steps 0 / 1 / 2 (the default):")  # fmt: skip
    for steps in (0, 1, 2):
        pose = PoseMethodOptions(tempo_steps=steps)
        model = train([take], TrainOptions(methods=("pose",), pose=pose))
        name = f"{steps}: {len(model.pose.references)} refs"
        bench_row(name, model, rec, "pose", False, repeats)


def _queries(model: Model, segs: list[Any]) -> list[tuple[SegmentIndex, np.ndarray]]:
    """Each segment as its part's codebook searches it: the codebook's ``SegmentIndex`` and
    the query after the codebook's own preprocessing (resampling, if the model does it)."""
    resample = getattr(symbolizer, "resample", None)
    out = []
    for s in segs:
        book = model.codebooks[s.part]
        points = int(getattr(book.options, "points", 0) or 0)
        q = resample(s.positions, points) if resample is not None and points else s.positions
        out.append((book._index, np.ascontiguousarray(q)))
    return out


def bench_nn(model: Model, rec: Recording, rounds: int) -> dict[str, Any]:
    segs = part_segments(rec, model.parts, model.body_frame, model.segmenter, model.fps)
    queries = _queries(model, segs)
    # the same answers as the codebooks give (checks that the queries are prepared alike)
    same = all(
        model.codebooks[s.part].symbolize(s.positions)[1] == index.nearest(q)[1]
        for s, (index, q) in list(zip(segs, queries, strict=True))[:50]
    )
    for index, q in queries[:20]:  # warm-up of both kernels
        index.nearest(q, exact_search="pruned")
        index.nearest(q, exact_search="brute")
    times = {"brute": math.inf, "pruned": math.inf}
    answers: dict[str, list[tuple[int, float]]] = {}
    stats = {"started": 0, "abandoned": 0, "skipped": 0}
    for _ in range(rounds):  # alternating rounds, least time of each: a shared machine's
        for how in ("brute", "pruned"):  # load then hits both alike
            out = []
            t0 = time.perf_counter()
            for index, q in queries:
                out.append(index.nearest(q, exact_search=how))
            times[how] = min(times[how], time.perf_counter() - t0)
            answers[how] = out
    for index, q in queries:
        index.nearest(q, exact_search="pruned")
        for k, v in index.last_search_stats.items():
            stats[k] += v
    agree = sum(
        a[0] == b[0] and abs(a[1] - b[1]) <= 1e-9 * max(1.0, abs(a[1]))
        for a, b in zip(answers["brute"], answers["pruned"], strict=True)
    )
    members = [len(index) for index, _ in queries]
    return {
        "segments": len(segs),
        "brute_s": times["brute"],
        "pruned_s": times["pruned"],
        "agree": agree,
        "same_as_codebook": same,
        "candidates": sum(members),
        "stats": stats,
        "members_mean": statistics.mean(len(b._index) for b in model.codebooks.values()),
        "members_max": max(len(b._index) for b in model.codebooks.values()),
        "query_frames_median": statistics.median(q.shape[0] for _, q in queries) if segs else 0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=int, default=3, help="training sessions, seeds 0..N-1")
    ap.add_argument("--seconds", type=float, default=120.0, help="test stream length (s)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the one-call timing")
    ap.add_argument(
        "--methods", default="pose,body,parts", help="methods compared batch vs frame by frame"
    )
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]

    t0 = time.perf_counter()
    opts = TrainOptions(methods=tuple(methods))
    model = train([synthesize_session(s, fps=120.0) for s in range(args.train)], opts)
    t_train = time.perf_counter() - t0
    rec, seeds = test_stream(args.seconds)
    which = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]} concatenated"
    print(
        f"model: trained on synthesize_session(seed) for seeds 0-{args.train - 1} in "
        f"{t_train:.1f} s; {len(model.parts)} parts, {len(model.per_part.references)} reference "
        f"patterns, {sum(b.n_clusters for b in model.codebooks.values())} clusters, "
        f"{sum(b.n_members for b in model.codebooks.values())} clustered segments"
    )
    print(
        f"stream: {which}, {rec.n_frames} frames "
        f"({rec.duration:.1f} s) of {rec.n_markers} markers at {rec.fps:g} Hz"
    )
    warm = rec.frames(0, min(rec.n_frames, 2400))
    recognize(model, warm.positions, warm.times)  # compiles / loads the numba kernels

    # a. one call
    took, took_median, n_events = bench_recognize(model, rec, args.repeats)
    fps = rec.n_frames / took
    print(
        f"\na. recognize (one call): {took * 1000:.0f} ms (least of {args.repeats}; median "
        f"{took_median * 1000:.0f} ms) for {rec.n_frames} frames = "
        f"{fps:,.0f} frames/s ({fps / rec.fps:,.0f}x real time), {n_events} events; target "
        f">= {TARGET_FPS:,} frames/s: {verdict(fps >= TARGET_FPS)}"
    )

    # b. frame by frame
    cost = min((bench_update(model, rec) for _ in range(2)), key=lambda c: float(np.median(c)))
    med, p99 = float(np.median(cost)), float(np.percentile(cost, 99))
    print(
        f"b. Recognizer.update, one frame per call: median {med:.1f} µs, p99 {p99:.1f} µs, "
        f"max {cost.max() / 1000:.1f} ms, mean {cost.mean():.1f} µs "
        f"({1e6 / cost.mean():,.0f} frames/s); target median <= {TARGET_UPDATE_US:g} µs: "
        f"{verdict(med <= TARGET_UPDATE_US)}"
    )

    bench_methods(model, rec, methods, args.repeats)
    if "pose" in methods:
        bench_stage_take(rec, args.repeats)

    # c. nearest-neighbour search
    nn = bench_nn(model, rec, args.repeats)
    ratio = nn["brute_s"] / nn["pruned_s"] if nn["pruned_s"] > 0 else float("inf")
    st, n_cand = nn["stats"], max(1, nn["candidates"])
    print(
        f"c. SegmentIndex.nearest over the {nn['segments']} segments of the stream (queries of "
        f"median {nn['query_frames_median']:g} points) against codebooks of "
        f"{nn['members_mean']:.0f} members per part on average (max {nn['members_max']}):\n"
        f"   brute force {nn['brute_s'] * 1000:.1f} ms, pruned {nn['pruned_s'] * 1000:.1f} ms "
        f"({1e6 * nn['pruned_s'] / max(1, nn['segments']):.0f} µs per segment): "
        f"{ratio:.1f}x less time; answers agree on {nn['agree']}/{nn['segments']}; target "
        f">= {TARGET_NN_RATIO:g}x: {verdict(ratio >= TARGET_NN_RATIO)}\n"
        f"   pruned search work: of {nn['candidates']} candidates, "
        f"{100 * st['skipped'] / n_cand:.1f} % skipped by the lower bound, "
        f"{100 * st['started'] / n_cand:.1f} % DTWs started, "
        f"{100 * st['abandoned'] / n_cand:.1f} % of them abandoned early"
        + ("" if nn["same_as_codebook"] else " (WARNING: queries differ from Codebook.symbolize)")
    )
    share = nn["pruned_s"] / took if took > 0 else 0.0
    print(f"   (the pruned search alone is {100 * share:.0f} % of the one-call recognize time)")

    # d. profile
    prof = cProfile.Profile()
    prof.enable()
    recognize(model, rec.positions, rec.times)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    text = buf.getvalue()
    body = text[text.find("   ncalls") :] if "   ncalls" in text else text
    print("\nd. cProfile of one recognize call (under the profiler), top 15 by tottime:")
    print(body.rstrip())
    if "pose" in methods:
        frame_classes(model, rec)
        frame_classes(model, rec, symbols=False)
    return 0


def frame_classes(model: Model, rec: Recording, symbols: bool = True) -> None:
    """Section e: frame by frame, each frame's cost beside what it did (counted by
    wrapping the pose grid's step, the decoder's parts and the nearest-neighbour search)."""
    from streamrec.spotting.body.decoder import SegmentDecoder
    from streamrec.stages.pose import PoseStates

    dec = SegmentDecoder
    names: dict[tuple[Any, str], str] = {
        (PoseStates, "_close"): "the pose of a step", (dec, "prepare"): "its distances",
        (dec, "step"): "half its step", (dec, "decide"): "its decisions",
        (dec, "_restart"): "a replay", (SegmentIndex, "nearest"): "a search",
    }  # fmt: skip
    did: set[str] = set()
    originals = {key: getattr(*key) for key in names}

    def counted(f: Any, name: str) -> Any:
        def run(self: Any, *a: Any, **k: Any) -> Any:
            did.add(name)
            return f(self, *a, **k)

        return run

    for (cls, attr), f in originals.items():
        setattr(cls, attr, counted(f, names[(cls, attr)]))
    try:
        r = Recognizer(model, method="pose", symbols=symbols)
        pos, times = rec.positions, rec.times.tolist()
        cost = np.empty(rec.n_frames)
        kinds: list[str] = []
        clock = time.perf_counter_ns
        for i in range(rec.n_frames):
            did.clear()
            t0 = clock()
            r.update(pos[i], times[i])
            cost[i] = (clock() - t0) / 1000.0
            order = [n for n in names.values() if n in did]
            kinds.append(" + ".join(order) if order else "nothing of a step")
    finally:
        for (cls, attr), f in originals.items():
            setattr(cls, attr, f)
    what = "every event" if symbols else "motions only"
    print(f"\ne. pose ({what}), frame by frame, by what a frame did (the counting adds a little):")
    print("   frames                                            share   mean µs    p99 µs")
    arr = np.array(kinds)
    for kind in sorted(set(kinds), key=lambda k: -kinds.count(k)):
        c = cost[arr == kind]
        if len(c) < 0.001 * len(cost):
            continue
        print(f"   {kind:48s} {100 * len(c) / len(cost):5.1f} % {c.mean():9.1f} "
              f"{np.percentile(c, 99):9.1f}")  # fmt: skip
    print(f"   {'all frames':48s} 100.0 % {cost.mean():9.1f} {np.percentile(cost, 99):9.1f}")


if __name__ == "__main__":
    sys.exit(main())
