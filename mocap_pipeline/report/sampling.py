"""Fixed-size summaries of a stream of frames, so the report's memory does not grow with a
corpus's frames: a uniform sample of per-frame values with their exact extremes, and a
uniform sample of items (e.g. sequences' root paths).

Both draw a random key per element (seeded: the same stream gives the same sample) and
keep the elements with the smallest keys (bottom-k sampling: every subset of k elements
is equally likely), handed back in stream order. A stream no longer than the sample is
kept whole, so every number made from it is exact.
"""

from __future__ import annotations

import heapq
from typing import Any

import numpy as np

#: per-frame rows the report keeps by default (``collect``'s ``sample_frames``): its
#: percentiles of a larger corpus are those of this many frames drawn uniformly, within
#: about 1 / sqrt(200,000) = 0.2 % of rank
SAMPLE_FRAMES = 200_000


class FrameSample:
    """At most `size` rows of per-frame values (C columns) drawn uniformly from every row
    added, and every column's exact minimum and maximum over all rows.

    The rows whose keys may still be among the `size` smallest wait in a buffer of at
    most twice that; a full buffer is cut back to the `size` smallest, whose largest key
    then bars every later row above it (each row is copied a bounded number of times).

    Parameters
    ----------
    columns : int, C values per frame
    size : int, rows kept at most (at least 1)
    seed : int, the keys' seed
    """

    def __init__(self, columns: int, size: int, seed: int = 0) -> None:
        if size < 1:
            raise ValueError(f"a frame sample keeps at least 1 frame, not {size}")
        self.size, self.count, self._used = int(size), 0, 0
        self._rng = np.random.default_rng(seed)
        self._bar = np.inf                    # keys at or above it can no longer enter
        self._keys = np.zeros(0)
        self._order = np.zeros(0, dtype=np.int64)
        self._rows = np.zeros((0, columns))
        self.lo = np.full(columns, np.inf)
        self.hi = np.full(columns, -np.inf)

    def add(self, rows: np.ndarray) -> None:
        """Add the rows (m, C) of a batch of frames (copied: `rows` is not kept)."""
        rows = np.asarray(rows, dtype=np.float64)
        if not len(rows):
            return
        self.lo = np.minimum(self.lo, rows.min(axis=0))
        self.hi = np.maximum(self.hi, rows.max(axis=0))
        keys = self._rng.random(len(rows))
        order = np.arange(self.count, self.count + len(rows))
        self.count += len(rows)
        take = keys < self._bar
        keys, order, rows = keys[take], order[take], rows[take]
        start = 0
        while start < len(keys):
            if self._used == len(self._keys):
                self._make_room()
            n = min(len(keys) - start, len(self._keys) - self._used)
            end = self._used + n
            self._keys[self._used:end] = keys[start:start + n]
            self._order[self._used:end] = order[start:start + n]
            self._rows[self._used:end] = rows[start:start + n]
            self._used, start = end, start + n

    def _make_room(self) -> None:
        """Room for more rows in a full buffer: grow it (doubling, to twice `size` at
        most), or cut it back to the `size` smallest keys and raise the bar to the
        largest of them."""
        room = len(self._keys)
        if room < 2 * self.size:
            grown = min(2 * self.size, max(1024, 2 * room))
            self._keys = np.resize(self._keys, grown)
            self._order = np.resize(self._order, grown)
            self._rows = np.resize(self._rows, (grown, self._rows.shape[1]))
            return
        keep = np.argpartition(self._keys, self.size - 1)[:self.size]
        self._keys[:self.size] = self._keys[keep]
        self._order[:self.size] = self._order[keep]
        self._rows[:self.size] = self._rows[keep]
        self._used = self.size
        self._bar = float(self._keys[:self.size].max())

    @property
    def values(self) -> np.ndarray:
        """(S, C) float64 the sampled rows in the order they were added (S <= size)."""
        keys, order = self._keys[:self._used], self._order[:self._used]
        keep = np.arange(self._used)
        if self._used > self.size:
            keep = np.argpartition(keys, self.size - 1)[:self.size]
        return self._rows[keep[np.argsort(order[keep], kind="stable")]]


class ItemSample:
    """At most `size` items drawn uniformly from every item added, in the order added.

    Parameters
    ----------
    size : int, items kept at most
    seed : int, the keys' seed
    """

    def __init__(self, size: int, seed: int = 0) -> None:
        self.size, self.count = int(size), 0
        self._rng = np.random.default_rng(seed)
        self._heap: list[tuple[float, int, Any]] = []   # (-key, order, item): largest on top

    def add(self, item: Any) -> None:
        """Offer one item (kept by reference when sampled)."""
        key = float(self._rng.random())
        entry = (-key, self.count, item)
        self.count += 1
        if len(self._heap) < self.size:
            heapq.heappush(self._heap, entry)
        elif self._heap and -self._heap[0][0] > key:
            heapq.heapreplace(self._heap, entry)

    @property
    def items(self) -> list[Any]:
        """The sampled items in the order they were added."""
        return [item for _, _, item in sorted(self._heap, key=lambda e: e[1])]
