"""Functions derived from an NLP's symbols, valid only for the symbols they came from.

A `ManifoldNLP` caches what it derives from its CasADi expressions (the
function (x, p) -> (f, g), the cost, the solvers of `nlpsol`, the structure
hash). Its symbolic fields can be replaced (`nlp.f = ...`, `add_cost`,
`dataclasses.replace(nlp, f=...)`), so a cache keyed by name alone goes stale:
a re-solve returned the old optimum with success. Here every cached item lives
in the store of the exact symbol objects (compared by identity) it was derived
from; new symbols get a new, empty store, like CasADi's Opti marks a changed
problem dirty. NLPs made by `with_values` share their symbols and so their
stores (one compiled solver for a whole sweep).
"""

from __future__ import annotations

import threading

#: stores kept per cache (oldest dropped first): one per symbol set an NLP has had
MAX_STORES = 8


class DerivedFunctions:
    """Stores of derived functions, one per tuple of symbol objects (compared with `is`)."""

    def __init__(self) -> None:
        self._entries: list[tuple[tuple, dict]] = []
        self._lock = threading.Lock()

    def store(self, symbols: tuple) -> dict:
        """The store for exactly these symbol objects (a new empty one for symbols not seen)."""
        symbols = tuple(symbols)
        with self._lock:
            for known, store in self._entries:
                if len(known) == len(symbols) and all(a is b for a, b in zip(known, symbols)):
                    return store
            store: dict = {}
            # the entry holds the symbols themselves, so their ids cannot be reused while it lives
            self._entries.append((symbols, store))
            del self._entries[:-MAX_STORES]
            return store

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"DerivedFunctions({len(self._entries)} symbol sets)"
