"""Logging that a flood of bad input cannot drown: :class:`RateLimitedLog`."""

from __future__ import annotations

import logging
import time
from typing import Any

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    """Log at most one message per ``key`` every ``interval`` seconds.

    The next message that gets through says how many were suppressed in between, so the
    log shows that a problem goes on without repeating it thousands of times a second.
    """

    def __init__(self, logger: logging.Logger, interval: float = 2.0) -> None:
        self.logger = logger
        self.interval = interval
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, level: int, msg: str, *args: Any) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.interval:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last[key] = now
        n = self._suppressed.pop(key, 0)
        if n:
            msg += " (%d more like this in the last %.0f s)"
            args = (*args, n, now - last if last is not None else 0.0)
        self.logger.log(level, msg, *args)
