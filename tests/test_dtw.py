"""DTW kernels and the distance layer against plain references and two independent libraries."""

from __future__ import annotations

import math

import naive_dtw
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamrec.errors import ConfigError
from streamrec.kernels import dtw as k
from streamrec.stages.distance import DtwOptions, SegmentIndex, dtw, lower_bound, prepare

SIZES = [(1, 1), (1, 2), (2, 1), (1, 7), (7, 1), (2, 2), (3, 5), (5, 3), (8, 8), (6, 13), (17, 9)]
BANDS = [None, 0, 1, 2, 5, 100]


def walk(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.cumsum(rng.normal(size=(n, 3)), axis=0))


def kband(band: int | None) -> int:
    return -1 if band is None else band


# --- the band -------------------------------------------------------------------------------


@pytest.mark.parametrize("band", [0, 1, 2, 3, 7])
def test_band_rows_match_the_geometric_definition(band: int) -> None:
    for m in range(1, 26):
        for n in range(1, 26):
            radius = k.band_radius(m, n, band)
            for i in range(m):
                lo, hi = k.band_row(i, m, n, radius)
                cells = [j for j in range(n) if naive_dtw.in_band(i, j, m, n, band)]
                assert cells == list(range(lo, hi + 1)), (m, n, band, i)


@pytest.mark.parametrize("band", [0, 1, 2])
def test_band_keeps_the_corner_reachable_for_every_length_pair(band: int) -> None:
    rng = np.random.default_rng(1)
    for m in range(1, 30):
        for n in range(1, 30):
            a, b = walk(rng, m), walk(rng, n)
            assert math.isfinite(k.dtw_distance(a, b, band, np.inf)), (m, n)


def test_band_with_equal_lengths_is_the_usual_diagonal_band() -> None:
    for band in range(4):
        for i in range(9):
            for j in range(9):
                assert naive_dtw.in_band(i, j, 9, 9, band) == (abs(i - j) <= band)


# --- the paper's DTW against references -------------------------------------------------------


def test_naive_reference_equals_enumeration_of_all_paths() -> None:
    rng = np.random.default_rng(2)
    for m, n in [(1, 1), (1, 4), (4, 1), (2, 3), (3, 3), (4, 5), (5, 4)]:
        for band in (None, 0, 1):
            a, b = walk(rng, m), walk(rng, n)
            assert naive_dtw.dtw(a, b, band) == pytest.approx(
                naive_dtw.dtw_by_enumeration(a, b, band), rel=1e-12
            )


@pytest.mark.parametrize("m,n", SIZES)
@pytest.mark.parametrize("band", BANDS)
def test_kernel_equals_naive(m: int, n: int, band: int | None) -> None:
    rng = np.random.default_rng(m * 100 + n)
    for _ in range(3):
        a, b = walk(rng, m), walk(rng, n)
        expected = naive_dtw.dtw(a, b, band)
        assert k.dtw_distance(a, b, kband(band), np.inf) == pytest.approx(expected, rel=1e-9)
        assert k.dtw_distance(b, a, kband(band), np.inf) == pytest.approx(expected, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    m=st.integers(1, 12),
    n=st.integers(1, 12),
    band=st.one_of(st.none(), st.integers(0, 6)),
    seed=st.integers(0, 2**32 - 1),
)
def test_kernel_equals_naive_hypothesis(m: int, n: int, band: int | None, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = walk(rng, m), walk(rng, n)
    got = k.dtw_distance(a, b, kband(band), np.inf)
    assert got == pytest.approx(naive_dtw.dtw(a, b, band), rel=1e-9)


def test_kernel_reuses_a_longer_row_buffer() -> None:
    rng = np.random.default_rng(3)
    row = np.full(50, -7.0)
    for m, n in [(10, 20), (20, 10), (3, 3), (1, 40)]:
        a, b = walk(rng, m), walk(rng, n)
        got = k.dtw_kernel(a, b, -1, np.inf, row)
        assert got == pytest.approx(naive_dtw.dtw(a, b), rel=1e-9)


def test_degenerate_sizes_have_closed_forms() -> None:
    rng = np.random.default_rng(4)
    a1, b1 = walk(rng, 1), walk(rng, 1)
    assert k.dtw_distance(a1, b1) == pytest.approx(np.linalg.norm(a1[0] - b1[0]), rel=1e-15)
    b = walk(rng, 9)  # 1 x N: the path is the whole row
    assert k.dtw_distance(a1, b) == pytest.approx(np.linalg.norm(b - a1[0], axis=1).sum())
    assert k.dtw_distance(b, a1, 0, np.inf) == pytest.approx(
        np.linalg.norm(b - a1[0], axis=1).sum()
    )
    assert k.dtw_distance(b, b) == 0.0


# --- independent libraries ---------------------------------------------------------------------


def test_dtw_python_symmetric1_is_the_papers_definition() -> None:
    dtw_python = pytest.importorskip("dtw")
    rng = np.random.default_rng(5)
    for m, n in [(1, 1), (1, 6), (6, 1), (10, 10), (12, 30), (40, 25)]:
        a, b = walk(rng, m), walk(rng, n)
        ref = dtw_python.dtw(
            a, b, dist_method="euclidean", step_pattern=dtw_python.symmetric1, distance_only=True
        ).distance
        assert k.dtw_distance(a, b) == pytest.approx(ref, rel=1e-9)
        assert naive_dtw.dtw(a, b) == pytest.approx(ref, rel=1e-9)


def test_dtw_python_bands() -> None:
    dtw_python = pytest.importorskip("dtw")
    rng = np.random.default_rng(6)
    # Equal lengths: sakoeChibaWindow |i - j| <= w is our band.
    for n, band in [(10, 0), (10, 2), (30, 4)]:
        a, b = walk(rng, n), walk(rng, n)
        ref = dtw_python.dtw(
            a,
            b,
            dist_method="euclidean",
            step_pattern=dtw_python.symmetric1,
            window_type="sakoechiba",
            window_args={"window_size": band},
            distance_only=True,
        ).distance
        assert k.dtw_distance(a, b, band, np.inf) == pytest.approx(ref, rel=1e-9)
    # N >= M and band >= slope/2: slantedBandWindow |j - i (N-1)/(M-1)| <= w is our band.
    for m, n, band in [(10, 19, 1), (10, 28, 2), (20, 30, 3), (15, 15, 1)]:
        a, b = walk(rng, m), walk(rng, n)
        ref = dtw_python.dtw(
            a,
            b,
            dist_method="euclidean",
            step_pattern=dtw_python.symmetric1,
            window_type="slantedband",
            window_args={"window_size": band},
            distance_only=True,
        ).distance
        assert k.dtw_distance(a, b, band, np.inf) == pytest.approx(ref, rel=1e-9)


def test_dtaidistance_with_euclidean_inner_distance_is_the_papers_definition() -> None:
    """dtaidistance's ``inner_dist="euclidean"`` with ``use_ndim`` sums ||a_i - b_j||_2 along
    the path (its C and Python paths), i.e. the paper's DTW; ``window=w+1`` is |i-j| <= w."""
    dtw_ndim = pytest.importorskip("dtaidistance.dtw_ndim")
    rng = np.random.default_rng(7)
    for m, n in [(1, 1), (1, 5), (5, 1), (10, 10), (12, 30), (40, 25)]:
        a, b = walk(rng, m), walk(rng, n)
        ours = k.dtw_distance(a, b)
        fast = dtw_ndim.distance_fast(a, b, inner_dist="euclidean", use_pruning=False)
        assert ours == pytest.approx(fast, rel=1e-9)
        if min(m, n) > 1:
            # dtaidistance 2.5.1 with use_pruning=True returns inf for 1 x N (where its
            # Euclidean upper bound equals the DTW exactly), whatever the inner distance.
            fast = dtw_ndim.distance_fast(a, b, inner_dist="euclidean", use_pruning=True)
            assert ours == pytest.approx(fast, rel=1e-9)
        assert ours == pytest.approx(dtw_ndim.distance(a, b, inner_dist="euclidean"), rel=1e-9)
    for n, band in [(10, 0), (20, 3)]:
        a, b = walk(rng, n), walk(rng, n)
        fast = dtw_ndim.distance_fast(a, b, window=band + 1, inner_dist="euclidean")
        assert k.dtw_distance(a, b, band, np.inf) == pytest.approx(fast, rel=1e-9)


def test_dtaidistance_default_is_a_different_definition() -> None:
    """Its default (squared Euclidean inner distance, sqrt of the total) is checked against a
    naive reference of *that* definition, and shown to differ from the paper's."""
    dtw_ndim = pytest.importorskip("dtaidistance.dtw_ndim")
    rng = np.random.default_rng(8)
    a, b = walk(rng, 15), walk(rng, 21)
    default = dtw_ndim.distance_fast(a, b, use_pruning=False)
    assert default == pytest.approx(naive_dtw.dtw_sqrt_of_squares(a, b), rel=1e-9)
    assert default != pytest.approx(k.dtw_distance(a, b), rel=1e-3)


# --- early abandoning ---------------------------------------------------------------------------


@pytest.mark.parametrize("band", [-1, 0, 3])
def test_early_abandoning_is_exact(band: int) -> None:
    rng = np.random.default_rng(9)
    row = np.empty(64)
    for _ in range(200):
        m, n = (int(x) for x in rng.integers(1, 40, size=2))
        a, b = walk(rng, m), walk(rng, n)
        d = k.dtw_kernel(a, b, band, np.inf, row)
        below = np.nextafter(d, 0.0)
        cutoffs = [d, np.nextafter(d, np.inf), below, d * 0.5, d * 0.99, d * 1.5, 0.0]
        for cutoff in cutoffs:
            got = k.dtw_kernel(a, b, band, cutoff, row)
            if d <= cutoff:
                assert got == d
            else:
                assert got == np.inf


@pytest.mark.parametrize("band", [-1, 0, 3])
def test_early_abandoning_with_tail_bounds_is_exact(band: int) -> None:
    rng = np.random.default_rng(19)
    row, tail = np.empty(64), np.empty(64)
    for _ in range(200):
        m, n = (int(x) for x in rng.integers(1, 40, size=2))
        a, b = walk(rng, m), walk(rng, n)
        k.tail_bounds(a, b, *b.min(axis=0), *b.max(axis=0), tail)
        d = k.dtw_kernel(a, b, band, np.inf, row)
        assert tail[0] + naive_dtw.euclid(a[0], b[0]) <= d * (1 + 1e-12)
        assert k.dtw_kernel(a, b, band, np.inf, row, tail) == d
        for cutoff in [d, np.nextafter(d, np.inf), np.nextafter(d, 0.0), d * 0.9, d * 1.5]:
            got = k.dtw_kernel(a, b, band, cutoff, row, tail)
            assert got == (d if d <= cutoff else np.inf)


def test_row_group_bound_is_below_the_rows_bound_and_dtw() -> None:
    rng = np.random.default_rng(21)
    groups = np.empty((k.QUERY_GROUPS, 7))
    for _ in range(300):
        m, n = (int(x) for x in rng.integers(1, 30, size=2))
        a, b = walk(rng, m), walk(rng, n)
        lo, hi = b.min(axis=0), b.max(axis=0)
        count = k.query_groups(a, groups)
        assert count == min(k.QUERY_GROUPS, max(m - 2, 0))
        assert groups[:count, 6].sum() == max(m - 2, 0)  # every middle row in one run
        bound = k.lb_kim(a, b) + k._lb_groups_box(groups, count, *lo, *hi)
        rows = k._lb_rows_box(a, b, *lo, *hi)
        assert bound <= rows * (1 + 1e-12)
        assert rows <= naive_dtw.dtw(a, b) * (1 + 1e-12)


def test_tail_bounds_count_the_last_cell_and_the_boxes() -> None:
    a = np.zeros((50, 3))
    b = np.zeros((50, 3))
    b[-1] = 10.0  # the path's last cell costs sqrt(300); every other row can cost 0
    tail = np.empty(50)
    k.tail_bounds(a, b, *b.min(axis=0), *b.max(axis=0), tail)
    assert tail[0] == pytest.approx(np.sqrt(300.0)) and tail[0] <= np.sqrt(300.0)
    assert tail[49] == 0.0
    far = a + 20.0  # each row of ``far`` lies 10 beyond b's box on every axis: sqrt(300)
    k.tail_bounds(far, b, *b.min(axis=0), *b.max(axis=0), tail)
    assert tail[0] == pytest.approx(48 * np.sqrt(300.0) + np.sqrt(300.0))


def test_early_abandoning_stops_early() -> None:
    a = np.zeros((50, 3))
    b = np.ones((50, 3))
    # Every cell costs sqrt(3): the first row minimum already exceeds a cutoff of 1.
    assert k.dtw_distance(a, b, -1, 1.0) == np.inf


# --- lower bounds ------------------------------------------------------------------------------


@pytest.mark.parametrize("band", [-1, 0, 1, 4])
def test_lower_bounds_never_exceed_dtw(band: int) -> None:
    rng = np.random.default_rng(10 + band)
    for _ in range(400):
        m, n = (int(x) for x in rng.integers(1, 30, size=2))
        a, b = walk(rng, m), walk(rng, n)
        if rng.random() < 0.3:  # near matches, where bounds are tight
            b = np.ascontiguousarray(a[np.sort(rng.integers(0, m, size=n))] + 0.01 * b)
        d = k.dtw_distance(a, b, band, np.inf)
        slack = d * 1e-12 + 1e-12
        assert k.lb_kim(a, b) <= d + slack
        assert k.lb_keogh(a, b, band) <= d + slack
        assert k.lb_keogh(b, a, band) <= d + slack
        assert k.lb_dtw(a, b, band) <= d + slack
        # The band envelope is tighter than the global box, and both dominate LB_Kim.
        assert k.lb_keogh(a, b, band) >= k.lb_keogh(a, b, -1) - slack
        assert k.lb_keogh(a, b, -1) >= k.lb_kim(a, b) - slack


@settings(max_examples=80, deadline=None)
@given(
    m=st.integers(1, 10),
    n=st.integers(1, 10),
    band=st.one_of(st.none(), st.integers(0, 4)),
    seed=st.integers(0, 2**32 - 1),
)
def test_lower_bound_hypothesis(m: int, n: int, band: int | None, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = walk(rng, m), walk(rng, n)
    d = naive_dtw.dtw(a, b, band)
    assert k.lb_dtw(a, b, kband(band)) <= d * (1 + 1e-12) + 1e-12


def test_lower_bound_is_tight_on_identical_segments() -> None:
    a = walk(np.random.default_rng(11), 20)
    assert k.lb_dtw(a, a, -1) == 0.0
    assert k.lb_kim(a[:1], a[:1]) == 0.0


# --- nearest-neighbour search ------------------------------------------------------------------


@pytest.mark.parametrize("size", [0, 1, 2, 3, 10, 101])
def test_argsort_into_sorts_by_key_then_index(size: int) -> None:
    rng = np.random.default_rng(size)
    keys = rng.integers(0, 5, size=size).astype(float)  # many ties
    order = np.full(size, -1, dtype=np.int64)
    k.argsort_into(keys, order)
    np.testing.assert_array_equal(order, np.lexsort((np.arange(size), keys)))


def strokes(
    rng: np.random.Generator, n_strokes: int, n_variants: int, noise: float = 0.005
) -> tuple[list[np.ndarray], list[tuple]]:
    """Noisy, time-warped variants of random smooth 3-D strokes (sums of sinusoids)."""
    params = [
        (rng.uniform(0.2, 1.5, (3, 3)), rng.normal(0, 0.15, (3, 3)), rng.uniform(0, 6.3, (3, 3)))
        for _ in range(n_strokes)
    ]
    lengths = rng.integers(30, 120, size=n_strokes)
    segs = [
        variant(rng, p, int(lengths[s] * rng.uniform(0.8, 1.2)), noise)
        for s, p in enumerate(params)
        for _ in range(n_variants)
    ]
    return segs, [(p, int(n)) for p, n in zip(params, lengths, strict=True)]


def variant(rng: np.random.Generator, p: tuple, n: int, noise: float) -> np.ndarray:
    freqs, amps, phases = p
    u = np.linspace(0.0, 1.0, max(n, 1))
    u = u + rng.uniform(-0.08, 0.08) * np.sin(np.pi * u)
    x = (amps * np.sin(2 * np.pi * freqs * u[:, None, None] + phases)).sum(axis=1)
    return x + rng.normal(0, noise, x.shape) + rng.normal(0, 0.01, 3)


@pytest.mark.parametrize(
    "options",
    [
        DtwOptions(),
        DtwOptions(band=5),
        DtwOptions(normalize=True),
        DtwOptions(translate=True, band=0, normalize=True),
        DtwOptions(translate=True),
    ],
)
def test_pruned_search_equals_brute_force_on_strokes(options: DtwOptions) -> None:
    rng = np.random.default_rng(12)
    segs, params = strokes(rng, 12, 5)
    index = SegmentIndex(options)
    for s in segs:
        index.add(s)
    for q in range(12):
        p, n = params[q % len(params)]
        query = variant(rng, p, n, 0.005) if q < 8 else variant(rng, p, n, 0.1)
        brute = index.nearest(query, exact_search="brute")
        assert index.nearest(query) == brute
        expected = [dtw(query, s, options) for s in segs]  # the wrapper, checked vs naive
        assert brute[0] == int(np.argmin(expected))
        assert brute[1] == pytest.approx(min(expected), rel=1e-9)


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("band", [-1, 0, 3])
def test_pruned_kernel_equals_brute_on_random_sets_with_ties(normalize: bool, band: int) -> None:
    rng = np.random.default_rng(13)
    for _ in range(30):
        count = int(rng.integers(1, 40))
        segs = [walk(rng, int(rng.integers(1, 25))) for _ in range(count)]
        dup = segs[int(rng.integers(len(segs)))]
        for _ in range(int(rng.integers(1, 4))):  # exact duplicates: ties go to lowest index
            segs.insert(int(rng.integers(0, len(segs) + 1)), dup)
        data = np.ascontiguousarray(np.concatenate(segs))
        offsets = np.concatenate([[0], np.cumsum([len(s) for s in segs])]).astype(np.int64)
        lo = np.array([s.min(axis=0) for s in segs])
        hi = np.array([s.max(axis=0) for s in segs])
        stats = np.zeros(3, np.int64)
        keys, order, row, tail, groups = k.nn_workspace(offsets, 25)
        queries = [walk(rng, int(rng.integers(1, 25))), segs[int(rng.integers(len(segs)))], dup]
        for query in queries:
            brute = k.nn_brute(query, data, offsets, band, normalize, row)
            pruned = k.nn_pruned(
                query, data, offsets, lo, hi, band, normalize, keys, order, row, tail, groups, stats
            )
            assert pruned == brute
            assert stats.sum() - stats[1] == len(segs)
    with pytest.raises(ValueError, match="scratch"):
        k.nn_pruned(
            walk(rng, 30), data, offsets, lo, hi, -1, False, keys, order, row, tail, groups, stats
        )  # a query longer than the tail buffer (25)


def test_pruning_does_little_work_on_near_matches() -> None:
    rng = np.random.default_rng(14)
    segs, params = strokes(rng, 30, 10)
    index = SegmentIndex()
    for s in segs:
        index.add(s)
    p, n = params[3]
    idx, _ = index.nearest(variant(rng, p, n, 0.005))
    assert 30 <= idx < 40  # a variant of the same stroke
    stats = index.last_search_stats
    assert stats["started"] + stats["skipped"] == len(segs)
    assert stats["started"] <= 60


# --- the Python layer --------------------------------------------------------------------------


def test_dtw_wrapper_applies_the_options() -> None:
    rng = np.random.default_rng(15)
    a, b = walk(rng, 9), walk(rng, 14)
    assert dtw(a, b) == pytest.approx(naive_dtw.dtw(a, b), rel=1e-9)
    for options in [
        DtwOptions(band=2),
        DtwOptions(normalize=True),
        DtwOptions(translate=True),
        DtwOptions(True, 1, True),
    ]:
        expected = naive_dtw.dtw(a, b, options.band, options.normalize, options.translate)
        assert dtw(a, b, options) == pytest.approx(expected, rel=1e-9)
        assert lower_bound(a, b, options) <= expected * (1 + 1e-12)
    assert dtw(a.tolist(), b.astype(np.float32)) == pytest.approx(
        naive_dtw.dtw(a, b.astype(np.float32)), rel=1e-6
    )


def test_translation_and_body_size_invariance() -> None:
    rng = np.random.default_rng(16)
    a = walk(rng, 12)
    shifted = a + np.array([3.0, -2.0, 0.5])
    assert dtw(a, shifted) > 1.0
    assert dtw(a, shifted, DtwOptions(translate=True)) == pytest.approx(0.0, abs=1e-12)
    root = np.array([1.0, 2.0, 3.0])
    big = root + 1.3 * a  # a performer with 1.3x longer arms, standing elsewhere
    np.testing.assert_allclose(prepare(big, origin=root, scale=1.3), a, atol=1e-12)
    per_frame_root = np.tile(root, (12, 1))
    np.testing.assert_allclose(prepare(big, origin=per_frame_root, scale=1.3), a, atol=1e-12)
    t = prepare(big, DtwOptions(translate=True), origin=root, scale=1.3)
    np.testing.assert_allclose(t, a - a[0], atol=1e-12)
    assert t.flags.c_contiguous and t.dtype == np.float64
    original = a.copy()
    prepare(a, DtwOptions(translate=True))
    np.testing.assert_array_equal(a, original)  # never modifies its input


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"band": -1}, "band must be None"),
        ({"band": 2.5}, "band must be None or an int"),
        ({"band": True}, "band must be None or an int"),
        ({"translate": 1}, "translate must be a bool"),
        ({"normalize": "yes"}, "normalize must be a bool"),
    ],
)
def test_options_are_validated(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        DtwOptions(**kwargs)


@pytest.mark.parametrize(
    "segment,match",
    [
        (np.zeros((5, 2)), r"shape \(n, 3\).*got shape \(5, 2\)"),
        (np.zeros(3), r"got shape \(3,\)"),
        (np.zeros((0, 3)), "at least 1 frame, got 0"),
        (np.array([[0.0, np.nan, 0.0], [1.0, 1.0, 1.0]]), "1 of 2 frames hold NaN"),
        ([["a", "b", "c"]], "array of numbers"),
    ],
)
def test_bad_segments_are_rejected(segment: object, match: str) -> None:
    good = np.zeros((4, 3))
    with pytest.raises(ValueError, match=match):
        dtw(segment, good)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=match):
        SegmentIndex().add(segment)  # type: ignore[arg-type]


def test_bad_prepare_arguments() -> None:
    seg = np.zeros((4, 3))
    with pytest.raises(ConfigError, match="scale must be a finite length > 0"):
        prepare(seg, scale=0.0)
    with pytest.raises(ValueError, match=r"origin must have shape \(3,\) or \(4, 3\)"):
        prepare(seg, origin=np.zeros(2))
    with pytest.raises(ConfigError, match="options must be a DtwOptions"):
        dtw(seg, seg, {"band": 1})  # type: ignore[arg-type]


def test_segment_index_grows_and_answers() -> None:
    rng = np.random.default_rng(17)
    index = SegmentIndex(DtwOptions(translate=True))
    with pytest.raises(ValueError, match="SegmentIndex is empty"):
        index.nearest(walk(rng, 3))
    segs = [walk(rng, int(rng.integers(1, 60))) for _ in range(70)]  # > initial capacities
    for i, s in enumerate(segs):
        assert index.add(s) == i
    assert len(index) == 70
    np.testing.assert_allclose(index.segment(33), segs[33] - segs[33][0])
    with pytest.raises(ValueError, match="read-only"):
        index.segment(0)[0, 0] = 1.0
    with pytest.raises(IndexError):
        index.segment(70)
    assert index.nearest(segs[41]) == (41, 0.0)
    idx, dist = index.nearest(segs[41] + 5.0)
    assert idx == 41 and dist == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ConfigError, match="exact_search must be 'pruned' or 'brute'"):
        index.nearest(segs[0], exact_search="fast")  # type: ignore[arg-type]
