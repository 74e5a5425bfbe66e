"""A fake OptiTrack Motive speaking NatNet over UDP, for the ``natnet://`` source's tests.

Written from the protocol as the ``natnet`` library (after NaturalPoint's sample client)
reads it: every packet is ``<HH`` (message id, body size) then its body. To
``NAT_CONNECT`` (0) it answers ``NAT_SERVERINFO`` (1: a 256-byte application name, the
server's and the protocol's versions as four bytes each); to ``NAT_REQUEST_MODELDEF`` (4)
``NAT_MODELDEF`` (5: marker set descriptions, type 0, name and marker names, each
dataset's size before it from protocol 4.1). Once a client has said hello it sends
``NAT_FRAMEOFDATA`` (7) to ``data_address`` at ``fps``: the frame number, the marker sets
(name, count, ``<3f`` metres each), empty lists of unlabelled markers, rigid bodies,
skeletons, (4.1: assets,) labelled markers, force plates and devices (from 4.1 each list
with its size), then the suffix: timecode, timestamp ``<d``, three ``<Q`` stamps (3.0+)
and the parameters ``<H`` (bit 2: the tracked models changed).
"""

from __future__ import annotations

import asyncio
import struct

import numpy as np

HEADER = struct.Struct("<HH")
CONNECT, SERVERINFO, MODELDEF_REQUEST, MODELDEF, FRAME, KEEPALIVE = 0, 1, 4, 5, 7, 10


def packet(message: int, body: bytes) -> bytes:
    return HEADER.pack(message, len(body)) + body


def cstr(text: str) -> bytes:
    return text.encode() + b"\0"


class FakeMotive(asyncio.DatagramProtocol):
    """Streams ``sets`` (name -> (marker names, positions ``(n, markers, 3)`` metres)) at
    ``fps`` to ``data_address`` once a client has connected, looping over the frames."""

    def __init__(
        self,
        sets: dict[str, tuple[tuple[str, ...], np.ndarray]],
        fps: float,
        data_address: tuple[str, int],
        *,
        version: tuple[int, int] = (3, 1),
        send_rate: float | None = None,
        loop: bool = True,
    ) -> None:
        self.sets = dict(sets)
        self.fps = fps
        self.data_address = data_address
        self.version = version
        self.send_rate = send_rate or fps  # frames sent per second of wall time
        self.loop = loop  # else: the frames once, then nothing more
        self.requests: list[int] = []
        self.sent = 0
        self.models_changed = False  # the next frame says so
        self.streaming = asyncio.Event()
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self, port: int = 0) -> int:
        """Listen on loopback ``port`` (the command port; 0: a free one); the port."""
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: self, local_addr=("127.0.0.1", port)
        )
        self._task = loop.create_task(self._stream())
        return int(self._transport.get_extra_info("sockname")[1])

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._transport is not None:
            self._transport.close()

    def send_raw(self, data: bytes) -> None:
        assert self._transport is not None
        self._transport.sendto(data, self.data_address)

    # -- the protocol -----------------------------------------------------------------

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        message, _ = HEADER.unpack_from(data)
        self.requests.append(message)
        assert self._transport is not None
        if message == CONNECT:
            body = b"Motive".ljust(256, b"\0") + bytes([3, 1, 0, 0, *self.version, 0, 0])
            self._transport.sendto(packet(SERVERINFO, body), addr)
            self.streaming.set()
        elif message == MODELDEF_REQUEST:
            self._transport.sendto(packet(MODELDEF, self.descriptions()), addr)

    def _sized(self, body: bytes) -> bytes:
        return (struct.pack("<I", len(body)) if self.version >= (4, 1) else b"") + body

    def descriptions(self) -> bytes:
        out = struct.pack("<I", len(self.sets))
        for name, (markers, _) in self.sets.items():
            desc = cstr(name) + struct.pack("<I", len(markers)) + b"".join(map(cstr, markers))
            out += struct.pack("<I", 0) + self._sized(desc)
        return out

    def frame(self, k: int) -> bytes:
        """Frame ``k`` of every set's positions (looping), at ``k / fps`` seconds."""
        sets = {name: pos[k % len(pos)] for name, (_, pos) in self.sets.items()}
        return self.frame_of(k, k / self.fps, sets)

    def frame_of(self, number: int, time: float, sets: dict[str, np.ndarray]) -> bytes:
        """A frame of data: ``sets`` (marker set -> positions ``(markers, 3)``) at ``time``."""

        def listed(items: list[bytes]) -> bytes:
            count = struct.pack("<I", len(items))
            sizes = struct.pack("<I", sum(map(len, items))) if self.version >= (4, 1) else b""
            return count + sizes + b"".join(items)

        encoded = []
        for name, pos in sets.items():
            p = np.asarray(pos, dtype="<f4")
            encoded.append(cstr(name) + struct.pack("<I", len(p)) + p.tobytes())
        body = struct.pack("<I", number) + listed(encoded)
        since = [(0, 0), (0, 0), (2, 1), (4, 1), (2, 3), (2, 9), (2, 11)]  # unlabelled .. devices
        body += b"".join(listed([]) for v in since if self.version >= v)
        param = 2 if self.models_changed else 0
        self.models_changed = False
        body += struct.pack("<IId", 0, 0, time)
        if self.version >= (3, 0):
            body += struct.pack("<QQQ", 0, 0, 0)
        body += struct.pack("<H", param)
        return packet(FRAME, body)

    async def _stream(self) -> None:
        await self.streaming.wait()
        if not self.fps:  # (frames sent by hand only: send_raw(frame_of(...)))
            return
        n = min(len(pos) for _, pos in self.sets.values())
        k = 0
        while self.loop or k < n:
            self.send_raw(self.frame(k))
            self.sent += 1
            k += 1
            await asyncio.sleep(1.0 / self.send_rate)


async def _serve(path: str, port: int, data_port: int, name: str) -> None:
    from streamrec.formats import read_recording

    rec = read_recording(path)
    motive = FakeMotive({name: (rec.markers, rec.positions)}, rec.fps, ("127.0.0.1", data_port))
    await motive.start(port)
    print(f"fake Motive on 127.0.0.1:{port}, frames of {path} to port {data_port}", flush=True)
    await asyncio.Event().wait()


if __name__ == "__main__":  # python tests/fake_natnet.py TAKE [PORT [DATA_PORT [SET]]]
    import sys

    args = sys.argv[1:] + ["1510", "1511", "performer"][len(sys.argv) - 2 :]
    asyncio.run(_serve(args[0], int(args[1]), int(args[2]), args[3]))
