"""Frames from Qualisys Track Manager over its own RT protocol (``qtm://HOST[:PORT]``;
needs Qualisys' SDK: ``pip install 'streamrec[qtm]'``).

Where ``osc://...?layout=qtm`` listens to QTM's OSC stream (UDP), this source talks to
QTM the way Qualisys' own clients do: TCP to QTM's little-endian RT port (22223), through
``qtm_rt`` (Qualisys' asyncio SDK). It reads the labels of the 3D parameters, asks for
``StreamFrames AllFrames 3D`` and turns each data packet into a
:class:`~streamrec.events.Frame`:

* markers are matched **by label** to the model's markers; labels the model lacks are
  counted (``unknown_marker``), model markers QTM lacks are NaN, and so is a marker QTM
  did not see in a frame (QTM sends NaN);
* coordinates are millimetres (QTM's unit), converted to metres; the time is the
  packet's timestamp (microseconds from the measurement's start) in seconds;
* QTM's events that end a take (a capture or playback started or stopped, ...;
  :data:`~streamrec.live.codecs.osc.QTM_TAKE_EVENTS`) flush the session's recognizer and the
  labels are read again (a new measurement may have others); a lost connection ends
  the stream with a :class:`~streamrec.errors.SourceError` naming it.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamrec.errors import SourceError
from streamrec.events import Frame
from streamrec.limits import BACK_GAP_S, MAX_GAP_S
from streamrec.live.codecs.osc import QTM_TAKE_EVENTS
from streamrec.live.sessions import DEFAULT_SESSION, session_problem
from streamrec.live.sources.base import QueueSource
from streamrec.live.sources.stats import SourceStats
from streamrec.marker_names import MarkerIndex

__all__ = ["QtmSource", "label_index"]

log = logging.getLogger(__name__)

#: QTM's little-endian RT port
QTM_RT_PORT = 22223


def label_index(
    labels: Sequence[str], markers: Sequence[str]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per QTM label, the model marker it is (``-1``: none), and the labels the model
    lacks."""
    want = MarkerIndex(markers)
    index = np.array([want.get(name, -1) for name in labels], dtype=np.int64)
    return index, tuple(n for n in labels if n not in want)


class NoSharedLabel(SourceError):
    """None of QTM's 3D labels is a model marker: connecting again will not help."""


def parameter_labels(xml: bytes) -> list[str]:
    """The 3D labels of QTM's ``GetParameters 3D`` answer, in QTM's order."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise SourceError(f"QTM's 3D parameters are not XML: {exc}") from exc
    return [(el.text or "").strip() for el in root.iterfind(".//The_3D/Label/Name")]


@dataclass
class QtmSourceStats(SourceStats):
    """:class:`SourceStats` plus the connection's history: ``reconnects``, connections
    made again after QTM closed one; ``connect_failures``, attempts that failed since."""

    reconnects: int = 0
    connect_failures: int = 0


class QtmSource(QueueSource):
    """Frames of the QTM at ``host:port`` (its RT protocol, little endian), an async
    iterator; ``session`` names them (default ``"default"``).

    Where QTM closes the connection (QTM quit, restarted, its RT output turned off), the
    session's take ends (its pending motions are decided) and the source connects again,
    every ``RECONNECT_S`` to ``MAX_RECONNECT_S`` seconds, until it is closed: a stage's
    recognizer outlives a restart of QTM. ``reconnect=False`` ends the stream instead."""

    RECONNECT_S = 0.5
    MAX_RECONNECT_S = 5.0

    def __init__(
        self,
        markers: Sequence[str],
        host: str,
        port: int = QTM_RT_PORT,
        *,
        session: str | None = None,
        connect_timeout: float = 10.0,
        queue_size: int = 4096,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
        reconnect: bool = True,
    ) -> None:
        super().__init__(queue_size, logger=log, max_gap=max_gap, back_gap=back_gap)
        self._stats: QtmSourceStats = QtmSourceStats()
        self.reconnect = bool(reconnect)
        self._reconnecting: asyncio.Task[None] | None = None
        if session is not None and (why := session_problem(session)):
            raise SourceError(why)
        self.markers = tuple(markers)
        self.host = host
        self.port = int(port)
        self.session = session or DEFAULT_SESSION
        self.connect_timeout = float(connect_timeout)
        self._conn: Any = None
        self._index = np.zeros(0, np.int64)
        self._relabel: asyncio.Task[None] | None = None

    @property
    def name(self) -> str:
        return f"QTM {self.host}:{self.port}"

    async def _open(self) -> None:
        await self._connect()

    async def _connect(self) -> None:
        """Connect, read the 3D labels, start the frames; a :class:`SourceError` that says
        why not (QTM refused at once, or nobody answered within ``connect_timeout``)."""
        try:
            import qtm_rt
        except ImportError as exc:
            raise SourceError("a qtm:// source needs qtm-rt: pip install 'streamrec[qtm]'") from exc
        started = time.monotonic()
        try:
            conn = await asyncio.wait_for(
                qtm_rt.connect(
                    self.host, self.port, on_event=self._event, on_disconnect=self._lost,
                    timeout=self.connect_timeout,
                ),
                self.connect_timeout,
            )  # fmt: skip
        except TimeoutError:
            conn = None
        if conn is None:
            took = time.monotonic() - started
            if took < 0.9 * self.connect_timeout:  # (qtm-rt returns None on a refusal)
                raise SourceError(
                    f"{self.name}: the connection was refused after {took:.1f} s (nothing "
                    "listens there: is QTM running with real-time output on, and this its RT "
                    "port, 22223?)"
                )
            raise SourceError(
                f"{self.name}: no QTM RT server answered within {self.connect_timeout:g} s "
                "(is QTM running with real-time output on, and this its RT port, 22223?)"
            )
        self._conn = conn
        try:
            await self._read_labels()
            await conn.stream_frames(frames="allframes", components=["3d"], on_packet=self._packet)
        except BaseException:
            self._conn = None
            conn.disconnect()
            raise
        log.info("%s: streaming 3D frames of %d labels", self.name, len(self._index))

    async def _read_labels(self) -> None:
        labels = parameter_labels(await self._conn.get_parameters(parameters=["3d"]))
        index, unknown = label_index(labels, self.markers)
        if not (index >= 0).any():
            raise NoSharedLabel(
                f"{self.name}: none of QTM's 3D labels ({', '.join(labels[:6]) or 'none'}"
                f"{'...' if len(labels) > 6 else ''}) is a model marker"
            )
        if unknown:
            self._unknown_markers(unknown, self.session)
        self._index = index

    async def _shutdown(self) -> None:
        conn, self._conn = self._conn, None
        for task in (self._relabel, self._reconnecting):
            if task is not None:
                task.cancel()
        if conn is not None:
            try:
                await asyncio.wait_for(conn.stream_frames_stop(), 2.0)
            except Exception as exc:  # closing anyway
                log.debug("%s: stream stop failed: %s", self.name, exc)
            conn.disconnect()

    def _packet(self, packet: Any) -> None:
        received = time.perf_counter()
        self._stats.received += 1
        got = packet.get_3d_markers()
        if got is None:
            self._malformed("a data packet without the 3D component", self.name)
            return
        _, points = got
        index = self._index
        if len(points) != len(index):
            self._malformed(
                f"{len(points)} 3D markers where the parameters named {len(index)}", self.name
            )
            return
        pos = np.full((len(self.markers), 3), np.nan)
        for i, p in zip(index.tolist(), points, strict=True):
            if i >= 0:
                pos[i] = (p.x, p.y, p.z)
        pos *= 0.001
        t = packet.timestamp * 1e-6
        if not math.isfinite(t):
            self._malformed("a non-finite timestamp", self.name)
            return
        self._offer(Frame(self.session, t, pos, int(packet.framenumber), received))

    def _event(self, event: Any) -> None:
        name = QTM_TAKE_EVENTS.get(int(getattr(event, "value", -1)))
        if name is None:
            log.debug("%s: QTM event %s", self.name, event)
            return
        self._end_take(self.session, f"QTM event {name}", time.perf_counter())
        if self._conn is not None and name.endswith("Started"):
            self._relabel = asyncio.ensure_future(self._labels_again())

    async def _labels_again(self) -> None:
        try:
            await self._read_labels()
        except Exception as exc:
            self._fail(exc, "reading QTM's 3D labels again after a new take")

    def _lost(self, exc: BaseException | None) -> None:
        if self._conn is None:
            return  # closing
        self._conn = None
        why = exc or ConnectionError("QTM closed the connection")
        if not self.reconnect or self.closed:
            self._fail(why, "the QTM RT connection was lost")
            return
        log.warning("%s: the QTM RT connection was lost (%s): connecting again", self.name, why)
        self._end_take(self.session, "the QTM RT connection was lost", time.perf_counter())
        self._reconnecting = asyncio.ensure_future(self._connect_again())

    async def _connect_again(self) -> None:
        """Connect until it works (waits growing to ``MAX_RECONNECT_S``) or the source
        closes; a model that shares no label with QTM's new parameters ends the stream."""
        wait = self.RECONNECT_S
        while not self.closed:
            await asyncio.sleep(wait)
            try:
                await self._connect()
            except NoSharedLabel as exc:
                self._fail(exc, "QTM's 3D labels after connecting again")
                return
            except (SourceError, OSError) as exc:
                self._stats.connect_failures += 1
                log.warning("%s: %s; trying again in %g s", self.name, exc, wait)
                wait = min(2 * wait, self.MAX_RECONNECT_S)
                continue
            self._stats.reconnects += 1
            log.warning("%s: connected again (%d reconnects)", self.name, self._stats.reconnects)
            return
