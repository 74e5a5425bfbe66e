"""C3D marker files, read with the ``c3d`` package (which handles the Intel/DEC/MIPS variants).

**Clock.** ``Recording.times`` is ``frame_index / POINT:RATE`` with frame index 0 for the
file's first frame, whatever frame number the file starts at (HDM05 takes start at frame
2925, for instance). Label sidecars of a C3D recording are on this clock: seconds since
the first frame in the file.

Points whose residual is negative (the C3D "invalid" flag, also set by ``c3d`` for
non-finite coordinates) are NaN. Coordinates are converted from ``POINT:UNITS`` to metres.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import require_file
from streamrec.recording import Recording, unit_scale

#: Second byte of every C3D file (the first is the parameter section's block number).
_C3D_MAGIC = 0x50


def _file_units(reader: Any) -> str | None:
    param = reader.get("POINT:UNITS")
    if param is None:
        return None
    return str(param.string_value).strip().lower() or None


def _labels(reader: Any, n_points: int) -> tuple[str, ...]:
    param = reader.get("POINT:LABELS")
    raw = [] if param is None else [str(s) for s in np.ravel(param.string_array)]
    labels = [s.strip() for s in raw[:n_points]]
    labels += [""] * (n_points - len(labels))
    return tuple(label or f"point{i:02d}" for i, label in enumerate(labels))


def _read(fh: Any) -> tuple[np.ndarray, float, tuple[str, ...], str | None, int]:
    """Points ``(T, P, 4)`` (x, y, z, residual), rate, labels, file units, declared frames."""
    import c3d  # imported here: the package is only needed for this format

    reader = c3d.Reader(fh)
    n_points = int(reader.point_used)
    rate = float(reader.point_rate)
    declared = int(reader.frame_count)
    frames = [points[:, :4] for _, points, _ in reader.read_frames(copy=True)]
    data = np.stack(frames).astype(np.float64) if frames else np.empty((0, n_points, 4))
    return data, rate, _labels(reader, n_points), _file_units(reader), declared


def read_c3d(path: str | os.PathLike[str], *, units: str | None = None) -> Recording:
    """Read the 3-D points of a C3D file.

    ``units`` overrides the file's ``POINT:UNITS`` (needed when that is missing or not one
    of m/cm/mm). ``Recording.units`` is the units used, ``fps`` is ``POINT:RATE``, marker
    labels are stripped of their padding (blank labels become ``pointNN``).
    """
    p = require_file(path)
    try:
        with p.open("rb") as fh, warnings.catch_warnings():
            magic = fh.read(2)
            if len(magic) < 2 or magic[1] != _C3D_MAGIC:
                raise RecordingError(
                    f"{p}: not a C3D file: bad header (byte 2 is "
                    f"{magic[1:2].hex() or 'missing'}, expected {_C3D_MAGIC:02x})"
                )
            fh.seek(0)
            # c3d warns about missing optional parameters and stops early at end of file.
            warnings.simplefilter("ignore")
            data, rate, labels, file_units, declared = _read(fh)
    except RecordingError:
        raise
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except Exception as exc:  # the parser fails in many ways on damaged bytes
        raise RecordingError(f"{p}: corrupt C3D file ({type(exc).__name__}: {exc})") from exc

    if not (np.isfinite(rate) and rate > 0):
        raise RecordingError(f"{p}: corrupt C3D file: point rate is {rate}")
    if data.shape[0] < declared:
        raise RecordingError(
            f"{p}: truncated C3D file: header declares {declared} frames, "
            f"only {data.shape[0]} are present"
        )
    if data.shape[0] == 0:
        raise RecordingError(f"{p}: C3D file has no frames")
    used = units if units is not None else file_units
    if used is None:
        raise RecordingError(f"{p}: POINT:UNITS is missing; pass units='mm' (or 'cm', 'm')")
    try:
        scale = unit_scale(used)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc} (pass units= to override the file's)") from exc

    positions = data[:, :, :3] * scale
    positions[data[:, :, 3] < 0] = np.nan
    times = np.arange(data.shape[0], dtype=np.float64) / rate
    try:
        return Recording(positions, times, labels, rate, used, p.stem)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from exc
