"""The simulation models a process keeps: the most recently used ones, a fixed number.

Building a model (MJCF compile, or a PyBullet physics client) takes about 0.1-1 s, so every
rollout of a grid reuses it; a study that sweeps model settings (friction, masses, gains) builds
one per value, and keeping them all grew without bound (about 0.35 MB per MuJoCo model, a
connected physics client per PyBullet model). A model dropped here is freed with its last user.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

#: models kept per engine
MODEL_CACHE_SIZE = 16


class ModelCache:
    """A least-recently-used cache of `size` models."""

    def __init__(self, size: int = MODEL_CACHE_SIZE):
        self.size = size
        self._models: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The model of `key`, built with `build()` when it is not kept."""
        if key in self._models:
            self._models.move_to_end(key)
            return self._models[key]
        model = build()
        self._models[key] = model
        while len(self._models) > self.size:
            self._models.popitem(last=False)
        return model

    def __len__(self) -> int:
        return len(self._models)

    def clear(self) -> None:
        self._models.clear()
