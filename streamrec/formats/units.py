"""A file's units, judged by the size of the body in it.

A take's numbers say nothing of their units unless the format does (C3D, TRC): a CSV in
millimetres read as metres holds a body 1,700 m tall, and everything after it fails
quietly (every frame rejected live, F1 0 offline). So where the file does not say, the
units are the ones of ``m``, ``cm`` and ``mm`` that make the body a body; and whatever
the units, a body of impossible size is an error that says what to pass.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from streamrec.errors import RecordingError
from streamrec.recording import UNIT_SCALE, Recording

#: A body's extent in one frame (its bounding box's largest side), in metres, that reads
#: as a person: a child's hands-down stance to an adult's arms spread overhead, or a
#: hand's and arm's markers alone.
PLAUSIBLE_M = (0.15, 4.0)
#: A person's usual extent, in metres: of units that all fit, the nearest wins.
TYPICAL_M = 1.2
#: Outside this, in metres, no capture of a person is meant: the units are wrong.
POSSIBLE_M = (0.01, 25.0)
#: Fewest markers seen in a frame for its extent to count.
MIN_MARKERS = 3


def body_extent(positions: np.ndarray) -> float | None:
    """The median over frames of the largest side of the markers' bounding box (the
    positions' units), over frames with at least ``MIN_MARKERS`` markers seen and some
    extent; None where there are none."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[0] == 0:
        return None
    seen = np.isfinite(pos).all(axis=2)
    frames = seen.sum(axis=1) >= MIN_MARKERS
    if not frames.any():
        return None
    sel = pos[frames]
    with np.errstate(invalid="ignore"):
        side = (np.nanmax(sel, axis=1) - np.nanmin(sel, axis=1)).max(axis=1)
    side = side[side > 0]
    return float(np.median(side)) if side.size else None


def settle_units(rec: Recording, where: str, *, given: bool) -> Recording:
    """``rec`` in the units its body's size says (``given``: the units were the user's or
    the file's, and are only checked). Detected units are recorded in ``rec.units`` and
    stated in ``rec.units_note``. An impossible size is a :class:`RecordingError` that
    names ``--units``."""
    extent = body_extent(rec.positions)
    if extent is None:
        return rec
    base = UNIT_SCALE[rec.units]
    sizes = {u: extent * UNIT_SCALE[u] / base for u in UNIT_SCALE}
    lo, hi = PLAUSIBLE_M
    fits = [u for u, size in sizes.items() if lo <= size <= hi]
    # (of the units that make a person, the one nearest a person's usual extent)
    best = min(fits, key=lambda u: abs(np.log(sizes[u] / TYPICAL_M))) if fits else None
    if not given and not lo <= extent <= hi and best is not None:
        note = (
            f"read as {best}: its body is {sizes[best]:.2f} m across in {best}, "
            f"{extent:g} m in {rec.units}; pass --units to say otherwise"
        )
        return replace(
            rec, positions=rec.positions * (UNIT_SCALE[best] / base), units=best,
            units_note=note,
        )  # fmt: skip
    if not POSSIBLE_M[0] <= extent <= POSSIBLE_M[1]:
        hint = f"; it reads as a body in {best}: pass --units {best}" if best else ""
        raise RecordingError(
            f"{where}: read as {rec.units}, its body is {extent:g} m across, which no "
            f"person is (the units are wrong?){hint}"
        )
    return rec
