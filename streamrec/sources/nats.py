"""Frames from a NATS server (``nats://HOST:PORT/mocap.*.frame``; needs ``nats-py``).

NATS (nats.io; Debian's ``nats-server``, which also speaks MQTT, so capture systems can
keep publishing MQTT) carries each frame as one message. The subject's ``*`` token names
the session, as MQTT's ``+`` level does; payloads are the MQTT source's layouts (the
binary frame or JSON, :mod:`streamrec.frame_codec`). With ``partition=(K, N)`` the
source reads only the sessions whose stable hash (:func:`~streamrec.sessions.shard_of`)
is ``K``: N workers with ``?partition=K/N`` (on one machine or many) split the sessions
between them deterministically, every session on one worker, each seeing every message
and skipping the others' before decoding (``foreign``). nats-py reconnects on its own;
a server that never answers within ``connect_timeout`` is a clear
:class:`~streamrec.errors.SourceError`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Sequence
from typing import Any

from ..errors import ConfigError, SourceError
from ..frame_codec import FrameDecodeError, decode_payload
from ..limits import BACK_GAP_S, MAX_GAP_S, MAX_PAYLOAD_BYTES
from ..sessions import session_problem
from .base import QueueSource

__all__ = ["NatsSource"]

log = logging.getLogger(__name__)


class NatsSource(QueueSource):
    """Frames published on ``subject`` (one ``*`` token: the session) at ``servers``."""

    def __init__(
        self,
        markers: Sequence[str],
        servers: Sequence[str],
        subject: str = "mocap.*.frame",
        payload: str = "auto",
        queue_size: int = 4096,
        *,
        partition: tuple[int, int] | None = None,
        connect_timeout: float = 30.0,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        max_payload: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        super().__init__(
            queue_size, logger=log, max_gap=max_gap, back_gap=back_gap, max_payload=max_payload
        )
        tokens = subject.split(".")
        if not subject or any(not t for t in tokens) or tokens.count("*") > 1 or ">" in tokens:
            raise ConfigError(
                f"NATS subject {subject!r}: dot-separated tokens with at most one '*' (the "
                "session), e.g. mocap.*.frame"
            )
        if payload not in ("auto", "binary", "json"):
            raise ConfigError(f"payload must be auto, binary or json, got {payload!r}")
        if partition is not None and not (0 <= partition[0] < partition[1]):
            raise ConfigError(f"partition K/N needs 0 <= K < N, got {partition[0]}/{partition[1]}")
        self.markers = tuple(markers)
        self.servers = list(servers)
        self.subject = subject
        self.payload = payload
        self.shard = partition
        self.connect_timeout = float(connect_timeout)
        self._level = tokens.index("*") if "*" in tokens else None
        self._index = {m: i for i, m in enumerate(self.markers)}
        self._nc: Any = None

    @property
    def name(self) -> str:
        return f"NATS {','.join(self.servers)} {self.subject}"

    async def _open(self) -> None:
        try:
            import nats
        except ImportError as exc:
            raise SourceError(
                "a nats:// source needs nats-py: pip install 'streamrec[nats]'"
            ) from exc

        async def error(exc: Exception) -> None:
            log.warning("%s: %s", self.name, exc)

        try:
            self._nc = await asyncio.wait_for(
                nats.connect(servers=self.servers, connect_timeout=min(5.0, self.connect_timeout),
                             max_reconnect_attempts=-1, allow_reconnect=True,
                             error_cb=error, name="streamrec"),
                self.connect_timeout,
            )  # fmt: skip
        except Exception as exc:
            raise SourceError(
                f"{self.name}: no NATS server answered within {self.connect_timeout:g} s: "
                f"{type(exc).__name__}: {exc}"
            ) from exc
        await self._nc.subscribe(self.subject, cb=self._message)
        await self._nc.flush()

    async def _shutdown(self) -> None:
        nc, self._nc = self._nc, None
        if nc is not None:
            try:
                await asyncio.wait_for(nc.drain(), 5.0)
            except Exception as exc:  # closing anyway
                log.debug("%s: drain failed: %s", self.name, exc)

    async def _message(self, msg: Any) -> None:
        received = time.perf_counter()
        self._stats.received += 1
        subject = msg.subject
        session = "default"
        if self._level is not None:
            session = subject.split(".")[self._level]
            if session not in self._last_time and (why := session_problem(session)):
                self._malformed(why, subject)
                return
        if self._foreign(session):
            return
        data = msg.data
        if self._oversize(len(data), subject):
            return
        try:
            frame = decode_payload(
                bytes(data), self.payload, self.markers, session=session, received=received,
                index=self._index,
            )  # fmt: skip
        except FrameDecodeError as exc:
            self._malformed(str(exc), subject, len(data))
            return
        if frame.unknown:
            self._unknown_markers(frame.unknown, session)
        self._offer(frame.frame)
