"""Numba flags, set in one place for every kernel."""

from __future__ import annotations

import os
from typing import Any

import numba

#: Options every kernel is compiled with (``njit`` is always nopython). ``cache=True``
#: writes the machine code next to the module (``__pycache__``) so a second process does
#: not recompile.
JIT_OPTIONS: dict[str, Any] = {
    "cache": os.environ.get("STREAMREC_NO_CACHE") is None,
    "nogil": True,
    "error_model": "numpy",
}


def jit(func: Any) -> Any:
    """Compile ``func`` with the project's kernel options."""
    return numba.njit(**JIT_OPTIONS)(func)


#: For kernels that allocate nothing: no reference counting at all. Every array they
#: touch is owned by the Python caller, and counting references on each helper call
#: (which numba's pruning pass does not always remove) made the segmenter 6x slower.
NOALLOC_OPTIONS: dict[str, Any] = {**JIT_OPTIONS, "_nrt": False}


def jit_noalloc(func: Any) -> Any:
    """Compile a kernel that never allocates (numba raises if it tries)."""
    return numba.njit(**NOALLOC_OPTIONS)(func)


def jit_noalloc_inline(func: Any) -> Any:
    """A small non-allocating helper, inlined into its callers at numba IR level (about
    2x faster per frame for the segmenter's per-part helpers; slower to compile once)."""
    return numba.njit(inline="always", **NOALLOC_OPTIONS)(func)


#: For reductions that may be reordered (SIMD): the pose distances. Results differ from a
#: sequential sum in the last bits only, and are the same in streaming and in one call.
FAST_NOALLOC_OPTIONS: dict[str, Any] = {**NOALLOC_OPTIONS, "fastmath": True}


def jit_noalloc_fast(func: Any) -> Any:
    """:func:`jit_noalloc` with ``fastmath`` (reassociated float sums)."""
    return numba.njit(**FAST_NOALLOC_OPTIONS)(func)


def jit_noalloc_shared(func: Any) -> Any:
    """A non-allocating helper off the hot path that several kernels call: compiled once
    on its own (its helpers inlined into it) instead of inlined into every caller. The
    segmenter's ``_end_run`` (a run's end: rare) this way compiles the two kernels in 9 s
    less, at no cost per frame; its rare per-axis helpers (a candidate, a piece's end, a
    hard merge) in 18 s less again, for about 10 % of the kernel's time per frame, which
    is a fifth of ``update_block``'s (``bench/bench_compile.py``, ``bench/bench_segment.py``)."""
    return numba.njit(**NOALLOC_OPTIONS)(func)
