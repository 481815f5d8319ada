"""A process-wide cache of built CasADi problems.

Building a robot's path NLP takes about 0.12 s and the NBV shapes of a
five-robot team about 0.3 s, against about 3 s for a 5 s ``paper-multi``
episode: a Monte Carlo worker, a pytest run or a bench that runs episode
after episode rebuilt identical problems every time. The built problems are
stateless (every warm start and counter lives in the optimiser instance that
uses them, and IPOPT starts from the arguments of each call), so every robot
and every later episode of a process can share them. Sharing does not change
results: an episode's metrics digest is the same with the cache cold or warm
(``tests/test_build_cache.py``) and the same as before the cache existed
(the bench's reference digests, ``tests/test_bench.py``).

Keys must hold everything the build reads, including the environment that
:mod:`jet_mj.codegen` consults (:func:`jet_mj.codegen.settings`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

import numpy as np

__all__ = ["BuildCache", "array_key"]

T = TypeVar("T")


def array_key(*arrays: np.ndarray) -> tuple:
    """A hashable, exact key for arrays: dtype, shape and bytes of each."""
    out: list = []
    for a in arrays:
        a = np.ascontiguousarray(a)
        out += [a.dtype.str, a.shape, a.tobytes()]
    return tuple(out)


class BuildCache(Generic[T]):
    """At most ``size`` built objects, least recently used evicted first.

    Parameters
    ----------
    size : how many built problems to keep (each holds a few MB).
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"size: must be at least 1, got {size}")
        self.size = size
        self.hits = 0
        self.builds = 0
        self._items: OrderedDict[Hashable, T] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object built for ``key``, built by ``build()`` if not kept."""
        if key in self._items:
            self._items.move_to_end(key)
            self.hits += 1
            return self._items[key]
        value = build()
        self.builds += 1
        self._items[key] = value
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        """Forget every built object (the counters stay)."""
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
