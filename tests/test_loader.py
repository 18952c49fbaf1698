"""Training windows: grid, edge padding, key-frames, normalisation, flips, sampling."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import Camera
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import (
    Corpus,
    PoseWindows,
    ShardMixSampler,
    WindowSpec,
    keyframe_mask,
    make_loader,
    window_indices,
)
from mocap_pipeline.shards import read_shard
from tests.helpers import copy_padded_frames


@pytest.fixture(scope="module", params=["parquet", "hdf5"])
def corpus_dir(request):
    return request.getfixturevalue(f"{request.param}_corpus")[0]


def all_clips(folder):
    corpus = Corpus(folder, splits=None)
    return corpus, [c for s in corpus.shards for c in read_shard(s.path)[0]]


def test_spec_matches_the_paper_token_counts():
    assert WindowSpec(351, 5, (5, 10, 20)).tokens == 71
    assert WindowSpec(81, 2, (4, 10, 20)).tokens == 41
    with pytest.raises(ConfigError, match="multiple of the output stride"):
        WindowSpec(81, 2, (5,))
    with pytest.raises(ConfigError, match="odd"):
        WindowSpec(80, 2)


def test_window_indices_and_keyframes_against_a_loop():
    spec = WindowSpec(25, 2, (4,))
    for centre, n in [(0, 50), (5, 50), (49, 50), (10, 3)]:
        grid, idx = window_indices(centre, n, spec)
        want = copy_padded_frames(list(range(centre - 12, centre + 13, 2)), n)
        for k, g in enumerate(range(centre - 12, centre + 13, 2)):
            assert grid[k] == g and idx[k] == want[k]
    mask = keyframe_mask(np.arange(-4, 9), 4, 1)
    assert [int(i) for i in np.arange(-4, 9)[mask]] == [-3, 1, 5]


def test_samples_match_the_shard_contents(corpus_dir):
    corpus, clips = all_clips(corpus_dir)
    spec = WindowSpec(81, 2, (4, 10, 20))
    ds = PoseWindows(corpus, spec, train=False)
    # evaluation centres are the output frames (multiples of s_out = 2)
    assert len(ds) == sum((c.num_frames + 1) // 2 for c in clips)
    assert len(PoseWindows(corpus, spec, train=True)) == sum(c.num_frames for c in clips)
    rng = np.random.default_rng(0)
    for i in rng.choice(len(ds), 25, replace=False):
        s = ds[int(i)]
        clip = clips[int(s["clip"])]
        cam = Camera.from_dict(clip.camera)
        grid, idx = window_indices(int(s["frame"]), clip.num_frames, spec)
        mask = s["keyframe_mask"].numpy()
        assert int(s["frame"]) % 2 == 0
        assert mask.tolist() == (grid % 4 == 0).tolist()  # eval: s_in 4, phase 0
        assert mask.any()
        want_2d = cam.normalize(clip.joints_2d[idx].astype(np.float64))
        got_2d = s["pose_2d"].numpy()
        np.testing.assert_allclose(got_2d[mask], want_2d[mask], atol=1e-5)
        assert not got_2d[~mask].any()
        j3d = clip.joints_3d_camera[idx]
        np.testing.assert_allclose(s["pose_3d"].numpy(), j3d - j3d[:, :1], atol=1e-6)
        np.testing.assert_allclose(s["root_3d"].numpy(), j3d[:, 0], atol=1e-6)
        assert s["pose_3d"].shape == (41, 17, 3)


def test_flip_mirrors_and_swaps_sides(corpus_dir):
    """Oracle: the joint names in the manifest. A flipped sample's left_X is the unflipped
    right_X mirrored (x negated), and the other way round; joints without a side (pelvis,
    spine, head) are mirrored in place."""
    names = json.loads((corpus_dir / "manifest.json").read_text())["joint_set"]["names"]
    index = {name: i for i, name in enumerate(names)}
    partner = {}
    for name, i in index.items():
        for side, other in (("left_", "right_"), ("right_", "left_")):
            if name.startswith(side):
                partner[i] = index[other + name[len(side):]]
    assert len(partner) == 12  # 6 joints per side in h36m17
    corpus = Corpus(corpus_dir)
    a = {k: v.numpy() for k, v in PoseWindows(corpus, train=False)[100].items()}
    b = {k: v.numpy() for k, v in PoseWindows(corpus, train=False, flip="always")[100].items()}
    mirror_3d, mirror_2d = np.array([-1.0, 1.0, 1.0]), np.array([-1.0, 1.0])
    keys = a["keyframe_mask"]
    for j in range(len(names)):
        source = partner.get(j, j)
        np.testing.assert_allclose(b["pose_3d"][:, j], a["pose_3d"][:, source] * mirror_3d,
                                   atol=1e-6, err_msg=names[j])
        np.testing.assert_allclose(b["pose_2d"][keys][:, j],
                                   a["pose_2d"][keys][:, source] * mirror_2d,
                                   atol=1e-6, err_msg=names[j])
    np.testing.assert_allclose(b["root_3d"], a["root_3d"] * mirror_3d, atol=1e-6)
    assert bool(b["flipped"]) and not bool(a["flipped"])


@pytest.mark.parametrize("spec", [WindowSpec(81, 2, (4, 10, 20)), WindowSpec(351, 5, (5, 10, 20)),
                                  WindowSpec(25, 1, (1, 3))])
@pytest.mark.parametrize("train", [True, False])
def test_every_sample_has_key_frames_on_its_grid(corpus_dir, spec, train):
    """Key-frames must fall on the output grid, or a sample carries no 2D input at all."""
    ds = PoseWindows(Corpus(corpus_dir), spec, train=train, seed=5)
    step = max(1, len(ds) // 300)
    for i in range(0, len(ds), step):
        s = ds[i]
        mask = s["keyframe_mask"]
        assert mask.any(), (i, int(s["frame"]), int(s["in_stride"]))
        # key-frames are exactly every s_in / s_out grid slots
        slots = torch.nonzero(mask)[:, 0]
        if len(slots) > 1:
            assert set(torch.diff(slots).tolist()) == {int(s["in_stride"]) // spec.out_stride}


def test_training_randomness_is_seeded(corpus_dir):
    corpus = Corpus(corpus_dir)
    ds = PoseWindows(corpus, train=True, flip="random", seed=3)
    strides = {int(ds[i]["in_stride"]) for i in range(0, len(ds), 37)}
    assert strides == {4, 10, 20}
    first = [ds[i]["keyframe_mask"].numpy() for i in range(10)]
    again = [ds[i]["keyframe_mask"].numpy() for i in range(10)]
    assert all((x == y).all() for x, y in zip(first, again, strict=True))
    ds.set_epoch(1)
    other = [ds[i]["keyframe_mask"].numpy() for i in range(10)]
    assert any((x != y).any() for x, y in zip(first, other, strict=True))


def test_sampler_visits_every_sample_once(corpus_dir):
    ds = PoseWindows(Corpus(corpus_dir, splits=("train", "val")), centre_stride=3)
    sampler = ShardMixSampler(ds, shards_at_once=2, seed=1)
    order = list(sampler)
    assert sorted(order) == list(range(len(ds)))
    sampler.set_epoch(1)
    assert list(sampler) != order


def test_splits_filter_clips(corpus_dir):
    total = Corpus(corpus_dir, splits=None).num_clips
    parts = sum(Corpus(corpus_dir, splits=s).num_clips for s in ("train", "val", "test"))
    assert parts == total and Corpus(corpus_dir, splits="val").num_clips > 0


@pytest.mark.parametrize("workers", [0, 2])
def test_dataloader_batches(corpus_dir, workers):
    loader = make_loader(corpus_dir, "train", WindowSpec(27, 1, (1, 3)), batch_size=64,
                         num_workers=workers, centre_stride=5)
    batch = next(iter(loader))
    assert batch["pose_2d"].shape == (64, 27, 17, 2)
    assert batch["pose_3d"].dtype == torch.float32 and batch["keyframe_mask"].dtype == torch.bool
    assert torch.isfinite(batch["pose_3d"]).all()
    assert (batch["pose_3d"][:, :, 0] == 0).all()  # root-relative


def test_missing_corpus_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="no manifest.json"):
        Corpus(tmp_path)


def test_stream_gives_each_worker_its_own_shards(corpus_dir, monkeypatch):
    import types

    import mocap_pipeline.loader.samplers as loader_mod
    from mocap_pipeline.loader import ShardStream

    corpus = Corpus(corpus_dir, splits=None, cache_shards=1)
    ds = PoseWindows(corpus, WindowSpec(9, 1, (1,)), centre_stride=4)
    sampler = ShardMixSampler(ds, shards_at_once=1, seed=2)
    groups = [set(np.asarray(g).tolist()) for g in sampler.groups()]
    assert len(groups) == len(corpus.shards) >= 2
    # in a worker: only the samples of its own groups (g mod workers == id)
    for worker in (0, 1):
        info = types.SimpleNamespace(id=worker, num_workers=2)
        monkeypatch.setattr(loader_mod, "get_worker_info", lambda info=info: info)
        got = {(int(s["clip"]), int(s["frame"])) for s in ShardStream(ds, sampler)}
        want = set()
        for g in groups[worker::2]:
            for i in g:
                si, ci, centre = ds.locate(i)
                want.add((int(ds._clip_base[si] + ci), centre))
        assert got == want
    monkeypatch.undo()
    # through a real DataLoader with two workers: every sample exactly once
    loader = torch.utils.data.DataLoader(ShardStream(ds, sampler), batch_size=16,
                                         num_workers=2)
    seen = [(c, f) for b in loader
            for c, f in zip(b["clip"].tolist(), b["frame"].tolist(), strict=True)]
    assert len(seen) == len(set(seen)) == len(ds)


def test_loader_reads_only_its_columns(corpus_dir):
    from mocap_pipeline.shards import read_shard_data

    corpus = Corpus(corpus_dir)
    path = corpus.shards[0].path
    part = read_shard_data(path, only=["joints_2d", "camera_fx"])
    full = read_shard_data(path)
    assert set(part.frames) == {"joints_2d"} and set(part.columns) == {"camera_fx"}
    np.testing.assert_array_equal(part.frames["joints_2d"], full.frames["joints_2d"])
    np.testing.assert_array_equal(part.columns["camera_fx"], full.columns["camera_fx"])


def test_shard_arrays_reads_only_what_samples_need(corpus_dir, monkeypatch):
    """Oracle: a sample is built from the 2D joints, the camera-frame 3D joints and six camera
    numbers (fx, fy, cx, cy, width, height); the test records what the shard reader hands the
    loader, so reading ids, world joints or any other column shows up."""
    import mocap_pipeline.loader.corpus as loader_mod

    corpus = Corpus(corpus_dir)
    real_reader = loader_mod.read_shard_data
    reads = []

    def recording_reader(path, *args, **kwargs):
        data = real_reader(path, *args, **kwargs)
        reads.append((set(data.frames), set(data.columns)))
        return data

    monkeypatch.setattr(loader_mod, "read_shard_data", recording_reader)
    corpus.shard_arrays(0)
    camera = {f"camera_{k}" for k in ("fx", "fy", "cx", "cy", "width", "height")}
    assert reads == [({"joints_2d", "joints_3d_camera"}, camera)]
