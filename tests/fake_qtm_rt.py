"""A fake Qualisys Track Manager speaking the RT protocol's binary TCP form (little endian,
as on QTM's port 22223), for the ``qtm://`` source's tests.

Written from the protocol as Qualisys' SDK ``qtm-rt`` reads it: every packet is ``<II``
(size including this header, type) then its body; commands and their answers are
NUL-terminated text (type 1), parameters XML (type 2), events one byte (type 6). A data
packet (type 3) is ``<qII`` (timestamp in microseconds, frame number, component count)
and per component ``<II`` (size including this header, type; 3D = 1), then for 3D
``<Ihh`` (marker count, drop rate, out-of-sync rate) and ``<3f`` millimetres per label
of the 3D parameters, NaN for a marker not seen. Like QTM, it greets a client with
"QTM RT Interface connected" and streams only after ``streamframes allframes 3d``.
"""

from __future__ import annotations

import asyncio
import math
import struct

import numpy as np

HEADER = struct.Struct("<II")
COMMAND, XML, DATA, EVENT = 1, 2, 3, 6


def packet(kind: int, body: bytes) -> bytes:
    return HEADER.pack(HEADER.size + len(body), kind) + body


class FakeQtmRt:
    """Streams ``positions (n, len(labels), 3)`` metres at ``fps`` to each client that asks,
    frame after frame (looping), with the labels in ``labels``' order."""

    def __init__(
        self,
        labels: tuple[str, ...],
        positions: np.ndarray,
        fps: float,
        *,
        send_rate: float | None = None,
        loop: bool = True,
    ) -> None:
        self.labels = labels
        self.positions = positions
        self.fps = fps
        self.send_rate = send_rate or fps  # frames sent per second of wall time
        self.loop = loop  # else: positions once, then nothing more
        self.commands: list[str] = []
        self.sent = 0
        self.clock = 0  # frames since the current take began
        self._writers: list[asyncio.StreamWriter] = []
        self._streaming: set[asyncio.StreamWriter] = set()
        self._server: asyncio.Server | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self, port: int = 0) -> int:
        """Listen on ``port`` (0: a free one) of the loopback; the port."""
        self._server = await asyncio.start_server(
            self._client, "127.0.0.1", port, reuse_address=True
        )
        self._task = asyncio.create_task(self._stream())
        return int(self._server.sockets[0].getsockname()[1])

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        for w in self._writers:
            w.close()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    def event(self, code: int) -> None:
        """Send QTM event ``code`` (the SDK's QRTEvent numbering) to every client."""
        for w in self._writers:
            w.write(packet(EVENT, bytes([code])))

    def new_take(self, code: int = 8) -> None:
        """A new measurement: event ``code`` (8: RT From File Started), clock back to 0."""
        self.event(code)
        self.clock = 0

    def parameters(self) -> bytes:
        names = "".join(
            f"<Label><Name>{n}</Name><RGBColor>255</RGBColor></Label>" for n in self.labels
        )
        return (
            "<QTM_Parameters_Ver_1.25><The_3D><AxisUpwards>+Z</AxisUpwards>"
            f"<Labels>{len(self.labels)}</Labels>{names}</The_3D></QTM_Parameters_Ver_1.25>"
        ).encode()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.append(writer)
        writer.write(packet(COMMAND, b"QTM RT Interface connected\0"))
        try:
            while True:
                size, _kind = HEADER.unpack(await reader.readexactly(HEADER.size))
                text = (await reader.readexactly(size - HEADER.size)).rstrip(b"\0").decode()
                self.commands.append(text)
                word = text.lower()
                if word.startswith("version"):
                    writer.write(packet(COMMAND, f"Version set to {text.split()[-1]}\0".encode()))
                elif word == "getparameters 3d":
                    writer.write(packet(XML, self.parameters() + b"\0"))
                elif word == "streamframes allframes 3d":
                    self._streaming.add(writer)
                elif word == "streamframes stop":
                    self._streaming.discard(writer)
                else:
                    writer.write(packet(COMMAND, b"Command not understood\0"))
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            self._streaming.discard(writer)
            if writer in self._writers:
                self._writers.remove(writer)

    def frame(self, k: int, clock: int) -> bytes:
        pos = self.positions[k % len(self.positions)] * 1000.0
        markers = b"".join(
            struct.pack("<3f", *((math.nan,) * 3 if np.isnan(p).any() else p)) for p in pos
        )
        body3d = struct.pack("<Ihh", len(self.labels), 0, 0) + markers
        component = HEADER.pack(HEADER.size + len(body3d), 1) + body3d
        micros = round(clock * 1e6 / self.fps)
        return packet(DATA, struct.pack("<qII", micros, k, 1) + component)

    async def _stream(self) -> None:
        while True:
            await asyncio.sleep(1.0 / self.send_rate)
            if self._streaming and (self.loop or self.sent < len(self.positions)):
                data = self.frame(self.sent, self.clock)
                for w in list(self._streaming):
                    w.write(data)
                self.sent += 1
                self.clock += 1
