"""Helpers for tests and examples, and the contract checks a stage or sink of your own can
run (as river's ``check_estimator`` does for an estimator):

- :func:`check_stage` of a :class:`StageCase` (how to drive a stage over a stream of its
  input): streaming equals one call, reset equals new, copies continue identically, bad
  input names the fault and changes nothing, a second flush returns nothing. Every
  stage of streamrec passes it (``tests/test_contract.py``).
- :func:`check_sink` (:func:`acheck_sink` in a running event loop) of a function that
  makes a sink: every kind of event of two sessions goes out (counted as the events
  filter says), closing is idempotent, a send after it and a non-event are clear errors,
  and, given a way to count what arrived, nothing is lost or doubled.
- :func:`check_source` (:func:`acheck_source`) of a function that makes a source and
  one that sends it frames (and, optionally, a broken packet) over its transport: the
  frames of two sessions arrive once each, in order, as sent; a repeated and a late
  frame are dropped and counted, a broken packet is counted and the stream goes on,
  every packet is accounted for, a second start is refused, and after ``close()`` the
  iteration ends with what was queued.
- :func:`random_motion`: seeded synthetic motion that needs no files; :class:`ListSink`:
  a sink that keeps what it is sent.
"""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import inspect
import pickle
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamrec.errors import StreamrecError
from streamrec.events import Cancel, Candidate, Detection, Symbol
from streamrec.recording import Recording

__all__ = [
    "ListSink",
    "StageCase",
    "acheck_sink",
    "acheck_source",
    "check_sink",
    "check_source",
    "check_stage",
    "random_motion",
]


def random_motion(
    seed: int,
    n_frames: int = 1200,
    n_parts: int = 3,
    fps: float = 120.0,
    *,
    noise: float = 0.001,
    gaps: bool = True,
    jitter_times: bool = False,
) -> Recording:
    """Strokes between random targets with rests, marker noise, tremor and gaps.

    Not a body: a quick, varied signal for exercising the segmenter's corner cases
    (rests, reversals, vibration, short and long gaps, irregular frame times).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    times = np.arange(n_frames) * dt
    if jitter_times:
        steps = np.full(n_frames, dt)
        steps[rng.random(n_frames) < 0.05] *= 2.0  # skipped frames, as Kinect trackers do
        times = np.concatenate([[0.0], np.cumsum(steps[1:])])
    pos = np.zeros((n_frames, n_parts, 3))
    for p in range(n_parts):
        t = 0
        here = rng.uniform(-0.5, 0.5, 3)
        while t < n_frames:
            dur = int(rng.integers(int(0.2 * fps), int(1.2 * fps)))
            end = min(n_frames, t + dur)
            if rng.random() < 0.3:
                pos[t:end, p] = here  # rest
            else:
                target = here + rng.uniform(-0.4, 0.4, 3)
                u = np.linspace(0.0, 1.0, end - t)
                ease = 10 * u**3 - 15 * u**4 + 6 * u**5  # minimum-jerk profile
                pos[t:end, p] = here + ease[:, None] * (target - here)
                here = target
            t = end
        tremor = 0.002 * np.sin(2 * np.pi * 9.0 * times + rng.uniform(0, 6.3))
        pos[:, p, 0] += tremor
    pos += rng.normal(0.0, noise, pos.shape)
    if gaps:
        for p in range(n_parts):
            for _ in range(3):
                a = int(rng.integers(0, n_frames))
                length = int(rng.choice([2, 5, 15, int(0.6 * fps)]))
                pos[a : a + length, p] = np.nan
    markers = tuple(f"m{p}" for p in range(n_parts))
    return Recording(pos, times, markers, fps, name=f"random_motion_{seed}")


class ListSink:
    """A sink (``send(event, session)``, ``aclose()``) that keeps every ``(session,
    event)``: for tests and for embedding, where the events are wanted as a list."""

    def __init__(self) -> None:
        self.items: list[tuple[str, Any]] = []
        self.closed = False

    async def send(self, event: Any, session: str = "default") -> None:
        if self.closed:
            raise StreamrecError("ListSink: closed; send() after aclose()")
        _kind(event)  # (an InputError for what is no event)
        self.items.append((session, event))

    async def aclose(self) -> None:
        self.closed = True

    def events(self, session: str | None = None) -> list[Any]:
        return [e for s, e in self.items if session is None or s == session]


# -- the stage contract -------------------------------------------------------------------


@dataclass
class StageCase:
    """How to drive one stage over a stream of its input: ``make`` a new one, ``items`` of
    the stream, ``update(stage, *item)`` -> outputs, ``flush(stage)`` -> outputs, ``bad``
    items with the words their error must hold, ``block(stage)``: every item in one call
    (where the stage takes blocks), ``key``: what of an output must agree."""

    name: str
    make: Callable[[], Any]
    items: Sequence[tuple[Any, ...]]
    update: Callable[..., Sequence[Any]]
    flush: Callable[[Any], Sequence[Any]]
    bad: Sequence[tuple[tuple[Any, ...], str]] = ()
    block: Callable[[Any], Sequence[Any]] | None = None
    key: Callable[[Any], Any] = lambda x: x

    def run(self, stage: Any, items: Sequence[tuple[Any, ...]]) -> list[Any]:
        out: list[Any] = []
        for item in items:
            out.extend(self.update(stage, *item))
        return out

    def outputs(self, out: Sequence[Any]) -> Any:
        """A comparable form of outputs (:func:`canon` of their keys)."""
        return canon([self.key(x) for x in out])

    def whole(self) -> Any:
        """The outputs of a new stage on every item, one by one, then its flush."""
        s = self.make()
        return self.outputs(self.run(s, self.items) + list(self.flush(s)))


def canon(x: Any) -> Any:
    """A comparable form of a stage's output (arrays by their bytes, floats exactly)."""
    if isinstance(x, np.ndarray):
        return ("array", x.shape, x.dtype.str, x.tobytes())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return (type(x).__name__, *(canon(getattr(x, f.name)) for f in dataclasses.fields(x)))
    if isinstance(x, list | tuple):
        return tuple(canon(v) for v in x)
    if isinstance(x, float):
        return float(x).hex()
    return x


def _fail(case: StageCase, check: str, why: str) -> AssertionError:
    return AssertionError(f"{case.name}: {check}: {why}")


def check_streaming_equals_one_call(case: StageCase) -> None:
    """Item by item gives what one ``block`` call gives (a stage that takes blocks)."""
    if case.block is None:
        return
    s = case.make()
    if case.outputs(list(case.block(s)) + list(case.flush(s))) != case.whole():
        raise _fail(case, "streaming equals one call", "one call gave other outputs")


def check_reset_equals_new(case: StageCase) -> None:
    s = case.make()
    case.run(s, case.items[: len(case.items) // 3])
    s.reset()
    if case.outputs(case.run(s, case.items) + list(case.flush(s))) != case.whole():
        raise _fail(case, "reset equals new", "a reset stage gave other outputs than a new one")


def check_copies_continue(case: StageCase) -> None:
    """A deep copy and a pickled copy made halfway go on as the original, which goes on
    as if never copied."""
    want = case.whole()
    for how, clone in (("deepcopy", copy.deepcopy), ("pickle", _pickled)):
        h = len(case.items) // 2
        s = case.make()
        head = case.run(s, case.items[:h])
        twin = clone(s)
        tail = case.run(s, case.items[h:]) + list(case.flush(s))
        twin_tail = case.run(twin, case.items[h:]) + list(case.flush(twin))
        if case.outputs(head + tail) != want:
            raise _fail(case, f"copies continue ({how})", "the original changed by the copy")
        if case.outputs(twin_tail) != case.outputs(tail):
            raise _fail(case, f"copies continue ({how})", "the copy went on otherwise")


def _pickled(x: Any) -> Any:
    return pickle.loads(pickle.dumps(x))


def check_bad_input(case: StageCase) -> None:
    """Each bad item raises a :class:`~streamrec.errors.StreamrecError` whose message
    holds its words, and leaves the stage as it was."""
    import re

    h = len(case.items) // 2
    s = case.make()
    got = case.run(s, case.items[:h])
    for item, words in case.bad:
        try:
            case.update(s, *item)
        except StreamrecError as exc:
            if not re.search(words, str(exc)):
                raise _fail(case, "bad input", f"{exc!r} does not say {words!r}") from exc
        else:
            raise _fail(case, "bad input", f"no error for an item that should say {words!r}")
    got += case.run(s, case.items[h:]) + list(case.flush(s))
    if case.outputs(got) != case.whole():
        raise _fail(case, "bad input", "a refused item changed the outputs after it")


def check_second_flush(case: StageCase) -> None:
    s = case.make()
    case.run(s, case.items)
    case.flush(s)
    if list(case.flush(s)):
        raise _fail(case, "a second flush", "it returned outputs")


def check_stage(case: StageCase) -> None:
    """Every check of the stage contract (module docstring); an ``AssertionError`` names
    the stage and the check that failed (an error a check did not expect too)."""
    if not case.whole():
        raise _fail(case, "outputs", "the stream gives no outputs, so nothing is compared")
    for name, check in (
        ("streaming equals one call", check_streaming_equals_one_call),
        ("reset equals new", check_reset_equals_new),
        ("copies continue", check_copies_continue),
        ("bad input", check_bad_input),
        ("a second flush", check_second_flush),
    ):
        try:
            check(case)
        except AssertionError:
            raise
        except Exception as exc:
            raise _fail(case, name, f"raised {exc!r}") from exc


# -- the sink contract --------------------------------------------------------------------


def sample_events() -> list[Any]:
    """One event of each kind a recognizer emits."""
    return [
        Symbol("l_wrist", 3, 10, 40, 0.1, 0.4, 0.02, False, 45),
        Candidate("squat", 0.5, 0.3, 0.5, 1.0),
        Cancel("squat", 0.5, 1.2),
        Candidate("jump", 1.5, 0.2, 0.5, 2.0),
        Detection("jump", "body", 1.5, 2.6, 0.08, 2.9),
    ]


def _kind(event: Any) -> str:
    from streamrec.live.sinks.base import kind_of

    return kind_of(event)


async def acheck_sink(
    make: Callable[[], Any],
    *,
    received: Callable[[], int | Awaitable[int]] | None = None,
    settle_s: float = 2.0,
) -> None:
    """:func:`check_sink` in a running event loop."""
    events = sample_events()
    sessions = ("p1", "p2")
    sink = make()
    wants = getattr(sink, "wants", None)
    sent = [e for e in events if wants is None or wants(_kind(e))]
    before = await _count(received) if received is not None else 0
    enter = getattr(sink, "__aenter__", None)
    if enter is not None:
        await enter()
    for session in sessions:
        for e in events:
            await sink.send(e, session)
    await sink.aclose()
    name = type(sink).__name__
    stats = getattr(sink, "stats", None)
    if stats is not None:
        n = len(sent) * len(sessions)
        if stats.sent != n or stats.skipped != (len(events) - len(sent)) * len(sessions):
            raise AssertionError(
                f"{name}: {n} events sent and the rest skipped, but stats say {stats}"
            )
        if stats.undelivered:
            raise AssertionError(f"{name}: {stats.undelivered} events undelivered ({stats})")
    await sink.aclose()  # (a second close changes nothing)
    if getattr(sink, "closed", True) is not True:
        raise AssertionError(f"{name}: not closed after aclose()")
    try:
        await sink.send(events[-1], "p1")
    except StreamrecError:
        pass
    else:
        raise AssertionError(f"{name}: send() after aclose() raised no StreamrecError")
    if received is not None:
        want = before + len(sent) * len(sessions)
        got = await _count(received)
        deadline = asyncio.get_running_loop().time() + settle_s
        while got < want and asyncio.get_running_loop().time() < deadline:
            await asyncio.sleep(0.02)
            got = await _count(received)
        if got != want:
            raise AssertionError(f"{name}: the receiver got {got - before} of {want - before}")
    other = make()  # a non-event is refused, naming it, and the sink goes on
    try:
        try:
            await other.send(object(), "p1")
        except StreamrecError as exc:
            if "object" not in str(exc):
                raise AssertionError(f"{name}: a non-event's error {exc!r} names no type") from exc
        else:
            raise AssertionError(f"{name}: a non-event was accepted")
        await other.send(events[-1], "p1")
    finally:
        await other.aclose()


async def _count(received: Callable[[], int | Awaitable[int]]) -> int:
    n = received()
    return int(await n) if inspect.isawaitable(n) else int(n)


def check_sink(
    make: Callable[[], Any],
    *,
    received: Callable[[], int | Awaitable[int]] | None = None,
    settle_s: float = 2.0,
) -> None:
    """The sink contract for sinks ``make()`` returns (a :class:`~streamrec.live.sinks.Sink`
    or anything with ``send(event, session)`` and ``aclose()``): every kind of event of two
    sessions is taken (counted as sent, or skipped where the sink's ``events`` leave it
    out, none undelivered), ``aclose`` is idempotent, a send after it is a
    :class:`~streamrec.errors.StreamrecError`, and so is a non-event (naming its type,
    the sink going on). ``received()`` (optional): how many events the receiver has got
    so far: then every event sent must arrive, once, within ``settle_s``. Raises
    ``AssertionError`` naming what failed."""
    asyncio.run(acheck_sink(make, received=received, settle_s=settle_s))


# -- the source contract ------------------------------------------------------------------

#: ``feed(source, frames)``: deliver ``frames`` to a started source over its transport
#: (datagrams to its port, messages through a broker), in order.
Feed = Callable[[Any, Sequence[Any]], Awaitable[None]]


def sample_frames(n_markers: int, n: int = 6) -> list[Any]:
    """``n`` frames of each of two sessions, interleaved, times increasing, a missing
    marker here and there (float32-exact values: what most wires carry)."""
    from streamrec.events import Frame

    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        for session in ("p1", "p2"):
            pos = rng.uniform(-1.0, 1.0, (n_markers, 3)).astype(np.float32).astype(np.float64)
            if k % 3 == 1:
                pos[k % n_markers] = np.nan
            out.append(Frame(session, 0.01 * (k + 1), pos, k))
    return out


async def _next(source: Any, timeout: float) -> Any:
    return await asyncio.wait_for(anext(source), timeout)


async def acheck_source(
    make: Callable[[], Any],
    feed: Feed,
    n_markers: int,
    *,
    garbage: Callable[[Any], Awaitable[None]] | None = None,
    atol: float = 0.0,
    timeout: float = 5.0,
) -> None:
    """:func:`check_source` in a running event loop."""
    from streamrec.live.sources.stats import accounted

    frames = sample_frames(n_markers)
    source = make()
    name = type(source).__name__
    async with source:
        try:
            await source.start()
        except StreamrecError:
            pass
        else:
            raise AssertionError(f"{name}: a second start() raised no StreamrecError")
        wait = getattr(source, "wait_connected", None)
        if wait is not None:
            await asyncio.wait_for(wait(), timeout)
        await feed(source, frames)
        got = [await _next(source, timeout) for _ in frames]
        key = sorted(range(len(frames)), key=lambda i: (frames[i].session, frames[i].time))
        mine = sorted(range(len(got)), key=lambda i: (got[i].session, got[i].time))
        for i, j in zip(key, mine, strict=True):
            want, have = frames[i], got[j]
            if have.session != want.session or abs(have.time - want.time) > 1e-6:
                raise AssertionError(
                    f"{name}: got {have.session!r} at {have.time} where {want.session!r} "
                    f"at {want.time} was sent"
                )
            if have.positions.shape != want.positions.shape or not np.allclose(
                have.positions, want.positions, rtol=0.0, atol=atol, equal_nan=True
            ):
                raise AssertionError(f"{name}: the positions of {want.session!r} at "
                                     f"{want.time} differ from those sent")  # fmt: skip
        for session in ("p1", "p2"):
            times = [f.time for f in got if f.session == session]
            if times != sorted(times):
                raise AssertionError(f"{name}: session {session!r}'s frames out of order")
        last = frames[-1]
        again = dataclasses.replace(last)  # the same time again, then an earlier one
        late = dataclasses.replace(last, time=last.time - 0.005)
        after = dataclasses.replace(last, time=last.time + 0.01, frame=last.frame + 1)
        await feed(source, [again, late])
        if garbage is not None:
            await garbage(source)
        await feed(source, [after])
        nxt = await _next(source, timeout)
        if nxt.session != after.session or abs(nxt.time - after.time) > 1e-6:
            raise AssertionError(f"{name}: after a repeated and a late frame, got "
                                 f"{nxt.session!r} at {nxt.time}, not the next one")  # fmt: skip
        st = source.stats
        if st.duplicate < 1 or st.out_of_order < 1:
            raise AssertionError(f"{name}: the repeated / late frame is not counted ({st})")
        if garbage is not None and st.malformed < 1:
            raise AssertionError(f"{name}: the broken packet is not counted as malformed ({st})")
        deadline = asyncio.get_running_loop().time() + timeout
        while accounted(st) != st.received and asyncio.get_running_loop().time() < deadline:
            await asyncio.sleep(0.02)
        if accounted(st) != st.received:
            raise AssertionError(f"{name}: {st.received} packets received, "
                                 f"{accounted(st)} accounted for ({st})")  # fmt: skip
        await feed(source, [dataclasses.replace(after, time=after.time + 0.01)])
        queued_by = asyncio.get_running_loop().time() + timeout
        while source.pending < 1 and asyncio.get_running_loop().time() < queued_by:
            await asyncio.sleep(0.01)
        await source.close()
        await source.close()  # (a second close changes nothing)
        rest = [f async for f in source]
        if len(rest) != 1:
            raise AssertionError(f"{name}: after close() the iteration gave {len(rest)} "
                                 "frames, not the one queued")  # fmt: skip


def check_source(
    make: Callable[[], Any],
    feed: Feed,
    n_markers: int,
    *,
    garbage: Callable[[Any], Awaitable[None]] | None = None,
    atol: float = 0.0,
    timeout: float = 5.0,
) -> None:
    """The source contract for the (unstarted) sources ``make()`` returns, whose frames
    have ``n_markers`` markers, fed by ``feed(source, frames)`` over their transport and,
    optionally, sent a broken packet by ``garbage(source)``: see the module docstring.
    ``atol``: how far a coordinate may move on the wire (0: exact; times may move 1 µs).
    Raises ``AssertionError`` naming what failed."""
    asyncio.run(acheck_source(make, feed, n_markers, garbage=garbage, atol=atol,
                              timeout=timeout))  # fmt: skip
