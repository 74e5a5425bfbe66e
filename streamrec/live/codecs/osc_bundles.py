"""What the bundle layouts (``markers``, ``qtm``) share: the layout cache that reads a
bundle of a layout seen before fast, and their base class :class:`BundleCodec`."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from streamrec.live.codecs.osc_wire import BUNDLE, DecodedFrame

# -- a decoded bundle's layout, kept: the next bundle of the same layout is read fast ----


def _message_offsets(
    data: bytes,
    start: int,
    stop: int,
    out: list[tuple[int, int, str, str, int]],
    bundles: list[int],
) -> bool:
    """Append ``(element start, structure end, address, type tags, arguments offset)`` of
    every message in the bundle ``data[start:stop]`` to ``out`` (and the element start of
    every nested bundle to ``bundles``); False if a message has other than i / f / d
    arguments (its layout then depends on its values)."""
    i = start + 16
    while i < stop:
        (size,) = struct.unpack_from(">i", data, i)
        body = i + 4
        if data.startswith(BUNDLE, body):
            bundles.append(i)
            if not _message_offsets(data, body, body + size, out, bundles):
                return False
        else:
            a_end = data.index(b"\x00", body)
            address = data[body:a_end].decode("utf-8")
            t_start = (a_end // 4 + 1) * 4
            t_end = data.index(b"\x00", t_start)
            tags = data[t_start + 1 : t_end].decode("ascii")
            if any(c not in "ifd" for c in tags):
                return False
            out.append((i, (t_end // 4 + 1) * 4, address, tags, (t_end // 4 + 1) * 4))
        i = body + size
    return True


class LayoutCache:
    """What the slow, checking decoder found in a bundle, kept by the bundle's layout (its
    header, element sizes, addresses and type tags: every byte but the arguments').

    A later datagram with the same layout is read with two numpy operations: a masked
    compare of its layout bytes, and a gather of its float words. The layout is only kept
    once the fast read of the datagram it came from gave exactly what the slow one did.
    """

    MAX = 32  # layouts kept (a stream has one or two per session)

    def __init__(self) -> None:
        self._layouts: dict[int, list[tuple[np.ndarray, np.ndarray, Any]]] = {}
        self._count = 0

    def get(self, data: bytes) -> DecodedFrame | None:
        found = self._layouts.get(len(data))
        if not found:
            return None
        buf = np.frombuffer(data, np.uint8)
        for mask, ref, read in found:  # (sessions of one size: one layout each)
            if not np.bitwise_and(np.bitwise_xor(buf, ref), mask).any():
                return read(data)
        return None

    def learn(self, data: bytes, slow: DecodedFrame, plan: Any) -> None:
        """Keep the layout of ``data``; ``plan(messages)`` gives its reader or None."""
        if len(data) % 4 or self._count >= self.MAX:
            return
        messages: list[tuple[int, int, str, str, int]] = []
        bundles: list[int] = []
        try:
            if not _message_offsets(data, 0, len(data), messages, bundles):
                return
        except (ValueError, struct.error, UnicodeDecodeError):
            return
        read = plan(messages)
        if read is None:
            return
        fast = read(data)
        same = (
            fast.session == slow.session and fast.time == slow.time
            and fast.frame == slow.frame and fast.unknown == slow.unknown
            and np.array_equal(fast.positions, slow.positions, equal_nan=True)
        )  # fmt: skip
        if not same:
            return
        mask = np.zeros(len(data), np.uint8)
        mask[:8] = 0xFF  # "#bundle\0"; the timetag is not layout
        for elem, struct_end, _, _, _ in messages:
            mask[elem:struct_end] = 0xFF
        for elem in bundles:  # a nested bundle's size and "#bundle\0"
            mask[elem : elem + 12] = 0xFF
        ref = np.frombuffer(data, np.uint8).copy()
        self._layouts.setdefault(len(data), []).append((mask, ref, read))
        self._count += 1


def rows_reader(
    n_markers: int,
    rows: list[tuple[int, int]],
    scale: float,
    session: str,
    unknown: tuple[str, ...],
    time_frame: Any,
) -> Any:
    """A reader: marker ``rows[k] = (marker, word offset of its x)``, scaled; ``time_frame(
    data) -> (time, frame)``."""
    idx = np.array([w + j for _, w in rows for j in range(3)], np.int64)
    which = np.array([m for m, _ in rows], np.int64)

    def read(data: bytes) -> DecodedFrame:
        words = np.frombuffer(data, ">f4")
        pos = np.full((n_markers, 3), np.nan)
        with np.errstate(invalid="ignore"):
            pos[which] = words[idx].astype(np.float64).reshape(-1, 3)
        if scale != 1.0:
            pos *= scale
        time, frame = time_frame(data)
        return DecodedFrame(session, time, frame, pos, unknown)

    return read


class BundleCodec:
    """What the bundle layouts share: ``decode`` reads a bundle of a layout seen before
    through the :class:`LayoutCache`, else checks it (``_decode_checked``) and keeps its
    layout (``_plan`` gives the fast reader)."""

    _cache: LayoutCache

    def decode(self, data: bytes) -> DecodedFrame:
        fast = self._cache.get(data)
        if fast is not None:
            return fast
        decoded = self._decode_checked(data)
        self._cache.learn(data, decoded, lambda msgs: self._plan(msgs, decoded))
        return decoded

    def _decode_checked(self, data: bytes) -> DecodedFrame:  # pragma: no cover
        raise NotImplementedError

    def _plan(self, messages: list[tuple[int, int, str, str, int]], d: DecodedFrame) -> Any:
        raise NotImplementedError  # pragma: no cover
