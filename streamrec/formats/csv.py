"""Recordings as CSV text: one row per frame, a ``time`` column then x,y,z per marker.

The header is ``time,NAME_x,NAME_y,NAME_z,...``: the first column is ``time`` (seconds) and
the others come in ``_x``, ``_y``, ``_z`` triples of one marker name, in that order (names
may themselves contain underscores). An empty cell, ``nan`` or ``NaN`` is a missing value;
a marker with any axis missing is missing (NaN) as a whole in that frame.

Reading tries one vectorised parse (``numpy.loadtxt``) and only when that fails re-reads
the file row by row, which either parses what numpy could not (e.g. blank cells padded
with spaces) or raises an error naming the line and column.

:func:`require_file` also serves the other readers of this package.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from streamrec.errors import RecordingError
from streamrec.recording import Recording, unit_scale

_AXES = ("x", "y", "z")
_MISSING = frozenset({"", "nan", "NaN", "NAN"})
_CHUNK_ROWS = 4096


def require_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a :class:`Path` if it is a non-empty regular file, else RecordingError."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise RecordingError(f"{p}: no such file") from None
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    if p.is_dir():
        raise RecordingError(f"{p}: is a directory, not a file")
    if size == 0:
        raise RecordingError(f"{p}: empty file")
    return p


def read_text(path: Path) -> str:
    """The file decoded as UTF-8 (a byte-order mark is dropped), errors as RecordingError."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from exc


def _parse_header(path: Path, line: str) -> tuple[str, ...]:
    cells = [c.strip() for c in next(csv.reader([line]))]
    if not cells or cells[0] != "time":
        found = cells[0] if cells else ""
        raise RecordingError(f"{path}: bad header: first column must be 'time', found {found!r}")
    if (len(cells) - 1) % 3:
        raise RecordingError(
            f"{path}: bad header: {len(cells) - 1} columns after 'time' do not form "
            "x,y,z triples (NAME_x,NAME_y,NAME_z per marker)"
        )
    names = []
    for first in range(1, len(cells), 3):
        triple = cells[first : first + 3]
        name = triple[0][:-2]
        expected = [f"{name}_{axis}" for axis in _AXES]
        if not triple[0].endswith("_x") or not name or triple != expected:
            raise RecordingError(
                f"{path}: bad header: columns {first + 1}-{first + 3} are {triple}, expected "
                "NAME_x,NAME_y,NAME_z of one marker name"
            )
        names.append(name)
    return tuple(names)


def _fast_parse(body: str, n_cols: int) -> np.ndarray | None:
    """Parse the data rows with numpy, or None if numpy refuses (the slow path will say why)."""
    # loadtxt rejects empty cells; spell them 'nan' first (twice for runs like ',,,').
    text = ("\n" + body).replace(",,", ",nan,").replace(",,", ",nan,")
    text = text.replace(",\n", ",nan\n").replace("\n,", "\nnan,")
    if text.endswith(","):
        text += "nan"
    try:
        data = np.loadtxt(
            io.StringIO(text), delimiter=",", comments=None, dtype=np.float64, ndmin=2
        )
    except ValueError:
        return None
    if data.shape[1] != n_cols:
        return None
    return data


def _cell_value(path: Path, cell: str, line_no: int, col: int, header: list[str]) -> float:
    text = cell.strip()
    if text in _MISSING:
        return np.nan
    try:
        return float(text)
    except ValueError:
        raise RecordingError(
            f"{path}: non-numeric cell {cell!r} at line {line_no}, column {col + 1} ({header[col]})"
        ) from None


def _slow_parse(path: Path, lines: list[str], header: list[str]) -> tuple[np.ndarray, list[int]]:
    """Row-by-row parse: the data and each row's line number, or a precise RecordingError."""
    rows: list[list[float]] = []
    line_nos: list[int] = []
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise RecordingError(
                f"{path}: row {line_no} has {len(cells)} cells, expected {len(header)}"
            )
        rows.append([_cell_value(path, c, line_no, i, header) for i, c in enumerate(cells)])
        line_nos.append(line_no)
    return np.array(rows, dtype=np.float64).reshape(len(rows), len(header)), line_nos


def _data_line_numbers(lines: list[str]) -> list[int]:
    return [n for n, line in enumerate(lines[1:], start=2) if line.strip()]


def read_csv(path: str | os.PathLike[str], *, units: str | None = None) -> Recording:
    """Read a CSV recording; ``units`` (default ``'m'``) are those of the file's numbers.

    Positions are converted to metres and ``Recording.units`` records ``units``. Times are
    taken as written (seconds) and must strictly increase. ``fps`` is
    ``1 / median(diff(times))``, so a file needs at least two frames.
    """
    p = require_file(path)
    try:
        scale = unit_scale("m" if units is None else units)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from exc
    text = read_text(p).replace("\r\n", "\n")
    if not text.strip():
        raise RecordingError(f"{p}: empty file")
    first_line, _, body = text.partition("\n")
    markers = _parse_header(p, first_line)
    header = [c.strip() for c in next(csv.reader([first_line]))]
    if not body.strip():
        raise RecordingError(f"{p}: no frames, only a header")
    data = _fast_parse(body, len(header))
    line_nos: list[int] | None = None
    if data is None:
        data, line_nos = _slow_parse(p, text.split("\n"), header)

    n_frames = data.shape[0]
    if n_frames < 2:
        raise RecordingError(
            f"{p}: {n_frames} frame(s); at least 2 are needed to infer the frame rate"
        )
    times = data[:, 0]
    bad_time = ~np.isfinite(times)
    steps_bad = np.diff(times) <= 0
    if bad_time.any() or steps_bad.any():
        line_nos = line_nos or _data_line_numbers(text.split("\n"))
        if bad_time.any():
            row = int(np.argmax(bad_time))
            raise RecordingError(f"{p}: missing or non-finite time at line {line_nos[row]}")
        row = int(np.argmax(steps_bad)) + 1
        raise RecordingError(
            f"{p}: times not increasing at line {line_nos[row]} "
            f"({float(times[row])!r} s after {float(times[row - 1])!r} s)"
        )
    if np.isinf(data[:, 1:]).any():
        line_nos = line_nos or _data_line_numbers(text.split("\n"))
        row, col = (int(v) for v in np.argwhere(np.isinf(data[:, 1:]))[0])
        raise RecordingError(
            f"{p}: infinite value at line {line_nos[row]}, column {col + 2} ({header[col + 1]})"
        )

    positions = data[:, 1:].reshape(n_frames, len(markers), 3) * scale
    positions[np.isnan(positions).any(axis=2)] = np.nan
    fps = 1.0 / float(np.median(np.diff(times)))
    try:
        return Recording(positions, times, markers, fps, units or "m", p.stem)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from exc


def write_csv(path: str | os.PathLike[str], recording: Recording) -> None:
    """Write ``recording`` as CSV in metres; NaN becomes an empty cell.

    Times are written with 15 significant digits, positions with 12, so a round trip
    reproduces float64 values within 1e-9 m for coordinates below 1000 m.
    """
    p = Path(path)
    header = ["time"] + [f"{m}_{axis}" for m in recording.markers for axis in _AXES]
    for name in recording.markers:
        if any(ch in name for ch in ',"\r\n'):
            raise RecordingError(f"{p}: marker name {name!r} cannot be written to a CSV header")
    row_format = ",".join(["%.15g"] + ["%.12g"] * (3 * recording.n_markers)) + "\n"
    flat = np.empty((recording.n_frames, 1 + 3 * recording.n_markers), dtype=np.float64)
    flat[:, 0] = recording.times
    flat[:, 1:] = recording.positions.reshape(recording.n_frames, -1)
    try:
        with p.open("w", encoding="utf-8", newline="") as fh:
            fh.write(",".join(header) + "\n")
            for start in range(0, recording.n_frames, _CHUNK_ROWS):
                chunk = flat[start : start + _CHUNK_ROWS].tolist()
                # '%g' spells NaN 'nan' and no number contains those letters: blank them.
                fh.write("".join(row_format % tuple(row) for row in chunk).replace("nan", ""))
    except OSError as exc:
        raise RecordingError(f"{p}: cannot write: {exc.strerror or exc}") from exc
