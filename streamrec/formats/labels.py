"""Label files: ``label,start,end`` rows, times in seconds on the recording's clock.

A recording's labels live beside it in a *sidecar*: the recording's stem plus
``.labels.csv`` (``take1.c3d``, ``take1.csv`` and ``take1.npz`` all use
``take1.labels.csv``). Labels are quoted as CSV needs (the ``csv`` module), so names may
contain commas or quotes.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import read_text, require_file
from streamrec.recording import Label

HEADER = ("label", "start", "end")
SIDECAR_SUFFIX = ".labels.csv"


def sidecar_path(recording_path: str | os.PathLike[str]) -> Path:
    """Where the labels of ``recording_path`` live: same folder, stem + ``.labels.csv``."""
    p = Path(recording_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


def _time(path: Path, cell: str, line_no: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise RecordingError(f"{path}: non-numeric {column} {cell!r} at line {line_no}") from None
    if not np.isfinite(value):
        raise RecordingError(f"{path}: {column} {cell!r} at line {line_no} is not finite")
    return value


def read_labels(path: str | os.PathLike[str]) -> list[Label]:
    """Read a label file (header exactly ``label,start,end``); labels sorted by start."""
    p = require_file(path)
    rows = list(csv.reader(io.StringIO(read_text(p), newline="")))
    if not rows or not any(rows):
        raise RecordingError(f"{p}: empty file")
    if tuple(rows[0]) != HEADER:
        raise RecordingError(f"{p}: bad header {rows[0]}: expected {','.join(HEADER)}")
    labels = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != len(HEADER):
            raise RecordingError(f"{p}: row {line_no} has {len(row)} cells, expected {len(HEADER)}")
        name, start, end = row
        try:
            labels.append(
                Label(name, _time(p, start, line_no, "start"), _time(p, end, line_no, "end"))
            )
        except RecordingError as exc:
            if str(exc).startswith(str(p)):
                raise
            raise RecordingError(f"{p}: line {line_no}: {exc}") from exc
    return sorted(labels, key=lambda label: label.start)


def write_labels(path: str | os.PathLike[str], labels: Iterable[Label]) -> None:
    """Write ``labels`` (sorted by start) with exact float times."""
    p = Path(path)
    ordered = sorted(labels, key=lambda label: label.start)
    try:
        with p.open("w", encoding="utf-8", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(HEADER)
            for label in ordered:
                writer.writerow([label.label, repr(float(label.start)), repr(float(label.end))])
    except OSError as exc:
        raise RecordingError(f"{p}: cannot write: {exc.strerror or exc}") from exc


def read_sidecar_labels(recording_path: str | os.PathLike[str]) -> list[Label]:
    """Labels of ``recording_path`` from its sidecar; RecordingError naming it if absent."""
    sidecar = sidecar_path(recording_path)
    if not sidecar.exists():
        raise RecordingError(f"{sidecar}: no label sidecar for {Path(recording_path)}")
    return read_labels(sidecar)
