"""The native recording format: a NumPy ``.npz`` archive with a format tag and version.

Keys: ``format`` (``"streamrec-recording"``), ``version`` (1), ``positions`` ``(T, P, 3)``
float64 metres, ``times`` ``(T,)`` seconds, ``markers`` ``(P,)`` unicode, ``fps``,
``units`` (of the original source) and ``name``. Files are written uncompressed (fast to
load) and read with ``allow_pickle=False``, so nothing in them is executed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import require_file
from streamrec.recording import UNIT_SCALE, Recording

FORMAT_TAG = "streamrec-recording"
FORMAT_VERSION = 1
_KEYS = ("format", "version", "positions", "times", "markers", "fps", "units", "name")


def write_npz(path: str | os.PathLike[str], recording: Recording) -> None:
    """Write ``recording`` in the native format (the suffix of ``path`` is kept as given)."""
    p = Path(path)
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT_TAG),
        "version": np.array(FORMAT_VERSION, dtype=np.int64),
        "positions": np.asarray(recording.positions, dtype=np.float64),
        "times": np.asarray(recording.times, dtype=np.float64),
        "markers": np.array(recording.markers, dtype=np.str_).reshape(recording.n_markers),
        "fps": np.array(recording.fps, dtype=np.float64),
        "units": np.array(recording.units),
        "name": np.array(recording.name),
    }
    try:
        with p.open("wb") as fh:  # a file object stops numpy from appending '.npz'
            np.savez(fh, **arrays)
    except OSError as exc:
        raise RecordingError(f"{p}: cannot write: {exc.strerror or exc}") from exc


def _scalar(p: Path, key: str, value: np.ndarray, kind: str) -> Any:
    if value.shape != () or value.dtype.kind not in kind:
        raise RecordingError(
            f"{p}: wrong shape: {key!r} must be a scalar of kind {kind!r}, "
            f"got shape {value.shape} dtype {value.dtype}"
        )
    return value[()]


def _load_arrays(p: Path) -> dict[str, np.ndarray]:
    try:
        loaded = np.load(p, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise RecordingError(f"{p}: not an npz archive (a bare .npy array?)")
        with loaded as archive:
            missing = [k for k in _KEYS if k not in archive.files]
            if "format" in missing:
                raise RecordingError(
                    f"{p}: not a streamrec recording: no 'format' key (keys: {archive.files})"
                )
            arrays = {k: archive[k] for k in _KEYS if k in archive.files}
    except RecordingError:
        raise
    except Exception as exc:  # np.load fails in many ways on damaged input (zip, zlib, header)
        raise RecordingError(f"{p}: corrupt npz archive ({type(exc).__name__}: {exc})") from exc
    tag = arrays["format"]
    if tag.shape != () or tag.dtype.kind != "U" or str(tag[()]) != FORMAT_TAG:
        raise RecordingError(f"{p}: foreign npz: format tag is {tag!r}, expected {FORMAT_TAG!r}")
    if missing:
        raise RecordingError(f"{p}: corrupt recording: missing keys {missing}")
    return arrays


def read_npz(path: str | os.PathLike[str]) -> Recording:
    """Read a recording in the native format; foreign or damaged files raise RecordingError."""
    p = require_file(path)
    arrays = _load_arrays(p)
    version = int(_scalar(p, "version", arrays["version"], "iu"))
    if version > FORMAT_VERSION:
        raise RecordingError(
            f"{p}: format version {version} was written by a newer streamrec; "
            f"this one reads version {FORMAT_VERSION}"
        )
    if version < 1:
        raise RecordingError(f"{p}: invalid format version {version}")
    positions, times, markers = arrays["positions"], arrays["times"], arrays["markers"]
    if positions.dtype.kind != "f" or positions.ndim != 3 or positions.shape[2] != 3:
        raise RecordingError(
            f"{p}: wrong shape: positions must be float (frames, markers, 3), "
            f"got {positions.dtype} {positions.shape}"
        )
    if times.dtype.kind not in "fiu" or times.shape != positions.shape[:1]:
        raise RecordingError(
            f"{p}: wrong shape: times must be ({positions.shape[0]},), got {times.shape}"
        )
    if markers.dtype.kind != "U" or markers.shape != (positions.shape[1],):
        raise RecordingError(
            f"{p}: wrong shape: markers must be ({positions.shape[1]},) unicode, "
            f"got {markers.dtype} {markers.shape}"
        )
    fps = float(_scalar(p, "fps", arrays["fps"], "fiu"))
    units = str(_scalar(p, "units", arrays["units"], "U"))
    name = str(_scalar(p, "name", arrays["name"], "U"))
    if units not in UNIT_SCALE:
        raise RecordingError(f"{p}: unknown units {units!r}: expected one of {list(UNIT_SCALE)}")
    try:
        return Recording(positions, times, tuple(markers.tolist()), fps, units, name)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from exc
