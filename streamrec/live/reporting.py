"""The pipeline's figures while it runs: losses by cause, each sink's report, the status
snapshot, and the kernel's drops on an OSC source's socket (:func:`udp_drops`)."""

from __future__ import annotations

from streamrec.live.protocols import EventSink, FrameSource
from streamrec.live.recognition import _Session
from streamrec.live.stats import PipelineStats, PipelineStatus, SinkReport, _losses

__all__ = ["udp_drops"]


class _Reporting:
    """The figures part of :class:`~streamrec.live.pipeline._Pipeline`, which sets these
    attributes."""

    source: FrameSource
    sinks: list[EventSink]
    stats: PipelineStats
    _live: dict[str, _Session]
    _failed: list[int]
    _t0: float
    _udp_port: int | None
    _udp_base: int | None
    _udp_last: int | None

    # -- work -------------------------------------------------------------------------

    def _losses_now(self, kernel: int | None) -> dict[str, int]:
        return _losses(
            self.source.stats, kernel, self.stats.rejected, self._sink_reports(), self.stats.shed
        )

    def _sink_reports(self) -> list[SinkReport]:
        reports = []
        for i, sink in enumerate(self.sinks):
            st = getattr(sink, "stats", None)
            reports.append(
                SinkReport(
                    repr(sink),
                    sent=int(getattr(st, "sent", 0)),
                    failed=self._failed[i],
                    dropped=int(getattr(st, "dropped", 0)),
                    unsent=int(getattr(st, "unsent", 0)),
                    network_errors=int(getattr(st, "network_errors", 0)),
                )
            )
        return reports

    def _kernel_drops(self) -> int | None:
        """Kernel drops since the start; the last value read once the socket is closed."""
        if not self._udp_port or self._udp_base is None:
            return None
        now = udp_drops(self._udp_port)
        if now is not None:
            self._udp_last = now - self._udp_base
        return self._udp_last

    def _snapshot(self, now: float, fps: float, kernel: int | None) -> PipelineStatus:
        st = self.stats
        return PipelineStatus(
            elapsed=now - self._t0,
            fps=fps,
            frames=st.frames,
            sessions=len(self._live),
            events=st.events,
            motions=st.motions,
            rejected=st.rejected,
            sink_failures=st.sink_failures,
            kernel_drops=kernel,
            source=self.source.stats.copy(),
            latency_p50=st.latency.quantile(0.5),
            latency_p99=st.latency.quantile(0.99),
            last_motion=st.last_motion,
            losses=self._losses_now(kernel),
        )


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
