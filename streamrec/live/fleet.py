"""Who reads which session in a fleet of workers that come and go (``?group=NAME``).

Every worker of a group announces itself on the engine every ``heartbeat`` seconds
(:class:`Heartbeat`); one silent for ``timeout`` seconds, or one that said it is
leaving, is gone. Each session belongs to the live worker ranked first for it by
*rendezvous hashing* (highest random weight, :func:`ranked`): every worker computes the
same owner from the same members, and when a worker goes only its own sessions move,
each to the worker ranked second for it, its *standby*. A standby keeps the last
``window`` seconds of its sessions' frames, so on a takeover it replays them into a new
recognizer and the motions that were in progress are still found
(:class:`~streamrec.live.sources.nats.NatsSource`).

A worker that joins is not a member yet: for ``window`` seconds it keeps the frames of
the sessions it will own, then it says it is active, takes them over the same way, and
their old owner releases them.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass

from streamrec.errors import ConfigError, InputError

__all__ = ["GROUP_RULE", "Heartbeat", "Membership", "check_group", "group_problem", "ranked"]

GROUP_RULE = "1-64 characters among letters, digits, '_' and '-'"
_GROUP = re.compile(r"[A-Za-z0-9_\-]{1,64}")
JOINING, ACTIVE, LEAVING = "joining", "active", "leaving"

#: The roles of a worker for one session.
OWN, STANDBY, NONE = "own", "standby", "none"


def group_problem(name: str) -> str | None:
    """Why ``name`` cannot name a group (it is one subject token), or None."""
    return None if _GROUP.fullmatch(name) else f"group name {name!r} breaks the rule: {GROUP_RULE}"


def check_group(name: str) -> str:
    """``name`` if it can name a group, else :class:`~streamrec.errors.ConfigError`."""
    if problem := group_problem(name):
        raise ConfigError(problem)
    return name


def _weight(member: str, session: str) -> bytes:
    return hashlib.blake2b(f"{member}\0{session}".encode(), digest_size=8).digest()


def ranked(members: Iterable[str], session: str) -> list[str]:
    """``members`` from the one that reads ``session`` first (rendezvous hashing: the
    highest weight of the pair, the same in every process)."""
    return sorted(members, key=lambda m: (_weight(m, session), m), reverse=True)


@dataclass(frozen=True)
class Heartbeat:
    """What a worker says of itself: its id and its state (joining, active, leaving)."""

    member: str
    state: str

    def encode(self) -> bytes:
        return json.dumps({"member": self.member, "state": self.state}).encode()

    @classmethod
    def decode(cls, data: bytes) -> Heartbeat:
        """The heartbeat in ``data``; InputError naming what is wrong otherwise."""
        try:
            obj = json.loads(data)
        except ValueError as exc:  # (bad JSON, bad UTF-8)
            raise InputError(f"a heartbeat is not JSON: {exc}") from None
        if not isinstance(obj, dict):
            raise InputError("a heartbeat is a JSON object")
        member, state = obj.get("member"), obj.get("state")
        if not isinstance(member, str) or not member or len(member) > 200:
            raise InputError(f"heartbeat member {member!r} is not a name")
        if state not in (JOINING, ACTIVE, LEAVING):
            raise InputError(f"heartbeat state {state!r} is not joining, active or leaving")
        return cls(member, state)


class Membership:
    """The live members of a group as worker ``me`` hears them (clock: the caller's
    seconds, e.g. ``time.monotonic()``)."""

    def __init__(self, me: str, timeout: float) -> None:
        self.me = me
        self.timeout = float(timeout)
        self.active = False
        self._seen: dict[str, float] = {}  # the other active members: last heard

    def heard(self, beat: Heartbeat, now: float) -> bool:
        """Take ``beat`` (one's own are ignored); whether the members changed."""
        if beat.member == self.me:
            return False
        if beat.state == ACTIVE:
            new = beat.member not in self._seen
            self._seen[beat.member] = now
            return new
        return self._seen.pop(beat.member, None) is not None  # leaving, or joining again

    def expire(self, now: float) -> list[str]:
        """Forget the members silent for more than ``timeout``; those forgotten."""
        gone = [m for m, t in self._seen.items() if now - t > self.timeout]
        for m in gone:
            del self._seen[m]
        return gone

    def members(self) -> list[str]:
        """The active members, this worker among them once it is active."""
        return sorted([*self._seen, self.me] if self.active else self._seen)

    def role(self, session: str) -> str:
        """This worker's role for ``session``: it reads it (``own``), keeps its recent
        frames (``standby``: ranked second, or first while joining), or neither."""
        if self.active:
            order = ranked(self.members(), session)
            if order[0] == self.me:
                return OWN
            return STANDBY if len(order) > 1 and order[1] == self.me else NONE
        return STANDBY if ranked([*self._seen, self.me], session)[0] == self.me else NONE
