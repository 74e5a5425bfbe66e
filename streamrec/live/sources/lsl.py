"""Frames from a Lab Streaming Layer stream (``lsl://NAME``; needs ``pip install pylsl``).

LSL (labstreaminglayer.org) is how many labs stream motion capture next to EEG and eye
tracking: Qualisys, Vicon, OptiTrack and Kinect bridges publish an outlet on the local
network, found by name. :class:`LslSource` resolves the stream named ``name`` (or of
``type``), opens an inlet and reads it in a thread (pylsl blocks): each sample as soon as
it arrives, with whatever else is buffered by then, goes to the event loop, where every
sample becomes a :class:`~streamrec.events.Frame`:

* **channels** are grouped into markers by their ``label`` in the stream's description:
  ``NAME_X, NAME_Y, NAME_Z`` (or ``NAME_x``, ``NAME X``, ``NAME.X``), in any order;
  labels the model does not have are counted (``unknown_marker``) and ignored, markers
  the stream lacks are NaN;
* **units** from the channels' ``unit`` (``mm``, ``cm``, ``m``; the URL's ``units``
  overrides; default metres);
* **time** is the sample's LSL timestamp (seconds of the sender's LSL clock, corrected
  to this machine's with ``time_correction``); the **session** is the stream's name, or
  the URL's ``session``.
"""

from __future__ import annotations

import asyncio
import logging
import re
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, SourceError
from streamrec.events import Frame
from streamrec.limits import BACK_GAP_S, MAX_GAP_S
from streamrec.live.sessions import session_problem
from streamrec.live.sources.base import QueueSource
from streamrec.marker_names import MarkerIndex
from streamrec.recording import unit_scale

__all__ = ["LslSource", "channel_markers"]

log = logging.getLogger(__name__)

_AXIS = re.compile(r"^(.*?)[_ .:-]?([xyzXYZ])$")


#: How long the reading thread blocks for a sample before it looks whether it should stop.
PULL_WAIT_S = 0.2


def channel_markers(
    labels: Sequence[str], markers: Sequence[str]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """``index (len(markers), 3)`` of each marker's X, Y, Z channel (-1: absent), and the
    stream's marker names the model does not have."""
    want = MarkerIndex(markers)
    index = np.full((len(markers), 3), -1, np.int64)
    unknown: dict[str, None] = {}
    for c, label in enumerate(labels):
        m = _AXIS.match(label.strip())
        if not m or not m.group(1):
            unknown[label] = None
            continue
        name, axis = m.group(1), "xyz".index(m.group(2).lower())
        i = want.get(name)
        if i is None:
            unknown[name] = None
        else:
            index[i, axis] = c
    return index, tuple(unknown)


class LslSource(QueueSource):
    """Frames of the LSL stream ``name`` (or the first of ``type``), an async iterator."""

    def __init__(
        self,
        markers: Sequence[str],
        name: str | None = None,
        *,
        stream_type: str | None = None,
        session: str | None = None,
        units: str | None = None,
        resolve_timeout: float = 10.0,
        queue_size: int = 4096,
        max_gap: float = MAX_GAP_S,
        back_gap: float = BACK_GAP_S,
    ) -> None:
        super().__init__(queue_size, logger=log, max_gap=max_gap, back_gap=back_gap)
        if not name and not stream_type:
            raise ConfigError("an LSL source needs a stream name (lsl://NAME) or ?type=")
        if session is not None and (why := session_problem(session)):
            raise ConfigError(why)
        if units is not None:
            unit_scale(units)
        self.markers = tuple(markers)
        self.stream_name = name
        self.stream_type = stream_type
        self.session = session
        self.units = units
        self.resolve_timeout = resolve_timeout
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._index = np.zeros((0, 3), np.int64)
        self._scale = 1.0
        self._session = session or name or "default"

    @property
    def name(self) -> str:
        what = self.stream_name or f"type {self.stream_type}"
        return f"LSL {what}"

    async def _open(self) -> None:
        try:
            import pylsl
        except ImportError as exc:
            raise SourceError("an lsl:// source needs pylsl: pip install 'streamrec[lsl]'") from exc
        prop, value = ("name", self.stream_name) if self.stream_name else ("type", self.stream_type)
        found = await asyncio.to_thread(pylsl.resolve_byprop, prop, value, 1, self.resolve_timeout)
        if not found:
            raise SourceError(
                f"{self.name}: no LSL stream with {prop} {value!r} answered within "
                f"{self.resolve_timeout:g} s"
            )
        info = found[0]
        try:
            inlet = pylsl.StreamInlet(info, max_buflen=30, recover=True)
            full = await asyncio.to_thread(inlet.info, self.resolve_timeout)
        except Exception as exc:  # pylsl's TimeoutError / RuntimeError: found, not reachable
            raise SourceError(f"{self.name}: cannot open the stream: {exc}") from exc
        labels, units = _channels(full, info.channel_count())
        self._index, unknown = channel_markers(labels, self.markers)
        if not (self._index >= 0).any():
            raise SourceError(
                f"{self.name}: none of its channels ({', '.join(labels[:6])}...) is a model "
                "marker's X/Y/Z"
            )
        if unknown:
            self._unknown_markers(unknown, self._session)
        if units and units not in ("m", "cm", "mm") and self.units is None:
            raise SourceError(
                f"{self.name}: channel unit {units!r} is not m, cm or mm: give ?units="
            )
        self._scale = unit_scale(self.units or units or "m")
        if not self.session:
            self._session = _session_name(info.name())
        loop = asyncio.get_running_loop()
        self._thread = threading.Thread(
            target=self._pull, args=(inlet, loop), name=f"lsl {info.name()}", daemon=True
        )
        self._thread.start()
        log.info("%s: reading %d channels at %g Hz", self.name, info.channel_count(),
                 info.nominal_srate())  # fmt: skip

    async def _shutdown(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            await asyncio.to_thread(thread.join, 2.0)

    def _pull(self, inlet: Any, loop: asyncio.AbstractEventLoop) -> None:
        """The reading thread: chunks to the event loop until stopped."""
        try:
            offset = inlet.time_correction(timeout=2.0)
        except Exception:  # no answer yet: stamps stay on the sender's clock
            offset = 0.0
        while not self._stop.is_set():
            try:
                # the next sample as soon as it comes, then what else is buffered already:
                # pull_chunk(timeout=T) waits the whole T (or for 1024 samples) before it
                # returns, 200 ms of latency at every chunk
                sample, stamp = inlet.pull_sample(timeout=PULL_WAIT_S)
                if sample is None:
                    continue
                chunk, stamps = inlet.pull_chunk(timeout=0.0)
                data = np.asarray([sample, *chunk], np.float64)  # (a string stream fails here)
                t = np.asarray([stamp, *stamps], np.float64) + offset
            except Exception as exc:  # the stream is lost, or not numbers
                loop.call_soon_threadsafe(self._fail, exc, "the LSL inlet failed")
                return
            loop.call_soon_threadsafe(self._deliver, data, t, time.perf_counter())

    def _deliver(self, data: np.ndarray, stamps: np.ndarray, received: float) -> None:
        idx = self._index
        have = idx >= 0
        for row, t in zip(data, stamps, strict=True):
            self._stats.received += 1
            pos = np.full((len(self.markers), 3), np.nan)
            pos[have] = row[idx[have]] * self._scale
            self._offer(Frame(self._session, float(t), pos, -1, received))


def _channels(info: Any, n: int) -> tuple[list[str], str]:
    labels: list[str] = []
    found: set[str] = set()
    ch = info.desc().child("channels").child("channel")
    while not ch.empty() and len(labels) < n:
        labels.append(ch.child_value("label") or f"ch{len(labels)}")
        unit = ch.child_value("unit").strip().lower()
        if unit:
            found.add(_UNITS.get(unit, unit))
        ch = ch.next_sibling("channel")
    labels += [f"ch{i}" for i in range(len(labels), n)]
    if len(found) > 1:
        raise SourceError(f"the stream's channels mix units {sorted(found)}: give ?units=")
    return labels, found.pop() if found else ""


_UNITS = {
    "millimeters": "mm", "millimetres": "mm", "millimeter": "mm", "millimetre": "mm",
    "centimeters": "cm", "centimetres": "cm", "meters": "m", "metres": "m", "meter": "m",
    "metre": "m",
}  # fmt: skip


def _session_name(stream: str) -> str:
    cleaned = re.sub(r"[^A-Za-z0-9_.-]", "_", stream)[:64]
    return cleaned or "default"
