"""Benchmark: the paper's DTW kernel against dtaidistance, and pruned against brute-force 1-NN.

Run ``python bench/bench_dtw.py``. Both libraries compute the same definition here: the
paper's DTW, the least sum of 3-D Euclidean point distances ``||a_i - b_j||_2`` over warping
paths (dtaidistance: ``dtw_ndim`` with ``inner_dist="euclidean"``). Its default definition
(squared Euclidean inner distance, square root of the total) is timed too, for reference.
Timings are medians over repeats, after a warm-up that compiles the numba kernels.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from collections.abc import Callable
from functools import partial

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from dtaidistance import dtw_cc, dtw_ndim  # noqa: E402
from dtaidistance.dtw import DTWSettings  # noqa: E402

from streamrec.kernels import dtw as k  # noqa: E402
from streamrec.kernels.config import jit  # noqa: E402
from streamrec.stages.distance import DtwOptions, SegmentIndex  # noqa: E402


@jit
def _kernel_loop(a: np.ndarray, b: np.ndarray, reps: int, row: np.ndarray) -> float:
    """The kernel called ``reps`` times from compiled code (no Python call overhead)."""
    total = 0.0
    for _ in range(reps):
        total += k.dtw_kernel(a, b, -1, np.inf, row)
    return total


def median_time(fn: Callable[[], object], reps: int, repeats: int = 7) -> float:
    """Median over ``repeats`` of the mean time of ``reps`` calls, in seconds."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        times.append((time.perf_counter() - t0) / reps)
    return statistics.median(times)


def bench_kernel(sizes: list[int]) -> None:
    rng = np.random.default_rng(0)
    print("DTW, paper's definition (sum of 3-D Euclidean distances), unbanded, ns per cell")
    head = (
        f"{'n':>5} {'streamrec':>10} {'(in numba)':>11} {'dtai fast':>10} {'dtai C':>8} "
        f"{'ratio':>6} {'ratio C':>8} {'dtai default':>13}"
    )
    print(head)
    print("-" * len(head))
    c_kwargs = DTWSettings(inner_dist="euclidean", use_pruning=False).c_kwargs()
    for n in sizes:
        a = np.ascontiguousarray(np.cumsum(rng.normal(size=(n, 3)), axis=0))
        b = np.ascontiguousarray(np.cumsum(rng.normal(size=(n, 3)), axis=0))
        row = np.empty(n)
        ours = k.dtw_kernel(a, b, -1, np.inf, row)
        theirs = dtw_ndim.distance_fast(a, b, inner_dist="euclidean", use_pruning=False)
        direct = dtw_cc.distance_ndim(a, b, **c_kwargs)
        assert abs(ours - theirs) <= 1e-9 * ours and abs(ours - direct) <= 1e-9 * ours
        reps = max(20, 2_000_000 // (n * n))
        cells = n * n
        t_ours = median_time(partial(k.dtw_kernel, a, b, -1, np.inf, row), reps)
        loop_reps = reps * 5
        t_loop = median_time(partial(_kernel_loop, a, b, loop_reps, row), 1) / loop_reps
        t_fast = median_time(
            partial(dtw_ndim.distance_fast, a, b, inner_dist="euclidean", use_pruning=False), reps
        )
        t_c = median_time(partial(dtw_cc.distance_ndim, a, b, **c_kwargs), reps)
        t_default = median_time(partial(dtw_ndim.distance_fast, a, b, use_pruning=False), reps)
        ns = 1e9 / cells
        print(
            f"{n:>5} {t_ours * ns:>10.2f} {t_loop * ns:>11.2f} {t_fast * ns:>10.2f} "
            f"{t_c * ns:>8.2f} {t_ours / t_fast:>6.2f} {t_ours / t_c:>8.2f} "
            f"{t_default * ns:>13.2f}"
        )
    print(
        "streamrec: dtw_kernel called from Python (preallocated row); (in numba): called in a\n"
        "compiled loop; dtai fast: dtw_ndim.distance_fast(inner_dist='euclidean',\n"
        "use_pruning=False); dtai C: dtw_cc.distance_ndim directly (least Python overhead);\n"
        "ratio = streamrec / dtai; dtai default: squared-Euclidean definition (not the paper's).\n"
    )


def stroke_params(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random smooth 3-D stroke: per axis a sum of 3 sinusoids, about 0.3 m across."""
    return rng.uniform(0.2, 1.5, (3, 3)), rng.normal(0, 0.15, (3, 3)), rng.uniform(0, 6.3, (3, 3))


def stroke_variant(
    rng: np.random.Generator, params: tuple[np.ndarray, ...], n: int, noise: float = 0.005
) -> np.ndarray:
    """One performance of a stroke: random smooth time warp, 5 mm jitter, 1 cm offset."""
    freqs, amps, phases = params
    u = np.linspace(0.0, 1.0, n)
    u = u + rng.uniform(-0.08, 0.08) * np.sin(np.pi * u)
    x = (amps * np.sin(2 * np.pi * freqs * u[:, None, None] + phases)).sum(axis=1)
    return x + rng.normal(0, noise, x.shape) + rng.normal(0, 0.01, 3)


def bench_nn(n_strokes: int, n_variants: int, n_queries: int) -> None:
    rng = np.random.default_rng(1)
    params = [stroke_params(rng) for _ in range(n_strokes)]
    base = rng.integers(40, 126, size=n_strokes)

    def length(s: int) -> int:
        return int(np.clip(round(base[s] * rng.uniform(0.8, 1.2)), 30, 150))

    segments = [
        stroke_variant(rng, params[s], length(s))
        for s in range(n_strokes)
        for _ in range(n_variants)
    ]
    queries = [
        (s, stroke_variant(rng, params[s], length(s)))
        for s in rng.integers(0, n_strokes, n_queries)
    ]
    lengths = [len(s) for s in segments]
    print(
        f"1-NN over {len(segments)} candidates ({n_strokes} strokes x {n_variants} noisy "
        f"variants, {min(lengths)}-{max(lengths)} frames, mean {np.mean(lengths):.0f}); "
        f"{n_queries} queries, each a new variant; median ms per query"
    )
    head = (
        f"{'options':<34} {'brute ms':>9} {'pruned ms':>10} {'speedup':>8} {'DTWs run':>9} "
        f"{'agree':>6} {'same stroke':>12}"
    )
    print(head)
    print("-" * len(head))
    for options in (
        DtwOptions(),
        DtwOptions(normalize=True),
        DtwOptions(band=10),
        DtwOptions(translate=True, band=10, normalize=True),
    ):
        index = SegmentIndex(options)
        for seg in segments:
            index.add(seg)
        index.nearest(queries[0][1], exact_search="brute")
        index.nearest(queries[0][1])
        t_brute, t_pruned, started = [], [], []
        agree = same = 0
        for stroke, q in queries:
            t0 = time.perf_counter()
            brute = index.nearest(q, exact_search="brute")
            t1 = time.perf_counter()
            pruned = index.nearest(q)
            t2 = time.perf_counter()
            t_brute.append(t1 - t0)
            t_pruned.append(t2 - t1)
            started.append(index.last_search_stats["started"])
            agree += brute == pruned
            same += pruned[0] // n_variants == stroke
        tb = statistics.median(t_brute)
        tp = statistics.median(t_pruned)
        desc = (
            f"translate={options.translate:d} band={options.band} normalize={options.normalize:d}"
        )
        print(
            f"{desc:<34} {tb * 1e3:>9.2f} {tp * 1e3:>10.3f} {tb / tp:>7.1f}x "
            f"{statistics.median(started):>9.0f} {agree:>3}/{len(queries):<2} "
            f"{same:>8}/{len(queries):<3}"
        )
    print(
        "agree: pruned (index, distance) identical to brute force; same stroke: the nearest\n"
        "candidate is a variant of the query's stroke; DTWs run: median DTWs started by the\n"
        "pruned search (most abandon early)."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200])
    parser.add_argument("--queries", type=int, default=20)
    args = parser.parse_args()
    bench_kernel(args.sizes)
    bench_nn(50, 20, args.queries)


if __name__ == "__main__":
    main()
