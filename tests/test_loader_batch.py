"""The batched path (PoseWindows.batch, __getitems__, make_loader) equals the per-sample
path (ds[i], the reference) sample for sample."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocap_pipeline.loader import Corpus, PoseWindows, ShardPoolSampler, WindowSpec, make_loader
from mocap_pipeline.loader.samplers import spread_order


@pytest.fixture(scope="module", params=["parquet", "hdf5"])
def corpus(request):
    return Corpus(request.getfixturevalue(f"{request.param}_corpus")[0], splits=None,
                  cache_shards=2)


def assert_same(batch, samples):
    assert set(batch) == set(samples[0])
    for key, value in batch.items():
        want = torch.stack([s[key] for s in samples])
        assert value.dtype == want.dtype and value.shape == want.shape, key
        assert torch.equal(value, want), key


SPECS = [WindowSpec(81, 2, (4, 10, 20)), WindowSpec(351, 5, (5, 10, 20), eval_stride=10),
         WindowSpec(25, 1, (1, 3))]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"N{s.frames}")
@pytest.mark.parametrize("train", [True, False])
@pytest.mark.parametrize("flip", ["none", "random", "always"])
def test_batch_equals_samples(corpus, spec, train, flip):
    ds = PoseWindows(corpus, spec, train=train, flip=flip, seed=11)
    ds.set_epoch(3)
    rng = np.random.default_rng(0)
    # unsorted, across every shard, with repeats; plus each clip's first and last centres
    # (edge padding at both ends: N = 351 is longer than some clips)
    edges = np.r_[ds._starts[:-1], ds._starts[1:] - 1]
    idx = np.r_[rng.integers(0, len(ds), 200), edges]
    batch = ds.batch(idx)
    assert_same(batch, [ds[int(i)] for i in idx])
    assert_same(ds.batch(np.sort(idx)), [ds[int(i)] for i in np.sort(idx)])
    if flip == "random":
        assert 0 < int(batch["flipped"].sum()) < len(idx)
    frames = batch["frame"].numpy()
    lengths = ds._e_len[np.searchsorted(ds._starts, idx, side="right") - 1]
    assert (frames - spec.frames // 2 < 0).any() and (frames + spec.frames // 2 >= lengths).any()


def test_getitems_is_the_batch_as_samples(corpus):
    ds = PoseWindows(corpus, WindowSpec(27, 1, (1, 3)), flip="random", seed=2)
    idx = [5, 900, 3, len(ds) - 1]
    got = ds.__getitems__(idx)
    for g, i in zip(got, idx, strict=True):
        want = ds[i]
        assert all(torch.equal(g[k], want[k]) for k in want)


def test_batch_rejects_indices_out_of_range(corpus):
    ds = PoseWindows(corpus)
    with pytest.raises(IndexError):
        ds.batch([0, len(ds)])


@pytest.mark.parametrize("workers", [0, 2])
@pytest.mark.parametrize("train", [True, False])
def test_loader_batches_are_the_reference_samples(corpus, workers, train):
    """Every batch of make_loader is the per-sample reference of the samples it names, and
    an epoch serves every sample once."""
    spec = WindowSpec(27, 1, (1, 3))
    loader = make_loader(corpus.folder, None, spec, batch_size=100, train=train,
                         flip="random", num_workers=workers, seed=4, centre_stride=3)
    ref = PoseWindows(Corpus(corpus.folder, None), spec, train=train, flip="random", seed=4,
                      centre_stride=3)
    key = {(int(c), int(f)): i for i in range(len(ref))
           for c, f in [(ref._e_clip[np.searchsorted(ref._starts, i, side="right") - 1],
                         ref.locate(i)[2])]}
    seen = []
    for batch in loader:
        idx = [key[(int(c), int(f))] for c, f in zip(batch["clip"], batch["frame"],
                                                      strict=True)]
        if len(seen) < 300:
            assert_same(batch, [ref[i] for i in idx])
        seen += idx
    assert sorted(seen) == list(range(len(ref)))


def test_spread_order_spaces_each_group_evenly():
    rng = np.random.default_rng(3)
    # equal groups: every block of `groups` consecutive items holds each group once
    groups, size = 7, 5
    group = np.repeat(np.arange(groups), size)
    order = spread_order(np.arange(len(group)), group, rng)
    assert sorted(order.tolist()) == list(range(len(group)))
    for block in range(size):
        assert sorted(group[order[block * groups:(block + 1) * groups]]) == list(range(groups))
    # unequal groups: every prefix holds each group in proportion, to within 2 items
    group = np.repeat(np.arange(4), [1, 3, 10, 30])
    order = spread_order(np.arange(len(group)), group, rng)
    for t in range(1, len(group) + 1):
        for g, m in enumerate([1, 3, 10, 30]):
            count = sum(1 for i in order[:t] if group[i] == g)
            assert abs(count - t * m / len(group)) <= 2, (t, g)


@pytest.mark.parametrize("spread", [True, False])
def test_pool_sampler_serves_every_sample_once(corpus, spread):
    ds = PoseWindows(corpus, WindowSpec(27, 1, (1, 3)), centre_stride=2)
    sampler = ShardPoolSampler(ds, 64, pool_shards=2, seed=1, spread=spread)
    batches = list(sampler.batches())
    assert sorted(np.concatenate(batches).tolist()) == list(range(len(ds)))
    assert all(len(b) == 64 for b in batches[:-1])


def test_prepared_shards_stay_within_the_cache_size(corpus):
    """Batches keep one prepared copy per cached shard and none of the raw arrays."""
    ds = PoseWindows(Corpus(corpus.folder, None, cache_shards=2), flip="random")
    for a in range(0, len(ds), 997):
        ds.batch(np.arange(a, min(a + 512, len(ds))))
    assert len(ds.corpus.shards) > 2
    assert len(ds._prepared._items) == 2 and not ds.corpus._cache


def test_batches_built_in_shared_memory_are_the_same(corpus):
    """DataLoader workers build batches straight into shared memory (no copy when they
    hand them over); the values are those of an ordinary batch."""
    ds = PoseWindows(corpus, WindowSpec(27, 1, (1, 3)), flip="random", seed=2)
    idx = np.arange(0, len(ds), 37)
    plain = ds.batch(idx)
    ds.shared_outputs = True
    shared = ds.batch(idx)
    assert shared["pose_3d"].is_shared() and not plain["pose_3d"].is_shared()
    assert all(torch.equal(shared[k], plain[k]) for k in plain)
