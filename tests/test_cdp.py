"""Continuous DP kernel (formulas 7-11): step == block == full table == brute-force paths."""

from __future__ import annotations

import copy
import math
import pickle

import naive_cdp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamrec import InputError
from streamrec.kernels import body_cdp as bc
from streamrec.kernels import cdp as k
from streamrec.kernels.cdp import CdpState, pack_references


def random_case(rng: np.random.Generator, max_len: int = 40, max_ref: int = 8):
    alphabet = int(rng.integers(2, 7))
    x = rng.integers(0, alphabet, size=int(rng.integers(0, max_len + 1))).tolist()
    refs = [
        rng.integers(0, alphabet, size=int(rng.integers(1, max_ref + 1))).tolist()
        for _ in range(int(rng.integers(1, 5)))
    ]
    return x, refs


def stepwise(refs, x):
    state = CdpState(refs)
    scores, starts, cells = [], [], []
    for sym in x:
        sc, sts = state.step(sym)
        scores.append(sc.copy())
        starts.append(sts.copy())
        cells.append(state.end_cells())
    return (
        np.array(scores).reshape(len(x), len(refs)),
        np.array(starts).reshape(len(x), len(refs)),
        cells,
    )


@pytest.mark.parametrize("seed", range(40))
def test_step_equals_block_equals_naive(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, refs = random_case(rng)
    scores, starts, cells = stepwise(refs, x)
    block_scores, block_starts = CdpState(refs).run(x)
    np.testing.assert_array_equal(block_scores, scores)
    np.testing.assert_array_equal(block_starts, starts)
    for r, ref in enumerate(refs):
        table = naive_cdp.cdp_table(x, ref)
        expected = naive_cdp.cdp_scores(x, ref)
        for t in range(len(x)):
            assert scores[t, r] == expected[t][0]
            assert starts[t, r] == expected[t][1]
            S, L, start = (c[r] for c in cells[t])
            assert (S, L, start) == table[t]


@settings(max_examples=60, deadline=None)
@given(
    x=st.lists(st.integers(0, 3), max_size=12),
    refs=st.lists(st.lists(st.integers(0, 3), min_size=1, max_size=5), min_size=1, max_size=3),
)
def test_block_in_chunks_equals_whole(x: list[int], refs: list[list[int]]) -> None:
    whole_s, whole_st = CdpState(refs).run(x)
    state = CdpState(refs)
    cut = len(x) // 3
    a_s, a_st = state.run(x[:cut])
    b_s, b_st = state.run(x[cut:])
    np.testing.assert_array_equal(np.concatenate([a_s, b_s]), whole_s)
    np.testing.assert_array_equal(np.concatenate([a_st, b_st]), whole_st)


@pytest.mark.parametrize("seed", range(25))
def test_kernel_attains_the_minimum_over_all_admissible_paths(seed: int) -> None:
    """Exhaustive enumeration of every CDP path (short strings): min S equals the kernel's
    S(t, N), and the kernel's (L, start) belongs to a path attaining that minimum."""
    rng = np.random.default_rng(1000 + seed)
    alphabet = int(rng.integers(2, 4))
    x = rng.integers(0, alphabet, size=int(rng.integers(1, 10))).tolist()
    ref = rng.integers(0, alphabet, size=int(rng.integers(1, 5))).tolist()
    state = CdpState([ref])
    for t, sym in enumerate(x, start=1):
        state.step(sym)
        s_end, l_end, start = (int(v[0]) if np.isfinite(v[0]) else v[0] for v in state.end_cells())
        paths = list(naive_cdp.all_paths(x, ref, t, len(ref)))
        if not paths:
            assert s_end == math.inf
            continue
        best = min(p[0] for p in paths)
        assert s_end == best
        assert (best, l_end, start) in paths


def test_paths_leave_column_zero_at_t_ge_0_only() -> None:
    # At the first symbol, branch (a) would read a symbol before the stream: not admissible.
    # ref "a": x = "a" -> only (b): S = 0, L = 2, start 0.
    state = CdpState([[5]])
    scores, starts = state.step(5)
    assert (scores[0], starts[0]) == (0.0, 0)
    assert [int(v[0]) for v in state.end_cells()] == [0, 2, 0]
    # Second symbol equal: (a) from (t-2, 0) now exists: S = 0, L = 3, start 0 (tie: a wins).
    scores, starts = state.step(5)
    assert (scores[0], starts[0]) == (0.0, 0)
    assert [int(v[0]) for v in state.end_cells()] == [0, 3, 0]


@pytest.mark.parametrize("seed", range(10))
def test_finds_an_embedded_exact_copy(seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    alphabet = 5
    n = int(rng.integers(2, 7))
    ref = [int(rng.integers(alphabet))]
    while len(ref) < n:  # no two equal neighbours, so the zero-cost path is unique
        s = int(rng.integers(alphabet))
        if s != ref[-1]:
            ref.append(s)
    # Surroundings use symbols absent from the reference (alphabet 5..8).
    before = rng.integers(alphabet, alphabet + 4, size=int(rng.integers(0, 12))).tolist()
    after = rng.integers(alphabet, alphabet + 4, size=int(rng.integers(0, 6))).tolist()
    x = before + ref + after
    scores, starts = CdpState([ref, [99, 98]]).run(x)
    end = len(before) + n - 1
    assert scores[end, 0] == 0.0
    assert starts[end, 0] == len(before)
    assert int(np.argmin(scores[:, 0])) == end
    assert np.all(scores[:, 1] > 0)


def test_reset_behaves_like_new_and_offsets_starts() -> None:
    rng = np.random.default_rng(3)
    x, refs = random_case(rng, max_len=30)
    state = CdpState(refs)
    first = state.run(x)
    state.reset()
    again = state.run(x)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    state.reset(t0=100)
    assert state.t == 100
    shifted = state.run(x)
    np.testing.assert_array_equal(shifted[0], first[0])
    np.testing.assert_array_equal(shifted[1], np.where(first[1] >= 0, first[1] + 100, -1))
    assert state.t == 100 + len(x)


def test_copies_continue_identically() -> None:
    rng = np.random.default_rng(4)
    x, refs = random_case(rng, max_len=30)
    state = CdpState(refs)
    state.run(x[:10])
    clones = [copy.deepcopy(state), pickle.loads(pickle.dumps(state))]
    want_scores, want_starts = (a.copy() for a in state.run(x[10:]))  # the original goes on
    for clone in clones:
        scores, starts = clone.run(x[10:])
        np.testing.assert_array_equal(scores, want_scores)
        np.testing.assert_array_equal(starts, want_starts)
    # and they are what one uninterrupted run gives
    whole = CdpState(refs).run(x)[0][10:]
    np.testing.assert_array_equal(whole, want_scores)


def test_step_allocates_nothing_and_reuses_buffers() -> None:
    state = CdpState([[1, 2], [3]])
    s1, st1 = state.step(1)
    s2, st2 = state.step(2)
    assert s1 is s2 and st1 is st2


def test_empty_input() -> None:
    scores, starts = CdpState([[1, 2, 3]]).run([])
    assert scores.shape == (0, 1) and starts.shape == (0, 1)


def test_kernel_functions_directly() -> None:
    refs, lengths = pack_references([[0, 1], [2, 2, 2]])
    assert refs.tolist() == [[0, 1, -1], [2, 2, 2]] and lengths.tolist() == [2, 3]
    vocab = np.array([0, 1, 2])
    du = np.empty(3)
    k.symbol_distances(vocab, 1, du)
    assert du.tolist() == [1.0, 0.0, 1.0]
    k.symbol_distances(vocab, 7, du)  # a symbol no reference holds
    assert du.tolist() == [1.0, 1.0, 1.0]
    S = np.empty((2, 2, 4))
    path = np.empty((2, 2, 4), dtype=np.int64)
    meta = np.empty(1, dtype=np.int64)
    bc.body_cdp_reset(S, path, meta)
    scores = np.empty((3, 2))
    starts = np.empty((3, 2), dtype=np.int64)
    du_prev = np.empty(3)
    k.symbol_cdp_block(vocab, refs, lengths, S, path, du, du_prev, meta, np.array([0, 1, 2]), 0,
                       scores, starts)  # fmt: skip
    assert scores[1, 0] == 0.0 and starts[1, 0] == 0


@pytest.mark.parametrize(
    "refs,match",
    [
        ([], "at least one reference"),
        ([[1, 2], []], "reference 1 is empty"),
        ([[1.5, 2.0]], "integer symbols"),
        ([[[1, 2]]], "1-D symbol string"),
    ],
)
def test_bad_references(refs: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CdpState(refs)


def test_bad_symbols() -> None:
    state = CdpState([[1]])
    with pytest.raises(InputError, match="symbol must be an int"):
        state.step(1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="symbols must be integers"):
        state.run([0.5])  # type: ignore[list-item]
    assert state.t == 0
