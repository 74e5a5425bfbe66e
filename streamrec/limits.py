"""The limits that keep hostile or broken input from costing unbounded time or memory.

Each has a default here, an option where it applies (``Recognizer(max_gap=...)``, source
URLs' ``max_gap`` / ``max_payload`` / ``max_sessions``, ``streamrec run --max-sessions``),
and is counted and logged when hit.
"""

from __future__ import annotations

from functools import cache
from typing import Any

__all__ = [
    "BACK_GAP_S",
    "FAR_WHY",
    "MAX_BUNDLE_DEPTH",
    "MAX_BUNDLE_ELEMENTS",
    "MAX_COORDINATE_M",
    "MAX_GAP_S",
    "MAX_PAYLOAD_BYTES",
    "MAX_SESSIONS",
    "back_gap_for",
    "far_markers",
]

#: Seconds of stream time between two frames of one session beyond which the second
#: starts a new stream (the pending decisions of the old one are flushed first). Also a
#: clock that goes *back* by more than this: a restarted take (a new QTM measurement, a
#: replay started again). Work per frame is then bounded whatever its time says.
MAX_GAP_S = 5.0
#: Live sessions (performers) at once; the least recently active is flushed and evicted.
MAX_SESSIONS = 256
#: Bytes of one MQTT payload, checked before parsing (a 120-marker JSON frame is ~6 kB).
MAX_PAYLOAD_BYTES = 1 << 20
#: Metres from the origin beyond which a coordinate is not a body in a capture volume
#: (a corrupt packet, a unit mix-up): the live pipeline and the recognizer reject such a
#: frame (an infinite coordinate is one), saying :data:`FAR_WHY`.
MAX_COORDINATE_M = 1000.0
FAR_WHY = f"coordinates beyond {MAX_COORDINATE_M:g} m from the origin, or infinite"
#: Nesting of OSC bundles in one datagram, and messages in one bundle.
MAX_BUNDLE_DEPTH = 4
MAX_BUNDLE_ELEMENTS = 4096
#: Blocks of at most this many frames are checked and stepped on Python floats (a live
#: pipeline's few frames at a time), where numpy's per-call cost exceeds the work.
SMALL_BLOCK = 16


#: A clock going back by more than this many seconds is a restarted take (a replay started
#: again, a new measurement), not frames out of order; see :func:`back_gap_for`.
BACK_GAP_S = 0.5


def back_gap_for(fps: float) -> float:
    """How far back a session's clock may go and still be frames out of order: ten frame
    intervals at ``fps``, at least a quarter second (UDP never reorders that far)."""
    return max(0.25, 10.0 / fps) if fps > 0 else BACK_GAP_S


def far_markers(block: Any) -> Any:
    """Of a block of frames ``(n, markers, 3)`` metres: ``(n, markers)``, whether each
    marker has a coordinate beyond :data:`MAX_COORDINATE_M` (or an infinite one; NaN is a
    missing marker), or None where none has: one pass in numba when all is well. The one
    test of the pipeline and the recognizer alike (:data:`FAR_WHY` says it)."""
    if not _any_beyond()(block.reshape(-1), MAX_COORDINATE_M):
        return None
    import numpy as np

    return (np.abs(block) > MAX_COORDINATE_M).any(axis=2)


@cache
def _any_beyond() -> Any:
    """The kernel of :func:`far_markers`, imported once (this module stays light; an
    import statement on every live frame cost 0.8 µs of its 1.7)."""
    from streamrec.kernels.segment_ops import any_beyond

    return any_beyond
