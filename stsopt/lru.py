"""A least-recently-used cache of things that are slow to build and large to keep.

Used for the simulation models (an MJCF compile or a PyBullet physics client per model settings,
`stsopt.sim.mjcf`, `stsopt.sim.bullet`) and the IPOPT solvers of an NLP (one per options,
`stsopt.solver.compiled`): a study that sweeps friction, gains or solver options builds one per
value, and keeping them all grew without bound. A dropped item is freed with its last user.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any


class LRUCache:
    """The `size` most recently used items, each built on first use."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The item of `key`, built with `build()` when it is not kept."""
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        item = build()
        self._items[key] = item
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return item

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        self._items.clear()
