"""The pipeline's figures while it runs: losses by cause, each sink's report, the status
snapshot, and the kernel's drops on an OSC source's socket (:func:`udp_drops`)."""

from __future__ import annotations

import time

from streamrec.live.delivery import Delivery
from streamrec.live.protocols import FrameSource
from streamrec.live.recognition import Session
from streamrec.live.stats import PipelineStats, PipelineStatus, loss_causes

__all__ = ["udp_drops"]


class Reporting:
    """The figures part of :class:`~streamrec.live.pipeline._Pipeline`, which sets these
    attributes."""

    source: FrameSource
    stats: PipelineStats
    _delivery: Delivery
    _live: dict[str, Session]
    _t0: float
    _udp_port: int | None
    _udp_base: int | None
    _udp_last: int | None

    # -- work -------------------------------------------------------------------------

    def _losses_now(self, kernel: int | None) -> dict[str, int]:
        st = self.stats
        return loss_causes(self.source.stats, kernel, st.rejected, self._delivery.reports(),
                           st.shed, st.worker_lost)  # fmt: skip

    def _stats_now(self, kernel: int | None) -> PipelineStats:
        """A copy of the run's counters as they stand, source and sinks included."""
        out = self.stats.copy()
        out.elapsed = time.perf_counter() - self._t0
        out.source = self.source.stats.copy()
        out.kernel_drops = kernel
        out.sinks = self._delivery.reports()
        out.sessions_live = len(self._live)
        return out

    def _kernel_drops(self) -> int | None:
        """Kernel drops since the start; the last value read once the socket is closed."""
        if not self._udp_port or self._udp_base is None:
            return None
        now = udp_drops(self._udp_port)
        if now is not None:
            self._udp_last = now - self._udp_base
        return self._udp_last

    def _snapshot(self, now: float, fps: float, kernel: int | None) -> PipelineStatus:
        return PipelineStatus.of(self._stats_now(kernel), fps=fps, sessions=len(self._live))


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped so far on the UDP socket bound to local ``port``
    (the ``drops`` column of Linux's ``/proc/net/udp`` and ``udp6``); None elsewhere."""
    found = None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table, encoding="ascii") as fh:
                next(fh, None)
                for line in fh:
                    fields = line.split()
                    if len(fields) > 12 and int(fields[1].rpartition(":")[2], 16) == port:
                        found = (found or 0) + int(fields[-1])
        except (OSError, ValueError):
            continue
    return found
