"""What the live view shows, kept and fanned out: the pipeline's side of ``--view``.

:class:`ViewHub` is a sink of the pipeline (``send``: events; ``write_frames``: the
accepted frames of a session; ``observe``: the status every tick). It keeps, per
session, the last ``history_s`` seconds of events, the current symbol of each body part
and the last pose, so a page that opens (or reconnects) mid-take gets all of that at
once (:meth:`snapshot`). Everything new goes to every page as JSON text through a
bounded queue per page: a page that falls behind loses messages (counted, and shown to
it), never the pipeline's time. Poses go out at most ``max_fps`` times a second per
session whatever the capture rate, and only to the pages that show that session
(:meth:`watch`): a page shows one performer's skeleton at a time.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from streamrec.events import Cancel, Candidate, Detection, Frame, Symbol
from streamrec.live.sinks.base import event_json

__all__ = ["END", "Page", "ViewHub"]

#: The last message a page gets: the stream ended.
END = json.dumps({"type": "end"})

#: Canonical point pairs drawn as bones (those both present in the model's points).
BONES = (
    ("head_top", "head"), ("head", "neck"), ("neck", "chest"), ("chest", "spine"),
    ("spine", "pelvis"), ("neck", "l_shoulder"), ("l_shoulder", "l_elbow"),
    ("l_elbow", "l_wrist"), ("l_wrist", "l_hand"), ("neck", "r_shoulder"),
    ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("r_wrist", "r_hand"),
    ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"), ("l_ankle", "l_heel"),
    ("l_ankle", "l_toe"), ("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
    ("r_ankle", "r_heel"), ("r_ankle", "r_toe"),
)  # fmt: skip


@dataclass(eq=False)
class Page:
    """One open page: its queue of JSON messages and what it lost to a full queue."""

    queue: asyncio.Queue[str]
    dropped: int = 0
    watch: str | None = None  # the session whose poses it gets


@dataclass
class _Session:
    events: deque[dict[str, Any]] = field(default_factory=deque)
    symbols: dict[str, dict[str, Any]] = field(default_factory=dict)
    last: Frame | None = None  # the last accepted frame (its pose made into JSON on demand)
    pose: str | None = None  # the pose message of ``last`` once made
    sent_at: float = -math.inf  # perf_counter of the last pose sent
    frames: int = 0
    newest: float = -math.inf  # the newest stream time seen


class ViewHub:
    """The view's state and its pages (module docstring)."""

    def __init__(
        self,
        points: Sequence[str],
        up: str = "z",
        *,
        mapper: Callable[[np.ndarray], np.ndarray] | None = None,
        history_s: float = 30.0,
        max_fps: float = 30.0,
        page_queue: int = 1024,
        max_sessions: int = 256,
    ) -> None:
        self.points = tuple(points)
        self.up = up
        self.mapper = mapper  # markers -> the points (a marker set's skeleton map)
        self.history_s = float(history_s)
        self.min_interval = 1.0 / float(max_fps)
        self.page_queue = int(page_queue)
        self.max_sessions = int(max_sessions)
        self.pages: set[Page] = set()
        self.sessions: dict[str, _Session] = {}
        self.dropped = 0  # messages pages lost, all pages
        self._health: str | None = None
        #: the stream ended: a page opened later is told so (not "live" at the last rate)
        self.ended = False
        self._truth: dict[str, str] = {}  # session -> its "truth" message
        self._teach: str | None = None  # the teaching panel's last message (run --teach)
        self._hello = json.dumps({
            "type": "hello", "points": list(self.points), "up": up,
            "bones": [b for b in BONES if b[0] in self.points and b[1] in self.points],
            "history_s": self.history_s,
        })  # fmt: skip

    # -- the pipeline's side (a sink) -----------------------------------------------------

    async def send(self, event: object, session: str = "default") -> None:
        s = self._session(session)
        obj = {**event_json(event), "session": session}
        if isinstance(event, Symbol):
            s.symbols[event.part] = obj
        elif isinstance(event, Detection | Candidate | Cancel):
            s.events.append(obj)
            s.newest = max(s.newest, _end(obj))
            while s.events and _end(s.events[0]) < s.newest - self.history_s:
                s.events.popleft()
        self._broadcast(json.dumps(obj, allow_nan=False))

    def write_frames(self, session: str, frames: Sequence[Frame]) -> None:
        """The accepted frames of ``session``: its pose, at most ``max_fps`` a second."""
        s = self._session(session)
        s.frames += len(frames)
        s.last = frames[-1]
        s.pose = None
        s.newest = max(s.newest, s.last.time)
        watching = [page for page in self.pages if page.watch == session]
        if not watching:  # (JSON only for a page that shows it, or for a snapshot)
            return
        now = time.perf_counter()
        if now - s.sent_at < self.min_interval:
            return
        s.sent_at = now
        pose = self._pose(session, s)
        for page in watching:
            if not _offer(page, pose):
                self.dropped += 1

    def observe(self, status: Any) -> None:
        """The pipeline's status every tick: the stream's health, for every page."""
        self._health = json.dumps({
            "type": "health", "fps": round(status.fps, 1), "frames": status.frames,
            "sessions": status.sessions, "motions": status.motions,
            "losses": status.losses, "latency_p50_ms": _ms(status.latency_p50),
            "latency_p99_ms": _ms(status.latency_p99), "view_dropped": self.dropped,
            "ended": False,
        })  # fmt: skip
        self._broadcast(self._health)

    def truth(self, session: str, labels: Sequence[Any], period: float = 0.0) -> None:
        """The true motions of ``session`` (a replayed file's labels), on the timeline
        under what is recognized; ``period``: a looped file's pass, every pass shows them."""
        msg = json.dumps({
            "type": "truth", "session": session, "period": float(period),
            "labels": [[lab.label, float(lab.start), float(lab.end)] for lab in labels],
        })  # fmt: skip
        self._truth[session] = msg
        self._broadcast(msg)

    def teaching(self, text: str, examples: int) -> None:
        """``run --teach``: the page shows its panel (label, record / stop / train) with
        the teacher's last answer and the number of examples."""
        self._teach = json.dumps({"type": "teach", "text": text, "examples": examples})
        self._broadcast(self._teach)

    async def aclose(self) -> None:
        """The stream ended: every page, open now or later, shows it ended, at 0 frames/s."""
        if self.ended:
            return
        self.ended = True
        if self._health is not None:
            health = json.loads(self._health)
            health.update(fps=0.0, ended=True)
            self._health = json.dumps(health)
            self._broadcast(self._health)
        for page in list(self.pages):
            _offer(page, END)

    # -- the pages' side ------------------------------------------------------------------

    def connect(self) -> Page:
        """A new page, its queue already holding :meth:`snapshot` (with room for it, and
        ``page_queue`` messages beyond)."""
        snapshot = self.snapshot()
        page = Page(asyncio.Queue(self.page_queue + len(snapshot)))
        for msg in snapshot:
            page.queue.put_nowait(msg)
        self.pages.add(page)
        return page

    def watch(self, page: Page, session: str) -> None:
        """``page`` shows ``session`` now: its poses go there (the last one at once)."""
        page.watch = session
        s = self.sessions.get(session)
        if s is not None and s.last is not None and not _offer(page, self._pose(session, s)):
            self.dropped += 1

    def disconnect(self, page: Page) -> None:
        self.pages.discard(page)

    def snapshot(self) -> list[str]:
        """What a page opened now must show: the points and bones, the health, and per
        session its last pose, its parts' symbols and its last ``history_s`` of events."""
        out = [self._hello]
        if self._health is not None:
            out.append(self._health)
        for name, s in self.sessions.items():
            if s.last is not None:
                out.append(self._pose(name, s))
            out.extend(json.dumps(obj) for obj in s.symbols.values())
            out.extend(json.dumps(obj) for obj in s.events)
        out.extend(self._truth.values())
        if self._teach is not None:
            out.append(self._teach)
        if self.ended:
            out.append(END)
        return out

    # -- inside ---------------------------------------------------------------------------

    def _session(self, name: str) -> _Session:
        s = self.sessions.get(name)
        if s is None:
            if len(self.sessions) >= self.max_sessions:  # forget the oldest one
                self.sessions.pop(next(iter(self.sessions)))
            s = self.sessions[name] = _Session()
        return s

    def _pose(self, name: str, s: _Session) -> str:
        """The pose message of session ``name``'s last frame (made once per frame)."""
        if s.pose is None:
            assert s.last is not None
            pos = s.last.positions
            if self.mapper is not None:
                pos = self.mapper(pos[None])[0]
            p = [[None if math.isnan(v) else round(v, 4) for v in row] for row in pos.tolist()]
            s.pose = json.dumps({"type": "pose", "session": name, "t": round(s.last.time, 4),
                                 "p": p})  # fmt: skip
        return s.pose

    def _broadcast(self, msg: str) -> None:
        for page in self.pages:
            if not _offer(page, msg):
                self.dropped += 1


def _offer(page: Page, msg: str) -> bool:
    try:
        page.queue.put_nowait(msg)
        return True
    except asyncio.QueueFull:
        page.dropped += 1
        return False


def _end(obj: dict[str, Any]) -> float:
    return float(obj.get("end", obj.get("start", 0.0)))


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1e3, 3)
