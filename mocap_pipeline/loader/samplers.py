"""Orders over a corpus: shard groups, a pool of open shards, per-worker streams."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import IterableDataset, Sampler, get_worker_info

from ..errors import ConfigError
from .dataset import PoseWindows


class ShardMixSampler(Sampler[int]):
    """Every sample once per epoch, in random order, visiting ``shards_at_once`` shards at a
    time so a corpus larger than memory streams through the shard cache."""

    def __init__(self, dataset: PoseWindows, shards_at_once: int = 4, seed: int = 0,
                 shuffle: bool = True) -> None:
        self.dataset, self.k, self.seed, self.shuffle = dataset, shards_at_once, seed, shuffle
        self.epoch = 0
        starts = dataset._starts
        by_shard: dict[int, list[tuple[int, int]]] = {}
        for k, (si, _) in enumerate(dataset._where):
            by_shard.setdefault(si, []).append((int(starts[k]), int(starts[k + 1])))
        self._ranges = [by_shard[s] for s in sorted(by_shard)]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.dataset)

    def groups(self) -> Iterator[np.ndarray]:
        """The epoch's sample indices, one array per group of ``shards_at_once`` shards."""
        rng = np.random.default_rng((self.seed, self.epoch))
        order = rng.permutation(len(self._ranges)) if self.shuffle else \
            np.arange(len(self._ranges))
        for g in range(0, len(order), self.k):
            idx = np.concatenate([np.arange(a, b) for s in order[g:g + self.k]
                                  for a, b in self._ranges[s]])
            yield rng.permutation(idx) if self.shuffle else idx

    def __iter__(self) -> Iterator[int]:
        for group in self.groups():
            yield from group.tolist()


class ShardPoolSampler(Sampler[list[int]]):
    """Batches of sample indices (a batch sampler): every sample once per epoch, drawn
    across a pool of ``pool_shards`` open shards.

    Shards enter the pool in a random order; each batch takes its samples from the pool's
    shards in proportion to what each has left (a uniformly random interleaving of the
    pool's remaining samples), and a shard that runs out is replaced by the next one. So
    at most ``pool_shards`` shards are needed at a time (the Corpus must cache that many:
    memory is bounded by ``pool_shards`` shards per process). Each batch's indices are
    sorted (shard-major), which ``PoseWindows.batch`` gathers fastest. shuffle=False: the
    samples in order, in consecutive batches.

    spread (default): each shard's samples are served in an order where every source
    sequence's samples are evenly spaced (``spread_order``), so the part of a shard one
    batch takes holds as many different sequences as it can; else a plain permutation.
    """

    def __init__(self, dataset: PoseWindows, batch_size: int = 512, pool_shards: int = 32,
                 seed: int = 0, shuffle: bool = True, drop_last: bool = False,
                 spread: bool = True) -> None:
        if pool_shards < 1 or batch_size < 1:
            raise ConfigError("pool_shards and batch_size must be positive")
        if dataset.corpus.cache_shards < pool_shards:
            raise ConfigError(f"pool_shards={pool_shards} needs a Corpus with cache_shards >= "
                              f"{pool_shards} (has {dataset.corpus.cache_shards})")
        self.dataset, self.batch_size, self.pool = dataset, batch_size, pool_shards
        self.seed, self.shuffle, self.drop_last, self.epoch = seed, shuffle, drop_last, 0
        self.spread = spread
        self._ranges = ShardMixSampler(dataset, 1, seed, shuffle)._ranges
        sources = np.concatenate([s.sources for s in dataset.corpus.shards]) \
            if dataset.corpus.shards else np.zeros(0, object)
        self._entry_source = np.unique(sources, return_inverse=True)[1].reshape(-1)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        n = len(self.dataset)
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)

    def __iter__(self) -> Iterator[list[int]]:
        for batch in self.batches():
            yield batch.tolist()

    def batches(self, worker: int = 0, workers: int = 1) -> Iterator[np.ndarray]:
        """The epoch's batches (sorted index arrays); with ``workers``, worker ``worker``'s
        share: the shards order[worker::workers], with a pool of its own."""
        rng = np.random.default_rng((self.seed, self.epoch))
        order = rng.permutation(len(self._ranges)) if self.shuffle else \
            np.arange(len(self._ranges))
        rng = np.random.default_rng((self.seed, self.epoch, worker))
        queue = [np.concatenate([np.arange(a, b) for a, b in self._ranges[s]])
                 for s in order[worker::workers]]
        if not self.shuffle:
            flat = np.concatenate(queue) if queue else np.zeros(0, np.int64)
            for a in range(0, len(flat), self.batch_size):
                if not self.drop_last or a + self.batch_size <= len(flat):
                    yield flat[a:a + self.batch_size]
            return
        pool: list[np.ndarray] = []
        nxt, pending = 0, []
        while True:
            while len(pool) < self.pool and nxt < len(queue):
                pool.append(self._shard_order(queue[nxt], rng))
                nxt += 1
            if not pool:
                break
            left = np.array([len(p) for p in pool], dtype=np.int64)
            want = min(self.batch_size - sum(len(x) for x in pending), int(left.sum()))
            take = rng.multivariate_hypergeometric(left, want)
            for k in range(len(pool)):
                pending.append(pool[k][:take[k]])
                pool[k] = pool[k][take[k]:]
            pool = [p for p in pool if len(p)]
            if sum(len(x) for x in pending) == self.batch_size:
                yield np.sort(np.concatenate(pending))
                pending = []
        if pending and not self.drop_last:
            rest = np.concatenate(pending)
            if len(rest):
                yield np.sort(rest)


    def _shard_order(self, indices: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if not self.spread:
            return rng.permutation(indices)
        entry = np.searchsorted(self.dataset._starts, indices, side="right") - 1
        return spread_order(indices, self._entry_source[entry], rng)


def spread_order(items: np.ndarray, group: np.ndarray, rng: np.random.Generator
                 ) -> np.ndarray:
    """A random order of ``items`` (n,) in which the items of each group (``group`` (n,)
    ids) are evenly spaced: the k-th of a group's m items sits near position
    ``(k + u) / m`` of the order (u random per group, the items of a group in random
    order), so any stretch of the order holds groups in proportion to their sizes."""
    shuffled = rng.permutation(len(items))
    items, group = items[shuffled], group[shuffled]
    by = np.argsort(group, kind="stable")
    cuts = np.flatnonzero(np.diff(group[by])) + 1
    starts = np.r_[0, cuts]
    sizes = np.diff(np.r_[starts, len(items)])
    rank = np.arange(len(items)) - np.repeat(starts, sizes)
    key = np.empty(len(items))
    key[by] = (rank + np.repeat(rng.random(len(starts)), sizes)) / np.repeat(sizes, sizes)
    return items[np.argsort(key, kind="stable")]


class ShardStream(IterableDataset):
    """The samples of a sampler's epoch as a stream in which each DataLoader worker takes
    shards of its own, so a worker reads only its shards and holds only their cache.

    With a ShardMixSampler, group g goes to worker g mod workers and the stream yields
    single samples (batch them with the DataLoader's ``batch_size``), or whole batches of
    ``batch_size`` when that is given here. With a ShardPoolSampler, each worker runs a
    pool over its share of the shards and the stream yields whole batches
    (``PoseWindows.batch``): use ``DataLoader(stream, batch_size=None)``.
    """

    def __init__(self, dataset: PoseWindows, sampler: ShardMixSampler | ShardPoolSampler,
                 batch_size: int | None = None) -> None:
        self.dataset, self.sampler, self.batch_size = dataset, sampler, batch_size

    def __len__(self) -> int:
        if isinstance(self.sampler, ShardPoolSampler):
            return len(self.sampler)
        return len(self.dataset) if self.batch_size is None else \
            -(-len(self.dataset) // self.batch_size)

    def set_epoch(self, epoch: int) -> None:
        self.dataset.set_epoch(epoch)
        self.sampler.set_epoch(epoch)

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        worker, workers = (0, 1) if info is None else (info.id, info.num_workers)
        self.dataset.shared_outputs = info is not None
        if isinstance(self.sampler, ShardPoolSampler):
            for batch in self.sampler.batches(worker, workers):
                yield self.dataset.batch(batch)
            return
        for g, group in enumerate(self.sampler.groups()):
            if g % workers == worker:
                if self.batch_size is None:
                    for i in group:
                        yield self.dataset[int(i)]
                else:
                    for a in range(0, len(group), self.batch_size):
                        yield self.dataset.batch(np.sort(group[a:a + self.batch_size]))


def _passthrough(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return batch
