"""A source's seat in a fleet: which sessions it reads, keeps or skips, and the moves.

:class:`Handover` holds a worker's role for every session it has seen
(:meth:`~streamrec.live.fleet.Membership.role`), the last ``window`` seconds of frames of the
sessions it is standby for, and the end of the last motion the fleet reported for each
session (heard on the engine). When the members change (:meth:`reassign`):

* a session this worker now owns is *taken over*: a
  :meth:`~streamrec.events.Frame.takeover` marker, then its kept frames, then its live
  ones, all in order (the session's new frames wait behind the replay);
* a session it owned and no longer does is *released*: a
  :meth:`~streamrec.events.Frame.release` marker, and its frames are skipped from then on;
* a session it is no longer standby for: its kept frames are dropped.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from collections.abc import Callable, Coroutine
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from streamrec.events import Frame
from streamrec.live.fleet import NONE, OWN, Membership

if TYPE_CHECKING:
    from streamrec.live.sources.base import QueueSource

TRACKED_SESSIONS = 8192  # (as the sources' order checks)

__all__ = ["REPLAYING", "Handover"]

#: The role of a session being taken over: its frames are kept until the replay is done.
REPLAYING = "replaying"


class Handover:
    """The roles, kept frames and moves of ``source`` in a fleet (module docstring)."""

    def __init__(
        self,
        source: QueueSource,
        membership: Membership,
        window: float,
        logger: logging.Logger,
        key: Callable[[str], str] = str,
    ) -> None:
        self.source = source
        self.key = key  # what the fleet assigns for a session: itself, or its partition
        self.membership = membership
        self.window = float(window)
        self._log = logger
        self._roles: dict[str, str] = {}
        self._kept: dict[str, deque[Frame]] = {}
        #: per session and label, the end of the last motion the fleet reported (label
        #: ``""``: one whose message named none)
        self.reported: dict[str, dict[str, float]] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    def role(self, session: str) -> str:
        """This worker's role for ``session`` (``own``, ``standby``, ``replaying``,
        ``none``), remembered until the members change."""
        role = self._roles.get(session)
        if role is None:
            if len(self._roles) >= TRACKED_SESSIONS:  # forget a session it does not read
                old = next((s for s, r in self._roles.items() if r == NONE), None)
                self._roles.pop(old if old is not None else next(iter(self._roles)))
            role = self._roles[session] = self.membership.role(self.key(session))
        return role

    def keep(self, frame: Frame) -> None:
        """Keep ``frame`` of a session this worker is standby for (the last ``window``
        seconds of it; a frame whose time does not increase starts the kept span afresh)."""
        kept = self._kept.setdefault(frame.session, deque())
        if kept and not frame.time > kept[-1].time:
            kept.clear()
        kept.append(frame)
        while frame.time - kept[0].time > self.window:
            kept.popleft()
        self.source._stats.standby += 1

    def heard_motion(self, session: str, end: float, label: str | None = None) -> None:
        """The fleet reported a motion (``label``) of ``session`` ending at ``end`` s."""
        if not math.isfinite(end):
            return
        if session not in self.reported and len(self.reported) >= TRACKED_SESSIONS:
            self.reported.pop(next(iter(self.reported)))
        ends = self.reported.setdefault(session, {})
        key = label or ""
        ends[key] = max(end, ends.get(key, -math.inf))

    def reassign(self) -> None:
        """Move the sessions whose role the members' change altered (module docstring)."""
        for session, old in list(self._roles.items()):
            new = self.membership.role(self.key(session))
            if new == old or (old == REPLAYING and new == OWN):
                continue
            if old in (OWN, REPLAYING):
                self._roles[session] = new
                self._release(session)
            elif new == OWN:
                self._roles[session] = REPLAYING
                self._spawn(self._take(session))
            else:
                self._roles[session] = new
            if new == NONE:
                self._kept.pop(session, None)

    def release_all(self) -> int:
        """At a graceful stop with other members alive: hand every session this worker
        reads to them (released, not flushed). How many it released."""
        if not [m for m in self.membership.members() if m != self.membership.me]:
            return 0
        mine = [s for s, r in self._roles.items() if r in (OWN, REPLAYING)]
        for session in mine:
            self._roles[session] = NONE
            self._release(session)
        return len(mine)

    async def finish(self, timeout: float) -> None:
        """Let the moves under way end (a takeover's replay of at most ``window`` seconds
        of frames), at most ``timeout`` seconds: a worker that stops while it takes a
        session over recognizes the kept frames before it flushes."""
        if self._tasks:
            await asyncio.wait(list(self._tasks), timeout=timeout)

    async def aclose(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    # -- moves ----------------------------------------------------------------------------

    def _release(self, session: str) -> None:
        src = self.source
        src._stats.released += 1
        src.forget_session(session)
        self._log.info("%s: session %r: another worker takes it over", src.name, session)
        marker = Frame.release(session)
        queue = src._queue
        if queue is not None and not queue.full():
            queue.put_nowait(marker)
        else:
            self._spawn(self._put(marker))

    async def _take(self, session: str) -> None:
        src = self.source
        ends = self.reported.get(session, {})
        until = max(ends.values(), default=-math.inf)
        labelled = {label: end for label, end in ends.items() if label}
        await self._put(Frame.takeover(session, until, labelled))
        kept = self._kept.get(session, deque())
        n = 0
        while kept and self._roles.get(session) == REPLAYING:
            await self._room()
            src._offer(replace(kept.popleft(), received=0.0), replay=True)
            n += 1
        if self._roles.get(session) == REPLAYING:
            self._roles[session] = OWN
            self._kept.pop(session, None)
        src._stats.taken_over += 1
        src._stats.replayed += n
        self._log.info(
            "%s: session %r: taken over, %d kept frames replayed (motions reported until %s)",
            src.name,
            session,
            n,
            "none" if until == -math.inf else f"{until:.3f} s",
        )

    async def _put(self, marker: Frame) -> None:
        await self._room()
        queue = self.source._queue
        if queue is not None:
            queue.put_nowait(marker)

    async def _room(self) -> None:
        """Wait while the queue is over half full: a replay leaves the other half to the
        live frames, which are never dropped for it."""
        queue = self.source._queue
        while queue is not None and queue.qsize() >= max(1, queue.maxsize // 2):
            await asyncio.sleep(0.002)

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
