"""An asyncio event loop on virtual time, for tests of pacing that must not depend on how
fast the machine is: when nothing is ready, the loop's clock jumps to the next timer
instead of waiting for it."""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

T = TypeVar("T")


class VirtualClockLoop(asyncio.SelectorEventLoop):
    """``time()`` is virtual (starts at 0); waiting ``timeout`` seconds with nothing ready
    advances it by ``timeout`` at once. Sockets still work (polled without waiting)."""

    def __init__(self) -> None:
        super().__init__(selectors.DefaultSelector())
        self._now = 0.0
        real = self._selector.select

        def select(timeout: float | None = None) -> list[Any]:
            events = real(0)
            if not events and timeout is not None and timeout > 0:
                self._now += timeout
            return events

        self._selector.select = select  # type: ignore[method-assign]

    def time(self) -> float:
        return self._now


def run_virtual(coro_fn: Callable[[], Awaitable[T]]) -> T:
    """Run ``coro_fn()`` on a :class:`VirtualClockLoop`."""
    loop = VirtualClockLoop()
    try:
        return loop.run_until_complete(coro_fn())  # type: ignore[arg-type]
    finally:
        loop.close()
