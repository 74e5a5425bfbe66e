"""Frames from a NATS server (``nats://HOST:PORT/mocap.*.frame``; needs ``nats-py``).

NATS (nats.io; Debian's ``nats-server``, which also speaks MQTT, so capture systems can
keep publishing MQTT) carries each frame as one message. The subject's ``*`` token names
the session, as MQTT's ``+`` level does; payloads are the MQTT source's layouts (the
binary frame or JSON, :mod:`streamrec.live.codecs.frames`). With ``partition=(K, N)`` the
source reads only the sessions whose stable hash (:func:`~streamrec.live.sessions.shard_of`)
is ``K``: N workers with ``?partition=K/N`` (on one machine or many) split the sessions
between them deterministically, every session on one worker, each seeing every message
and skipping the others' before decoding (``foreign``).

With ``group=NAME`` instead, the workers of the group share the sessions among those
alive (:mod:`streamrec.live.fleet`): heartbeats on ``_streamrec.fleet.NAME`` every
``heartbeat`` seconds, a worker silent for ``timeout`` seconds is gone and its sessions
move to their standbys, which replay the last ``window`` seconds they kept; the motions
the fleet reported (heard on ``EVENTS.*.motion``) are not reported twice. nats-py
reconnects on its own;
a server that never answers within ``connect_timeout`` is a clear
:class:`~streamrec.errors.SourceError`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import secrets
import socket
import time
from collections.abc import Sequence
from typing import Any

from streamrec.errors import ConfigError, SourceError
from streamrec.limits import BACK_GAP_S, MAX_GAP_S, MAX_PAYLOAD_BYTES
from streamrec.live.fleet import (
    ACTIVE,
    JOINING,
    LEAVING,
    NONE,
    OWN,
    Heartbeat,
    Membership,
    check_group,
)
from streamrec.live.sessions import session_problem
from streamrec.live.sources.handover import Handover
from streamrec.live.sources.payload import PayloadSource
from streamrec.marker_names import MarkerIndex

__all__ = ["NatsSource"]

log = logging.getLogger(__name__)


class NatsSource(PayloadSource):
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
        group: str | None = None,
        partitions: int | None = None,
        heartbeat: float = 0.25,
        timeout: float = 1.0,
        window: float = 10.0,
        events: str = "streamrec",
        connect_timeout: float = 30.0,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        max_payload: int = MAX_PAYLOAD_BYTES,
    ) -> None:
        super().__init__(
            queue_size, logger=log, max_gap=max_gap, back_gap=back_gap, max_payload=max_payload
        )
        tokens = subject.split(".")
        stars = 2 if partitions is not None else 1
        if not subject or any(not t for t in tokens) or tokens.count("*") > stars or ">" in tokens:
            raise ConfigError(
                f"NATS subject {subject!r}: dot-separated tokens with at most one '*' (the "
                "session), e.g. mocap.*.frame"
                if partitions is None
                else f"NATS subject {subject!r}: with partitions, two '*' tokens (the partition "
                "the server's mapping put first, then the session), e.g. part.*.*.frame"
            )
        if partitions is not None:
            if not (isinstance(partitions, int) and partitions >= 1):
                raise ConfigError(f"partitions must be a whole number >= 1, got {partitions!r}")
            if tokens.count("*") != 2:
                raise ConfigError(
                    f"NATS subject {subject!r}: with partitions, two '*' tokens (the partition "
                    "the server's mapping put first, then the session), e.g. part.*.*.frame"
                )
        if payload not in ("auto", "binary", "json"):
            raise ConfigError(f"payload must be auto, binary or json, got {payload!r}")
        if partition is not None and not (0 <= partition[0] < partition[1]):
            raise ConfigError(f"partition K/N needs 0 <= K < N, got {partition[0]}/{partition[1]}")
        if group is not None:
            check_group(group)
            if partition is not None:
                raise ConfigError("a NATS source takes partition=K/N or group=NAME, not both")
            if not 0 < heartbeat < timeout:
                raise ConfigError(
                    f"fleet heartbeat ({heartbeat!r} s) must be > 0 and below its timeout "
                    f"({timeout!r} s)"
                )
            if not (math.isfinite(window) and window > 0):
                raise ConfigError(f"fleet window must be a number of seconds > 0, got {window!r}")
        self.group = group
        self.heartbeat = float(heartbeat)
        self.timeout = float(timeout)
        self.window = float(window)
        self.events = events
        self.member = f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(3)}"
        self._handover: Handover | None = None
        self._fleet_task: asyncio.Task[None] | None = None
        self.markers = tuple(markers)
        self.servers = list(servers)
        self.subject = subject
        self.payload = payload
        self.shard = partition
        self.connect_timeout = float(connect_timeout)
        stars_at = [i for i, t in enumerate(tokens) if t == "*"]
        self.partitions = partitions
        self._part_level = stars_at[0] if partitions is not None else None
        self._level = stars_at[-1] if stars_at else None
        self._part_of: dict[str, int] = {}  # session -> its partition (as the server put it)
        self._subs: dict[int, Any] = {}  # partition -> subscription
        self._resubscribing: asyncio.Task[None] | None = None
        self._index = MarkerIndex(self.markers)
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
        if self.group is not None:
            membership = Membership(self.member, self.timeout)
            self._handover = Handover(self, membership, self.window, log, self._key)
            await self._nc.subscribe(self._fleet_subject, cb=self._beat)
            await self._nc.subscribe(f"{self.events}.*.motion", cb=self._motion)
        if self.partitions is None:
            await self._nc.subscribe(self.subject, cb=self._message)
        else:
            await self._resubscribe()
        await self._nc.flush()
        if self._handover is not None:
            self._fleet_task = asyncio.get_running_loop().create_task(self._fleet())

    def _key(self, session: str) -> str:
        """What the fleet assigns: the session, or with partitions its partition."""
        if self.partitions is None:
            return session
        return f"partition-{self._part_of.get(session, -1)}"

    def _wanted(self) -> set[int]:
        """The partitions to subscribe to: the group's own and standby ones, or those of
        ``shard`` (K/N: every N-th from K), or all."""
        assert self.partitions is not None
        every = range(self.partitions)
        if self._handover is not None:
            m = self._handover.membership
            return {p for p in every if m.role(f"partition-{p}") != NONE}
        if self.shard is not None:
            k, n = self.shard
            return {p for p in every if p % n == k}
        return set(every)

    async def _resubscribe(self) -> None:
        """Subscribe to the partitions :meth:`_wanted` gives, and only those."""
        wanted = self._wanted()
        tokens = self.subject.split(".")
        assert self._part_level is not None
        for p in sorted(set(self._subs) - wanted):
            with contextlib.suppress(Exception):
                await self._subs.pop(p).unsubscribe()
        for p in sorted(wanted - set(self._subs)):
            tokens[self._part_level] = str(p)
            self._subs[p] = await self._nc.subscribe(".".join(tokens), cb=self._message)

    def _reassign(self) -> None:
        assert self._handover is not None
        if self.closed:  # (stopping: its members heard, for the leave; no more moves)
            return
        self._handover.reassign()
        if self.partitions is not None and self._nc is not None:
            previous = self._resubscribing

            async def again() -> None:
                if previous is not None:
                    await previous
                await self._resubscribe()

            self._resubscribing = asyncio.get_running_loop().create_task(again())

    @property
    def _fleet_subject(self) -> str:
        return f"_streamrec.fleet.{self.group}"

    async def _fleet(self) -> None:
        """Heartbeats; joining for ``window`` seconds, then active; members expired."""
        assert self._handover is not None
        membership = self._handover.membership
        joined = time.monotonic() + self.window
        log.info("%s: joining group %r as %s: keeping frames for %.3g s before taking "
                 "sessions", self.name, self.group, self.member, self.window)  # fmt: skip
        while True:
            now = time.monotonic()
            if not membership.active and now >= joined:
                membership.active = True
                log.info("%s: active in group %r (members: %s)", self.name, self.group,
                         ", ".join(membership.members()))  # fmt: skip
                self._reassign()
            state = ACTIVE if membership.active else JOINING
            with contextlib.suppress(Exception):  # (a reconnecting client: the next one)
                await self._nc.publish(self._fleet_subject, Heartbeat(self.member, state).encode())
            gone = membership.expire(now)
            if gone:
                log.warning("%s: group %r: %s silent for %.3g s: taking over its sessions",
                            self.name, self.group, ", ".join(gone), self.timeout)  # fmt: skip
                self._reassign()
            await asyncio.sleep(self.heartbeat)

    async def _beat(self, msg: Any) -> None:
        assert self._handover is not None
        try:
            beat = Heartbeat.decode(msg.data)
        except ValueError as exc:
            self._log("heartbeat", logging.WARNING, "%s: a bad heartbeat on %s: %s",
                      self.name, msg.subject, exc)  # fmt: skip
            return
        if self._handover.membership.heard(beat, time.monotonic()):
            log.info("%s: group %r: %s is %s", self.name, self.group, beat.member, beat.state)
            self._reassign()

    async def _motion(self, msg: Any) -> None:
        assert self._handover is not None
        try:
            obj = json.loads(msg.data)
            label = obj.get("label")
            self._handover.heard_motion(
                str(obj["session"]), float(obj["end"]), label if isinstance(label, str) else None
            )
        except (ValueError, KeyError, TypeError):
            return  # (not ours to judge: the sink's consumers see it)

    async def _shutdown(self) -> None:
        if self._resubscribing is not None:
            with contextlib.suppress(Exception):
                await self._resubscribing
        if self._fleet_task is not None:
            self._fleet_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._fleet_task
        if self._handover is not None:
            # Say so, and hear whether the others stay: a worker that leaves alone hands
            # its sessions on (released, unflushed); a fleet that stops flushes them.
            with contextlib.suppress(Exception):
                leaving = Heartbeat(self.member, LEAVING).encode()
                await self._nc.publish(self._fleet_subject, leaving)
                await self._nc.flush(timeout=1)
            await asyncio.sleep(2 * self.heartbeat)
            self._handover.membership.expire(time.monotonic())
            released = self._handover.release_all()
            if released:
                log.info("%s: left group %r: %d sessions handed to the others", self.name,
                         self.group, released)  # fmt: skip
            await self._handover.finish(timeout=self.window + 2.0)
            await self._handover.aclose()
        nc, self._nc = self._nc, None
        if nc is not None:
            try:
                await asyncio.wait_for(nc.drain(), 5.0)
            except Exception as exc:  # closing anyway
                log.debug("%s: drain failed: %s", self.name, exc)

    def _partition_known(self, session: str, token: str, subject: str) -> bool:
        """Note ``session``'s partition from its subject; False (malformed) if the token
        is not one of the ``partitions``."""
        if str(self._part_of.get(session)) == token:
            return True
        assert self.partitions is not None
        if not (token.isdigit() and int(token) < self.partitions):
            self._malformed(f"partition {token!r} is not 0-{self.partitions - 1}", subject)
            return False
        if session not in self._part_of and len(self._part_of) >= 65536:
            self._part_of.pop(next(iter(self._part_of)))
        self._part_of[session] = int(token)
        return True

    async def _message(self, msg: Any) -> None:
        received = time.perf_counter()
        self._stats.received += 1
        subject = msg.subject
        session = "default"
        tokens = subject.split(".")
        if self._level is not None:
            session = tokens[self._level]
        # (a worker's shard before the name is judged: one worker alone counts a bad one)
        if self._handover is None and self.partitions is None and self._foreign(session):
            return
        if self._level is not None:
            if session not in self._last_time and (why := session_problem(session)):
                self._malformed(why, subject)
                return
            if self._part_level is not None and not self._partition_known(
                session, tokens[self._part_level], subject
            ):
                return
        role = OWN if self._handover is None else self._handover.role(session)
        if role == NONE:
            self._stats.foreign += 1
            return
        frame = self._decode(msg.data, subject, session, received)
        if frame is None:
            return
        if role == OWN:
            self._offer(frame.frame)
        else:  # standby, or replaying: kept, in order behind the replay
            self._handover.keep(frame.frame)  # type: ignore[union-attr]
