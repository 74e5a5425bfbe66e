"""A fake Qualisys Track Manager for the tests: it streams 3D frames over OSC only after
the RT protocol's handshake, as QTM does.

A client sends ``/qtm "Connect" PORT`` (``,si``) to the fake's OSC port, then
``/qtm "StreamFrames AllFrames 3D"``; the fake answers each command with a
``/qtm/cmd_res`` message and then sends one ``/qtm/data`` + ``/qtm/3d/NAME`` bundle per
frame to the client's address at PORT, until ``/qtm "Disconnect"`` or :meth:`forget`
(QTM restarted: it knows no client any more).
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
from pythonosc.osc_message import OscMessage

from streamrec.live.codecs.osc import QtmCodec, encode_message


class FakeQtm(asyncio.DatagramProtocol):
    def __init__(self, markers: tuple[str, ...], positions: np.ndarray, fps: float) -> None:
        self.codec = QtmCodec(markers)
        self.positions = positions
        self.fps = fps
        self.commands: list[tuple[Any, ...]] = []
        self.client: tuple[str, int] | None = None
        self.streaming = False
        self.sent = 0
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> int:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(lambda: self, ("127.0.0.1", 0))
        self._transport = transport
        self._task = asyncio.create_task(self._stream())
        return int(transport.get_extra_info("sockname")[1])

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._transport is not None:
            self._transport.close()

    def forget(self) -> None:
        """QTM restarted: no client, no stream, until the handshake comes again."""
        self.client, self.streaming = None, False

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:  # type: ignore[override]
        msg = OscMessage(data)
        self.commands.append((msg.address, *msg.params))
        if msg.address != "/qtm" or not msg.params:
            return
        reply = "Command not understood"
        if msg.params[0] == "Connect" and len(msg.params) == 2:
            self.client, reply = (addr[0], int(msg.params[1])), "Connected"
        elif msg.params[0] == "StreamFrames AllFrames 3D" and self.client is not None:
            self.streaming, reply = True, "Ok"
        elif msg.params[0] == "Disconnect":
            self.forget()
            reply = "Disconnected"
        assert self._transport is not None
        self._transport.sendto(encode_message("/qtm/cmd_res", "s", [reply]), addr)

    async def _stream(self) -> None:
        while True:
            await asyncio.sleep(1.0 / self.fps)
            if self.streaming and self.client is not None and self._transport is not None:
                i = self.sent % len(self.positions)
                frame = self.codec.encode(self.sent / self.fps, self.positions[i], frame=self.sent)
                self._transport.sendto(frame, self.client)
                self.sent += 1
