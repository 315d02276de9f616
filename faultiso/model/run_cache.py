"""A small cache of what is built from one :class:`~faultiso.protocol.Run`, by run identity.

A diagnosis asks for the same run's costly builds several times (the state sensitivities of
a measured turn, for the fit and again for the advice's protocols; the whitening tables, at
every process-noise level the level search tries).  Runs hold arrays, so they are not
hashable; the key is their identity, and each entry keeps its Run so that an identity is
never reused while cached.  The oldest entry goes first.  Thread-safe; a build may run
twice under a race, with the same result.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np


class RunCache:
    """Results of ``build()`` by (run identity, key), read-only, the last ``size`` kept."""

    def __init__(self, size: int):
        self.size = int(size)
        self._entries: dict = {}
        self._lock = threading.Lock()

    def get(self, run, key: tuple, build: Callable[[], object]):
        """The cached result for ``run`` and ``key``, else ``build()``'s, cached (its arrays, or
        those of the tuple it returns, made read-only)."""
        full = (id(run), *key)
        with self._lock:
            hit = self._entries.get(full)
        if hit is not None and hit[0] is run:
            return hit[1]
        out = build()
        for a in out if isinstance(out, tuple) else (out,):
            if isinstance(a, np.ndarray):
                a.setflags(write=False)
        with self._lock:
            if len(self._entries) >= self.size:
                self._entries.pop(next(iter(self._entries)))
            self._entries[full] = (run, out)
        return out

    def clear(self) -> None:
        """Forget every entry."""
        with self._lock:
            self._entries.clear()


__all__ = ["RunCache"]
