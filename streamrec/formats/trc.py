"""TRC marker files (OpenSim; Motive, Cortex and Vicon export them): tab-separated text.

::

    PathFileType  4  (X/Y/Z)  walk.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  ...
    120       120         1200       39          mm     120           ...
    Frame#  Time  LASI      <tab> <tab>  RASI ...
                  X1  Y1  Z1             X2 ...
    <blank line, sometimes>
    1       0.000 123.4 ...

Times come from the ``Time`` column; an empty cell (or a short row) is a missing
coordinate, and a marker with any axis missing is missing as a whole. ``Units`` (``mm``,
``cm``, ``m``) converts to metres unless ``units`` says otherwise.
"""

from __future__ import annotations

import os

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import require_file
from streamrec.recording import Recording, unit_scale


def read_trc(path: str | os.PathLike[str], *, units: str | None = None) -> Recording:
    p = require_file(path)
    try:
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise RecordingError(f"{p}: not a TRC file (its first line is not PathFileType ...)")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    info = {k.strip(): v.strip() for k, v in zip(keys, vals, strict=False)}
    try:
        rate = float(info["DataRate"])
        n_markers = int(info["NumMarkers"])
    except (KeyError, ValueError):
        raise RecordingError(f"{p}: line 3 needs DataRate and NumMarkers") from None
    file_units = (info.get("Units") or "mm").lower()
    scale = unit_scale(units or file_units)
    cells = lines[3].split("\t")
    if len(cells) < 2 or cells[0].strip() != "Frame#" or cells[1].strip() != "Time":
        raise RecordingError(f"{p}: line 4 must start Frame#, Time")
    names = [c.strip() for c in cells[2:] if c.strip()]
    if len(names) != n_markers:
        raise RecordingError(f"{p}: NumMarkers says {n_markers}, line 4 names {len(names)}")
    times, rows = [], []
    width = 2 + 3 * n_markers
    for number, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        parts = line.split("\t")
        if len(parts) > width and any(c.strip() for c in parts[width:]):
            raise RecordingError(f"{p}:{number}: more than {width} columns")
        parts += [""] * (width - len(parts))
        try:
            times.append(float(parts[1]))
            rows.append([float(c) if c.strip() else np.nan for c in parts[2:width]])
        except ValueError as exc:
            raise RecordingError(f"{p}:{number}: not a number ({exc})") from None
    if not rows:
        raise RecordingError(f"{p}: no frames")
    pos = np.array(rows).reshape(len(rows), n_markers, 3) * scale
    pos[np.isnan(pos).any(axis=2)] = np.nan
    return Recording(pos, np.array(times), tuple(names), rate, units or file_units, p.stem)
