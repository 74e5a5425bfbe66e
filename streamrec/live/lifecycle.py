"""What every source and sink shares: ``start`` once, ``close`` once (both idempotent in
the classes), and ``async with`` doing the two around the block, whatever happens in it."""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self

__all__ = ["Lifecycle"]


class Lifecycle(ABC):
    """``async with thing:`` is ``await thing.start()`` ... ``await thing.close()``."""

    @abstractmethod
    async def start(self) -> None:
        """Acquire what it needs (a socket, a connection task, a file)."""

    @abstractmethod
    async def close(self) -> None:
        """Release it; a second call does nothing."""

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()
