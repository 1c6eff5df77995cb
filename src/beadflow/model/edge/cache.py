"""Edges of existence already located, kept by the solver object that located them.

An entry is keyed by the groups the edge depends on, ``(S, T, Phi, L)`` for the membrane and
``("coupled", S, T, Phi, L)`` for the coupled wall, and holds ``(P*, est, state)``: the edge, its estimated
relative error and the solution there (``(u, q)``, coupled ``(u, q, P)``; ``None`` where the edge could not
be located, then ``P*`` is NaN). The entries are results of :func:`beadflow.model.edge.limit.locate`, a
pure function of the key, so a cache only saves work: a cold and a warm cache give the same answers.
"""
from __future__ import annotations

import threading
from collections import OrderedDict

#: Entries kept; the least recently stored are dropped beyond it.
EDGE_CACHE_SIZE = 4096


def edge_key(S, T, Phi, L, wall: str = "membrane") -> tuple:
    """The key of one point's edge: ``(S, T, Phi, L)`` as floats, prefixed by the wall unless membrane."""
    k = (float(S), float(T), float(Phi), float(L))
    return k if wall == "membrane" else (wall,) + k


class EdgeCache:
    """A bounded, thread-safe mapping ``key -> (P*, est, state)`` of located edges (see the module).

    Picklable (the lock is not pickled): a map hands the edges of its columns to its workers as one.

    >>> c = EdgeCache()
    >>> c.put({edge_key(1.0, 1e-4, 0.05, 0.0): (1.5, 1e-6, None)})
    >>> c.get([edge_key(1.0, 1e-4, 0.05, 0.0)])[0][0]
    1.5
    """

    def __init__(self, entries: dict | None = None, size: int = EDGE_CACHE_SIZE):
        self._lock = threading.Lock()
        self._entries: OrderedDict = OrderedDict()
        self.size = int(size)
        if entries:
            self.put(entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key) -> bool:
        return key in self._entries

    def get(self, keys, default=None) -> list:
        """The entries of ``keys`` (``default`` where missing), in order."""
        with self._lock:
            return [self._entries.get(k, default) for k in keys]

    def put(self, entries: dict) -> None:
        """Store ``{key: (P*, est, state)}``, the least recently stored dropped beyond :attr:`size`."""
        with self._lock:
            for k, v in entries.items():
                self._entries[k] = v
                self._entries.move_to_end(k)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)

    def export(self, keys=None) -> dict:
        """A plain dict of the entries of ``keys`` that are present (all entries without ``keys``)."""
        with self._lock:
            if keys is None:
                return dict(self._entries)
            return {k: self._entries[k] for k in keys if k in self._entries}

    def merge(self, other: "EdgeCache | dict") -> None:
        """Store every entry of ``other`` (another cache or an :meth:`export`)."""
        self.put(other.export() if isinstance(other, EdgeCache) else other)

    def __getstate__(self):
        return {"size": self.size, "entries": self.export()}

    def __setstate__(self, state):
        self.__init__(state["entries"], state["size"])

    def __repr__(self) -> str:
        return f"EdgeCache({len(self)} edges)"
