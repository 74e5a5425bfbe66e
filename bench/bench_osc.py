"""OSC receive path: decode cost per frame, and a sustained loopback load.

    python bench/bench_osc.py [--senders 50] [--hz 120] [--seconds 5] [--markers 24]

1. Decoding one 24-marker ``flat`` frame (73 float arguments): streamrec's fast decoder
   (``FlatCodec.decode``) beside python-osc's parser (``OscMessage``, ``OscPacket``), and
   the ratio; the bundle layouts (``markers``, ``qtm``): a bundle of a layout already
   seen (every frame but the first of a stream) and the first one (python-osc, checked).
   Encoding one frame (replay and the senders below): the codecs' hand-written
   encoders beside python-osc's builders of the same bytes, and the ratio.
2. Sustained load: ``--senders`` concurrent senders (one UDP socket and one session each,
   in a separate process) at ``--hz`` each, 24-marker ``flat`` frames, for ``--seconds``
   into one :class:`~streamrec.live.sources.OscSource`. Each frame's time is the sender's
   ``time.perf_counter()`` (CLOCK_MONOTONIC, shared by processes on Linux), so receipt
   latency = ``Frame.received - Frame.time`` (send -> datagram callback) and delivery
   latency = consumer's ``perf_counter()`` - ``Frame.time`` (-> out of the queue).
   Reported: sent, received, accepted, lost (sent - accepted, with the kernel's own
   socket drop count from /proc/net/udp), latency p50 / p99 / max.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from pythonosc import osc_packet
from pythonosc.osc_message import OscMessage

from streamrec.live.codecs.osc import FlatCodec, MarkersCodec, QtmCodec
from streamrec.live.sources import OscSource


def per_call_us(fn: object, number: int) -> float:
    timer = timeit.Timer(fn)  # type: ignore[arg-type]
    return min(timer.repeat(repeat=5, number=number)) / number * 1e6


def bench_decode(n_markers: int) -> None:
    rng = np.random.default_rng(0)
    names = [f"M{i:02d}" for i in range(n_markers)]
    pos = rng.uniform(-1.0, 1.0, (n_markers, 3))
    pos[3] = np.nan
    flat = FlatCodec(n_markers)
    dgram_d = flat.encode(12.345, pos)
    dgram_f = flat.encode(12.345, pos, time_type="f")
    markers = MarkersCodec(names)
    qtm = QtmCodec(names)
    bundle_m = markers.encode(12.345, pos, frame=1481)
    bundle_q = qtm.encode(12.345, pos, frame=1481)
    assert np.array_equal(
        flat.decode(dgram_f).positions.ravel(),
        np.array(OscMessage(dgram_f).params[1:]),
        equal_nan=True,
    )
    n_args = 1 + 3 * n_markers
    print(f"decode one {n_markers}-marker frame ({n_args} arguments, {len(dgram_d)} bytes)")
    rows = [
        ("flat, streamrec FlatCodec.decode (',d fff...')", lambda: flat.decode(dgram_d), 20000),
        ("flat, streamrec FlatCodec.decode (',f fff...')", lambda: flat.decode(dgram_f), 20000),
        ("flat, python-osc OscMessage(dgram).params", lambda: OscMessage(dgram_f).params, 3000),
        ("flat, python-osc OscPacket(dgram)", lambda: osc_packet.OscPacket(dgram_f), 3000),
        ("markers bundle, MarkersCodec (its layout kept)", lambda: markers.decode(bundle_m), 5000),
        ("qtm bundle, QtmCodec (its layout kept)", lambda: qtm.decode(bundle_q), 5000),
        (
            "markers bundle, first of a layout (python-osc, checked)",
            lambda: markers._decode_checked(bundle_m),
            300,
        ),
        (
            "qtm bundle, first of a layout (python-osc, checked)",
            lambda: qtm._decode_checked(bundle_q),
            300,
        ),
    ]
    results = {}
    for label, fn, number in rows:
        results[label] = us = per_call_us(fn, number)
        print(f"  {label:<52} {us:8.2f} us")
    ours = results[rows[1][0]]
    theirs = results[rows[2][0]]
    print(f"  python-osc OscMessage / streamrec fast decoder: {theirs / ours:.1f}x")


def bench_encode(n_markers: int) -> None:
    """Encoding one frame (what replay and the load's senders do per frame): the codecs'
    hand-written encoders beside python-osc's builders of the same bytes."""
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    pos = np.random.default_rng(0).uniform(-1.0, 1.0, (n_markers, 3))
    names = [f"M{i:02d}" for i in range(n_markers)]
    flat, markers = FlatCodec(n_markers), MarkersCodec(names)

    def built_flat() -> bytes:
        b = OscMessageBuilder("/streamrec/frame")
        b.add_arg(12.345, "d")
        for v in pos.reshape(-1).tolist():
            b.add_arg(v, "f")
        return b.build().dgram

    def built_markers() -> bytes:
        bundle = OscBundleBuilder(IMMEDIATELY)
        for name, xyz in zip(names, pos.tolist(), strict=True):
            b = OscMessageBuilder(f"/streamrec/marker/{name}")
            for v in xyz:
                b.add_arg(v, "f")
            bundle.add_content(b.build())  # type: ignore[arg-type]
        return bundle.build().dgram

    assert built_flat() == flat.encode(12.345, pos)  # (the same bytes)
    print(f"encode one {n_markers}-marker frame")
    rows = [
        ("flat, streamrec FlatCodec.encode", lambda: flat.encode(12.345, pos), 20000),
        ("flat, python-osc OscMessageBuilder", built_flat, 1000),
        ("markers bundle, streamrec MarkersCodec.encode", lambda: markers.encode(12.345, pos,
                                                                                  frame=1),
         1000),
        ("markers bundle, python-osc builders", built_markers, 300),
    ]  # fmt: skip
    results = [per_call_us(fn, number) for _, fn, number in rows]
    for (label, _, _), us in zip(rows, results, strict=True):
        print(f"  {label:<52} {us:8.2f} us")
    print(f"  python-osc builder / streamrec encoder: flat {results[1] / results[0]:.1f}x, "
          f"markers {results[3] / results[2]:.1f}x")  # fmt: skip


# -- sustained load -----------------------------------------------------------------------


async def _sender_main(port: int, senders: int, hz: float, seconds: float, n: int) -> None:
    codec = FlatCodec(n)
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1.0, 1.0, (n, 3))
    loop = asyncio.get_running_loop()
    start = loop.time() + 0.2
    counts = [0] * senders

    async def one(k: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        sock.connect(("127.0.0.1", port))
        session = f"s{k:02d}"
        period = 1.0 / hz
        t = start + period * k / senders  # spread the senders over one period
        end = start + seconds
        while t < end:
            delay = t - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            data = codec.encode(time.perf_counter(), pos, session=session)
            try:
                sock.send(data)
                counts[k] += 1
            except BlockingIOError:
                pass  # counted as not sent
            t += period
        sock.close()

    await asyncio.gather(*(one(k) for k in range(senders)))
    print(json.dumps({"sent": sum(counts)}))


def kernel_drops(port: int) -> int | None:
    """The kernel's drop counter of the UDP socket bound to ``port`` (Linux only)."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            return int(fields[-1])
    return None


async def bench_load(senders: int, hz: float, seconds: float, n: int) -> None:
    names = [f"M{i:02d}" for i in range(n)]
    receipt: list[float] = []
    delivery: list[float] = []
    async with OscSource(names, port=0, queue_size=4096) as source:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, __file__, "--sender", str(source.port), str(senders), str(hz),
            str(seconds), str(n), stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip

        async def consume() -> None:
            async for frame in source:
                now = time.perf_counter()
                receipt.append(frame.received - frame.time)
                delivery.append(now - frame.time)

        cpu0 = time.process_time()
        wall0 = time.perf_counter()
        consumer = asyncio.create_task(consume())
        out, _ = await proc.communicate()
        await asyncio.sleep(0.2)  # let the last datagrams in
        drops = kernel_drops(source.port)
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        await source.close()
        await consumer
    sent = json.loads(out)["sent"]
    stats = source.stats
    r = np.array(receipt) * 1e3
    d = np.array(delivery) * 1e3
    rate = senders * hz
    print(
        f"\nsustained load: {senders} senders x {hz:g} Hz = {rate:g} frames/s of {n}-marker "
        f"flat frames for {seconds:g} s (sender in another process; {os.cpu_count()} CPUs)"
    )
    lost = sent - stats.accepted
    print(
        f"  sent {sent}, received {stats.received}, accepted {stats.accepted}, "
        f"lost {lost} ({lost / max(sent, 1):.2%})"
    )
    print(
        f"  source stats: malformed {stats.malformed}, dropped (queue full) {stats.dropped}, "
        f"duplicate {stats.duplicate}, out_of_order {stats.out_of_order}; kernel socket "
        f"drops {drops if drops is not None else 'n/a'}"
    )
    if len(r):
        print(
            f"  receipt latency  (send -> callback):  p50 {np.percentile(r, 50):.3f} ms  "
            f"p99 {np.percentile(r, 99):.3f} ms  max {r.max():.3f} ms"
        )
        print(
            f"  delivery latency (send -> consumer):  p50 {np.percentile(d, 50):.3f} ms  "
            f"p99 {np.percentile(d, 99):.3f} ms  max {d.max():.3f} ms"
        )
    print(
        f"  receiver process CPU: {cpu:.2f} s over {wall:.1f} s wall for {len(r)} frames "
        f"({cpu / max(len(r), 1) * 1e6:.1f} us/frame, decode + queue + consumer + asyncio)"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--sender":
        port, senders, hz, seconds, n = sys.argv[2:7]
        asyncio.run(_sender_main(int(port), int(senders), float(hz), float(seconds), int(n)))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--senders", type=int, default=50)
    parser.add_argument("--hz", type=float, default=120.0)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--markers", type=int, default=24)
    parser.add_argument("--decode-only", action="store_true")
    args = parser.parse_args()
    bench_decode(args.markers)
    bench_encode(args.markers)
    if not args.decode_only:
        asyncio.run(bench_load(args.senders, args.hz, args.seconds, args.markers))


if __name__ == "__main__":
    main()
