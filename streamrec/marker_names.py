"""Marker names, as models, takes and live streams spell them.

A name matches itself, or else the same name without its ``Subject:`` prefix and
without case (``Anna:LFHD`` is a model's ``Daniel:LFHD``) where only one of the names
looked in has that key: a model trained on one performer's takes reads another's.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

#: Names resolved through their key that an index remembers (a stream that sends
#: ever new names costs a key lookup each, never memory without bound).
_REMEMBERED = 4096


def marker_key(name: str) -> str:
    """How marker names are compared: without a ``Subject:`` prefix, without case."""
    return name.rpartition(":")[2].casefold()


class MarkerIndex(Mapping[str, int]):
    """The position of each of ``markers`` by name, matched as the module says."""

    def __init__(self, markers: Sequence[str]) -> None:
        self.markers = tuple(markers)
        self._exact = {m: i for i, m in enumerate(self.markers)}
        by_key: dict[str, list[int]] = {}
        for i, m in enumerate(self.markers):
            by_key.setdefault(marker_key(m), []).append(i)
        self._by_key = {k: v[0] for k, v in by_key.items() if len(v) == 1}
        #: keys more than one marker has (``Anna:LFHD`` and ``Bob:LFHD``): no match
        self.ambiguous = frozenset(k for k, v in by_key.items() if len(v) > 1)
        self._found = dict(self._exact)

    def get(self, name: str, default: int | None = None) -> int | None:  # type: ignore[override]
        i = self._found.get(name)
        if i is not None:
            return i
        i = self._by_key.get(marker_key(name))
        if i is None:
            return default
        if len(self._found) < len(self._exact) + _REMEMBERED:
            self._found[name] = i
        return i

    def __getitem__(self, name: str) -> int:
        i = self.get(name)
        if i is None:
            raise KeyError(name)
        return i

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self.get(name) is not None

    def __iter__(self) -> Iterator[str]:
        return iter(self.markers)

    def __len__(self) -> int:
        return len(self.markers)

    def missing(self, names: Sequence[str]) -> list[str]:
        """Those of ``names`` that match none of the markers."""
        return [n for n in names if self.get(n) is None]

    def why_missing(self, names: Sequence[str]) -> str:
        """What an error says of the markers ``names`` lacks: which, and which of them
        more than one marker could be."""
        missing = self.missing(names)
        twice = [n for n in missing if marker_key(n) in self.ambiguous]
        text = f"{missing}"
        if twice:
            text += f" ({twice} match more than one marker there, one per subject prefix)"
        return text
