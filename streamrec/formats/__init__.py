"""Recording and label files: C3D, CSV, BVH, TRC and the native ``.npz`` format.

``read_recording`` / ``write_recording`` choose the format by suffix (case-insensitive).
Every problem with a file raises :class:`~streamrec.errors.RecordingError` whose message
starts with the file's path. Readers of public datasets are in :mod:`.datasets`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.bvh import read_bvh
from streamrec.formats.c3d import read_c3d
from streamrec.formats.csv import read_csv, write_csv
from streamrec.formats.labels import read_labels, read_sidecar_labels, sidecar_path, write_labels
from streamrec.formats.npz import read_npz, write_npz
from streamrec.formats.trc import read_trc
from streamrec.formats.units import settle_units
from streamrec.recording import Recording

READ_SUFFIXES = (".c3d", ".csv", ".npz", ".bvh", ".trc")
WRITE_SUFFIXES = (".csv", ".npz")


def read_recording(path: str | os.PathLike[str], *, units: str | None = None) -> Recording:
    """Read a recording by suffix: ``.c3d``, ``.csv``, ``.bvh``, ``.trc`` or ``.npz``.

    ``units`` are those of the file's numbers: for C3D and TRC the file's own; for CSV
    (``'m'`` assumed) and BVH (``'cm'``) the ones that make the body a person's size
    (:mod:`.units`; ``Recording.units_note`` says so). A body of impossible size, in any
    units, is an error that names ``--units``. Native ``.npz`` files are in metres and take
    no ``units``. A BVH file's joint rotations become joint positions (:mod:`.bvh`).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if suffix not in READ_SUFFIXES:
        raise RecordingError(
            f"{p}: unknown recording suffix {p.suffix!r}: expected one of "
            f"{', '.join(READ_SUFFIXES)}"
        )
    if suffix == ".c3d":
        rec = read_c3d(p, units=units)
    elif suffix == ".bvh":
        rec = read_bvh(p, units=units)
    elif suffix == ".trc":
        rec = read_trc(p, units=units)
    elif suffix == ".csv":
        rec = read_csv(p, units=units)
    else:
        if units is not None:
            raise RecordingError(f"{p}: units={units!r} given, but .npz recordings are in metres")
        rec = read_npz(p)
    if rec.positions.size and not np.isfinite(rec.positions).any():
        raise RecordingError(
            f"{p}: every marker position of its {rec.n_frames} frames is missing (NaN): "
            "nothing to recognize or train on"
        )
    # C3D, TRC and npz say their units; CSV and BVH do not, unless the user did
    return settle_units(rec, str(p), given=units is not None or suffix in (".c3d", ".trc", ".npz"))


def write_recording(path: str | os.PathLike[str], recording: Recording) -> None:
    """Write ``recording`` as ``.csv`` or ``.npz`` (by suffix), positions in metres."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        write_csv(p, recording)
    elif suffix == ".npz":
        write_npz(p, recording)
    else:
        raise RecordingError(
            f"{p}: cannot write suffix {p.suffix!r}: expected one of {', '.join(WRITE_SUFFIXES)}"
        )


__all__ = [
    "READ_SUFFIXES",
    "WRITE_SUFFIXES",
    "read_bvh",
    "read_c3d",
    "read_csv",
    "read_labels",
    "read_npz",
    "read_recording",
    "read_sidecar_labels",
    "read_trc",
    "sidecar_path",
    "write_csv",
    "write_labels",
    "write_npz",
    "write_recording",
]
