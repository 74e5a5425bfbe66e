"""Numba flags, set in one place for every kernel."""

from __future__ import annotations

from typing import Any

import numba

#: Options every kernel is compiled with. ``cache=True`` writes the machine code next to
#: the module (``__pycache__``) so a second process does not recompile.
JIT_OPTIONS: dict[str, Any] = {"nopython": True, "cache": True, "nogil": True}


def jit(func: Any) -> Any:
    """Compile ``func`` with the project's kernel options."""
    return numba.njit(**JIT_OPTIONS)(func)
