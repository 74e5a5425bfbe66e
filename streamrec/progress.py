"""Progress on a terminal: tqdm bars on stderr while long work runs, nothing otherwise
(a pipe, a log file, a test). tqdm is the well-kept library for this; a bar is made only
when stderr is a terminal."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["bar", "compile_notice", "stages"]


def _tty() -> bool:
    return sys.stderr.isatty()


def bar(label: str) -> Callable[[int, int], None] | None:
    """``show(done, total)`` drawing one bar, or None when stderr is not a terminal."""
    if not _tty():
        return None
    from tqdm import tqdm

    state: dict[str, Any] = {}

    def show(done: int, total: int) -> None:
        b = state.get("bar")
        if b is None:
            b = state["bar"] = tqdm(total=total, desc=label, file=sys.stderr, leave=False)
        b.update(done - b.n)
        if done >= total:
            b.close()
            state.pop("bar")

    return show


def stages(label: str) -> Callable[[str, int, int], None] | None:
    """``show(stage, done, total)``: one bar per stage of ``label``'s work, or None."""
    if not _tty():
        return None
    bars: dict[str, Callable[[int, int], None]] = {}

    def show(stage: str, done: int, total: int) -> None:
        name = stage.split()[0]
        if name not in bars:
            made = bar(f"{label}: {name}")
            if made is None:  # pragma: no cover - stderr stopped being a terminal
                return
            bars[name] = made
        bars[name](done, total)
        if done >= total:
            bars.pop(name, None)

    return show


def compile_notice(command: str) -> None:
    """Say so, in one line, when numba has no compiled kernels cached yet (the first run
    after installing compiles them for about a minute or two; later runs load them)."""
    kernels = Path(__file__).resolve().parent / "kernels" / "__pycache__"
    if not any(kernels.glob("*.nbi")):
        print(
            f"streamrec {command}: first run: compiling the numba kernels (once; later runs "
            "load them from the cache)",
            file=sys.stderr,
            flush=True,
        )
