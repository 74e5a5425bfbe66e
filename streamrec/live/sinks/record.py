"""``--sink record:PATH.npz|.csv``: the frames of a live take, as received, to a file.

The pipeline hands every frame it gave a recognizer to :meth:`RecordSink.write_frames`
(in the model's marker order, metres, the sender's times); events are not recorded. At
the end (the stream ends, SIGINT / SIGTERM) each session's frames are written: the
session ``default`` to ``PATH``, any other to ``PATH`` with ``.SESSION`` before the
suffix (``take.p1.npz``), each with an empty label sidecar (``take.labels.csv``) to fill
in and train on (``streamrec train take.npz ...``). A session whose clock went back (a
restarted take) gets one file per take: ``take.p1.npz``, ``take.p1.2.npz``, ... The
frames wait in memory until then (24 markers at 120 Hz: about 250 MB an hour); a process
that is killed (SIGKILL) loses them.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.errors import ConfigError, RecordingError
from streamrec.events import Frame
from streamrec.formats import sidecar_path, write_labels, write_recording
from streamrec.live.sessions import DEFAULT_SESSION
from streamrec.live.sinks.base import Sink
from streamrec.recording import Recording

__all__ = ["RecordSink"]

_CHUNK = 4096


class RecordSink(Sink):
    """Records the frames of each session; writes them when closed."""

    def __init__(self, path: str | Path, markers: Sequence[str], fps: float) -> None:
        super().__init__()
        self.path = Path(path)
        if self.path.suffix.lower() not in (".npz", ".csv"):
            raise ConfigError(f"record sink {self.path}: the file must end in .npz or .csv")
        if not self.path.parent.is_dir():
            raise ConfigError(f"record sink {self.path}: no folder {self.path.parent}")
        self.markers = tuple(markers)
        self.fps = float(fps)
        self._times: dict[str, list[float]] = {}
        self._chunks: dict[str, list[np.ndarray]] = {}
        self._open_chunk: dict[str, list[np.ndarray]] = {}
        self.written: dict[str, Path] = {}  # each session's first file
        self.files: list[Path] = []  # every file written
        self.frames = 0

    def __repr__(self) -> str:
        return f"RecordSink({str(self.path)!r})"

    def path_of(self, session: str, take: int = 0) -> Path:
        """Where ``session``'s ``take`` (0: the first; one more each time its clock went
        back) is written."""
        stem = self.path.stem if session == DEFAULT_SESSION else f"{self.path.stem}.{session}"
        if take:
            stem += f".{take + 1}"
        return self.path.with_name(stem + self.path.suffix)

    def write_frames(self, session: str, frames: Sequence[Frame]) -> None:
        """Keep ``frames`` of ``session`` (called by the pipeline, in order)."""
        times = self._times.setdefault(session, [])
        rows = self._open_chunk.setdefault(session, [])
        for f in frames:
            times.append(f.time)
            rows.append(f.positions)
            if len(rows) >= _CHUNK:
                self._chunks.setdefault(session, []).append(np.stack(rows))
                rows.clear()
        self.frames += len(frames)

    async def send(self, event: Any, session: str = DEFAULT_SESSION) -> None:
        """Events are not recorded (counted as skipped)."""
        self._stats.skipped += 1

    async def _open(self) -> None:
        try:  # fail before the first frame, not at the end of a take
            self.path.touch(exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot write: {exc.strerror or exc}") from exc

    async def _close(self) -> None:
        failed: list[str] = []
        for session, times in self._times.items():
            chunks = list(self._chunks.get(session, []))
            if self._open_chunk[session]:
                chunks.append(np.stack(self._open_chunk[session]))
            pos = np.concatenate(chunks) if chunks else np.zeros((0, len(self.markers), 3))
            t = np.array(times)
            # a clock that went back (a restarted take, an idle session back): one file each
            cuts = [0, *(np.flatnonzero(np.diff(t) <= 0) + 1).tolist(), len(t)]
            for k, (a, b) in enumerate(pairwise(cuts)):
                out = self.path_of(session, k)
                try:
                    rec = Recording(pos[a:b], t[a:b], self.markers, self.fps, "m", session)
                    write_recording(out, rec)
                    labels = sidecar_path(out)
                    if not labels.exists():
                        write_labels(labels, [])
                except RecordingError as exc:
                    failed.append(str(exc))
                    continue
                self.written.setdefault(session, out)
                self.files.append(out)
        if self.path.exists() and self.path.stat().st_size == 0 and self.path not in self.files:
            self.path.unlink()  # nothing for the default session: leave no empty file
        if failed:
            raise RecordingError("record sink: " + "; ".join(failed))
