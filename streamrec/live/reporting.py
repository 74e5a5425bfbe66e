"""The pipeline's figures while it runs: losses by cause, each sink's report, the status
snapshot, and the kernel's drops on an OSC source's socket (:func:`udp_drops`)."""

from __future__ import annotations

import time

from streamrec.live.delivery import Delivery
from streamrec.live.protocols import FrameSource
from streamrec.live.recognition import Recognition
from streamrec.live.stats import PipelineStats, PipelineStatus, loss_causes

__all__ = ["Reporting", "udp_drops"]


class Reporting:
    """The run's figures as they stand, from ``stats``, the ``source``'s and the sinks'
    counters (``delivery``), the sessions of ``recognition`` and the kernel's drops on
    the socket of ``udp_port`` (an OSC source's; None: none)."""

    def __init__(
        self,
        source: FrameSource,
        stats: PipelineStats,
        delivery: Delivery,
        recognition: Recognition,
    ) -> None:
        self.source = source
        self.stats = stats
        self._delivery = delivery
        self._recognition = recognition
        self.t0 = time.perf_counter()
        self._udp_port: int | None = None
        self._udp_base: int | None = None
        self._udp_last: int | None = None

    def start(self, udp_port: int | None) -> None:
        """The run starts now; kernel drops are counted from here on ``udp_port``."""
        self.t0 = time.perf_counter()
        self._udp_port = udp_port
        self._udp_base = udp_drops(udp_port) if udp_port else None
        self._udp_last = 0 if self._udp_base is not None else None

    def losses_now(self, kernel: int | None) -> dict[str, int]:
        st = self.stats
        return loss_causes(self.source.stats, kernel, st.rejected, self._delivery.reports(),
                           st.shed, st.worker_lost)  # fmt: skip

    def stats_now(self, kernel: int | None) -> PipelineStats:
        """A copy of the run's counters as they stand, source and sinks included."""
        out = self.stats.copy()
        out.elapsed = time.perf_counter() - self.t0
        out.source = self.source.stats.copy()
        out.kernel_drops = kernel
        out.sinks = self._delivery.reports()
        out.sessions_live = self._recognition.live
        return out

    def kernel_drops(self) -> int | None:
        """Kernel drops since the start; the last value read once the socket is closed."""
        if not self._udp_port or self._udp_base is None:
            return None
        now = udp_drops(self._udp_port)
        if now is not None:
            self._udp_last = now - self._udp_base
        return self._udp_last

    def snapshot(self, fps: float, kernel: int | None) -> PipelineStatus:
        return PipelineStatus.of(self.stats_now(kernel), fps=fps, sessions=self._recognition.live)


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
