"""A least-recently-used cache of things that are slow to build and large to keep.

Used for the simulation models (an MJCF compile or a PyBullet physics client per model settings,
`stsopt.sim.mjcf`, `stsopt.sim.bullet`) and the IPOPT solvers of an NLP (one per options,
`stsopt.solver.compiled`): a study that sweeps friction, gains or solver options builds one per
value, and keeping them all grew without bound. A dropped item is freed with its last user.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

_MISSING = object()


class LRUCache:
    """The `size` most recently used items, each built on first use (safe to share between threads:
    two threads that miss the same key at once may both build it, and both get the first one kept)."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The item of `key`, built with `build()` (outside the lock) when it is not kept."""
        with self._lock:
            item = self._items.get(key, _MISSING)
            if item is not _MISSING:
                self._items.move_to_end(key)
                return item
        built = build()
        with self._lock:
            item = self._items.setdefault(key, built)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return item

    def __len__(self) -> int:
        return len(self._items)
