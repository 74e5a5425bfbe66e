"""Events to a NATS server: ``PREFIX.SESSION.TYPE`` (``motion``, ``segment``, ``candidate``,
``cancel``), each the event's JSON plus its ``session`` (needs ``nats-py``).

A session name's dots (allowed in session names, token separators in NATS subjects)
become ``_`` in the subject; the payload's ``session`` keeps the name as it was.
Publishing is fire-and-forget as NATS core is; :meth:`aclose` flushes and drains, so
what was sent before it reached the server.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Collection, Sequence
from typing import Any

from streamrec.errors import ConfigError, InputError, SinkError, StreamrecError
from streamrec.live.sinks.base import Event, Sink, event_json

__all__ = ["NatsSink"]

log = logging.getLogger(__name__)


class NatsSink(Sink):
    """Publishes every event on ``PREFIX.SESSION.TYPE`` at ``servers`` (module docstring)."""

    def __init__(
        self,
        servers: Sequence[str],
        prefix: str = "streamrec",
        *,
        symbol_names: dict[int, str] | None = None,
        connect_timeout: float = 30.0,
        events: Collection[str] | None = None,
    ) -> None:
        super().__init__(events)
        if not prefix or any(not t or t in ("*", ">") for t in prefix.split(".")):
            raise ConfigError(f"NATS subject prefix {prefix!r}: dot-separated, no wildcards")
        self.servers = list(servers)
        self.prefix = prefix
        self.symbol_names = symbol_names
        self.connect_timeout = float(connect_timeout)
        self._nc: Any = None

    def subject(self, kind: str, session: str) -> str:
        return f"{self.prefix}.{session.replace('.', '_')}.{kind}"

    async def send(self, event: Event, session: str = "default") -> None:
        if self.closed:
            raise StreamrecError("NatsSink: closed; send() after aclose()")
        if self._left_out(event):
            return
        try:
            obj = {**event_json(event, self.symbol_names), "session": session}
            payload = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        except (TypeError, ValueError) as exc:
            self._stats.failed += 1
            raise InputError(f"NatsSink cannot encode {event!r}: {exc}") from exc
        await self.open()
        try:
            await self._nc.publish(self.subject(str(obj.get("type")), session), payload)
        except Exception:
            self._stats.failed += 1
            raise
        self._stats.sent += 1

    async def _open(self) -> None:
        try:
            import nats
        except ImportError as exc:
            raise SinkError("a nats:// sink needs nats-py: pip install 'streamrec[nats]'") from exc
        try:
            self._nc = await asyncio.wait_for(
                nats.connect(servers=self.servers, connect_timeout=min(5.0, self.connect_timeout),
                             max_reconnect_attempts=-1, name="streamrec-sink"),
                self.connect_timeout,
            )  # fmt: skip
        except Exception as exc:
            raise SinkError(
                f"NATS sink {','.join(self.servers)}: no server answered within "
                f"{self.connect_timeout:g} s: {type(exc).__name__}: {exc}"
            ) from exc

    async def _close(self) -> None:
        nc, self._nc = self._nc, None
        if nc is not None:
            try:
                await asyncio.wait_for(nc.drain(), 10.0)
            except Exception as exc:
                log.warning("NATS sink: drain failed: %s", exc)
