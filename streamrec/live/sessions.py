"""The one rule for session (performer) names, shared by every source and sink.

A session name is 1 to 64 characters among ASCII letters, digits, ``_``, ``-`` and ``.``:
the intersection of what an MQTT topic level, an OSC address part, a JSON string and a
file name can all carry unchanged. A source counts a frame whose session breaks the rule
as malformed; a sink refuses it; a URL or option with one is a ConfigError.
"""

from __future__ import annotations

import re
import zlib

from streamrec.errors import ConfigError

__all__ = ["DEFAULT_SESSION", "SESSION_RULE", "check_session", "session_problem"]

#: The session of frames that name none.
DEFAULT_SESSION = "default"
SESSION_RULE = "1-64 characters among letters, digits, '_', '-' and '.'"
_VALID = re.compile(r"[A-Za-z0-9_.\-]{1,64}")


def session_problem(name: object) -> str | None:
    """Why ``name`` is not a valid session name, or None."""
    if isinstance(name, str) and _VALID.fullmatch(name):
        return None
    return f"session name {name!r} breaks the rule: {SESSION_RULE}"


def check_session(name: str, what: str = "session") -> str:
    """``name`` if it is a valid session name, else :class:`~streamrec.errors.ConfigError`."""
    problem = session_problem(name)
    if problem is not None:
        raise ConfigError(problem if what == "session" else f"{what}: {problem}")
    return name


def shard_of(session: str, n: int) -> int:
    """Which of ``n`` workers reads ``session``: a stable hash (CRC-32 of its UTF-8 name),
    the same in every process and every run."""
    return zlib.crc32(session.encode("utf-8")) % n
