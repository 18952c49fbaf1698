"""Views drawn afresh in the loader (``views="fresh"``, keep_world corpora) equal the
pipeline's own projection (``projection.project_view``) of the placement they report,
keep every joint in the image, change each epoch, and the batch equals the samples."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import load_rig
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from mocap_pipeline.placement import Placement
from mocap_pipeline.projection import project_view
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard
from tests.helpers import copy_padded_frames

FILES = ("CMU/01/01_01_poses.npz", "KIT/3/turn_left01_poses.npz",
         "TotalCapture/s1/walking2_poses.npz")
SPEC = WindowSpec(81, 2, (4, 10, 20))


@pytest.fixture(scope="module", params=["parquet", "hdf5"])
def world_corpus(request, tmp_path_factory, demo_archive, model_dir):
    """A keep_world corpus of three demo files (two shards) in each format."""
    root = tmp_path_factory.mktemp(f"world-{request.param}")
    for rel in FILES:
        (root / "amass" / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / "amass" / rel).symlink_to(demo_archive / rel)
    (root / "cfg.yaml").write_text(
        f"input: amass\nbody_models: {model_dir}\noutput: corpus\nrig: h36m\n"
        f"views_per_sequence: 2\nkeep_world: true\nformat: {request.param}\n"
        "shard_frames: 400\nseed: 3\nfollow_symlinks_outside: true\n")
    run(load_config(root / "cfg.yaml"), workers=1, progress=False)
    return root / "corpus"


def windows(folder, **kw) -> PoseWindows:
    return PoseWindows(Corpus(folder, None, world=True), SPEC, seed=5, views="fresh", **kw)


def sample_indices(ds: PoseWindows) -> np.ndarray:
    """Some samples of every clip, its first and last centres among them (edge padding)."""
    edges = np.r_[ds._starts[:-1], ds._starts[1:] - 1]
    return np.unique(np.r_[np.random.default_rng(0).integers(0, len(ds), 60), edges])


def test_fresh_views_are_the_pipelines_projection(world_corpus):
    ds = windows(world_corpus, flip="none")
    ds.set_epoch(2)
    idx = sample_indices(ds)
    batch = ds.batch(idx)
    assert bool(batch["view_camera"].ge(0).all())
    rig = load_rig("h36m")
    clips = {}
    for k, i in enumerate(idx.tolist()):
        si, ci, centre = ds.locate(i)
        path = ds.corpus.shards[si].path
        clips.setdefault(path, read_shard(path)[0])
        clip = clips[path][int(ds.corpus.shards[si].clip_ids[ci])]
        camera = rig.cameras[int(batch["view_camera"][k])]
        n = clip.num_frames
        placement = Placement(camera, float(batch["view_yaw_rad"][k]),
                              batch["view_offset_m"][k].numpy(), 0, n)
        j3d, j2d = project_view(clip.joints_3d_world.astype(np.float64), placement)
        frames = copy_padded_frames([centre + o for o in range(-40, 41, 2)], n)
        cam3d, px = j3d[frames].astype(np.float32), j2d[frames].astype(np.float32)
        # the placement rule: every joint of every frame in front and inside the image
        assert (j3d[frames, :, 2] > 0.5).all()
        assert ((px >= 10) & (px <= [camera.width - 10, camera.height - 10])).all()
        w, h = np.float32(camera.width), np.float32(camera.height)
        norm = px / w * 2 - np.array([1, h / w], np.float32)
        keys = batch["keyframe_mask"][k].numpy()
        want_2d = np.where(keys[:, None, None], norm, 0)
        assert torch.equal(batch["pose_2d"][k], torch.from_numpy(want_2d))
        assert torch.equal(batch["root_3d"][k], torch.from_numpy(cam3d[:, 0]))
        assert torch.equal(batch["pose_3d"][k], torch.from_numpy(cam3d - cam3d[:, :1]))
        assert batch["camera"][k].tolist() == pytest.approx(
            [camera.fx, camera.fy, camera.cx, camera.cy, w, h])
    # drawn from the whole rig, anew each epoch
    assert len(set(batch["view_camera"].tolist())) >= 8
    ds.set_epoch(3)
    again = ds.batch(idx)
    assert (again["view_camera"] != batch["view_camera"]).float().mean() > 0.5


def test_fresh_batch_equals_samples(world_corpus):
    ds = windows(world_corpus, flip="random", train=True)
    ds.set_epoch(1)
    idx = sample_indices(ds)[::-3]  # unsorted, across both shards
    batch = ds.batch(idx)
    samples = [ds[int(i)] for i in idx]
    assert set(batch) == set(samples[0])
    for key, value in batch.items():
        assert torch.equal(value, torch.stack([s[key] for s in samples])), key
    assert 0 < int(batch["flipped"].sum()) < len(idx)


def test_unplaceable_windows_keep_their_stored_view(world_corpus):
    ds = windows(world_corpus, flip="always", train=False)
    ds.views.settings.margin_px = 1e4  # no camera can keep a joint 10,000 px from the border
    stored = PoseWindows(Corpus(world_corpus, None), SPEC, seed=5, flip="always", train=False)
    idx = sample_indices(ds)
    batch, want = ds.batch(idx), stored.batch(idx)
    assert bool((batch["view_camera"] == -1).all())
    for key, value in want.items():
        assert torch.equal(batch[key], value), key


def test_fresh_views_need_world_joints(parquet_corpus):
    with pytest.raises(ConfigError, match="keep_world"):
        Corpus(parquet_corpus[0], None, world=True)
    with pytest.raises(ConfigError, match="world=True"):
        PoseWindows(Corpus(parquet_corpus[0], None), SPEC, views="fresh")


def test_view_rule_corpora_get_root_depths_in_their_range(world_corpus, tmp_path):
    """A corpus placed by the 'view' rule (root anywhere, its depth in a range) gets fresh
    views by that rule: every frame's root depth in [min, max], every joint in view."""
    folder = tmp_path / "view-rule"
    shutil.copytree(world_corpus, folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["config"]["placement"].update(method="view", min_root_depth_m=3.5,
                                           max_root_depth_m=6.0)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    ds = windows(folder, flip="none")
    batch = ds.batch(sample_indices(ds))
    fresh = batch["view_camera"] >= 0
    assert fresh.float().mean() > 0.9
    depth = batch["root_3d"][fresh][..., 2]
    assert bool(((depth >= 3.5) & (depth <= 6.0)).all())
    rig = load_rig("h36m")
    for k in torch.nonzero(fresh).flatten()[:20].tolist():
        camera = rig.cameras[int(batch["view_camera"][k])]
        cam3d = (batch["pose_3d"][k] + batch["root_3d"][k][:, None]).numpy()
        assert camera.visible(cam3d, 10.0, 0.5).all()
    manifest["config"]["placement"]["method"] = "grid"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match="placement.method"):
        windows(folder)


def test_fresh_region_views_put_the_root_paths_centre_in_the_region():
    """The region rule turns a window about the middle of its root path's bounding box and
    puts that middle in the rig's region, the root within root_slack_m of it. Windows of
    a 2.3 m walk (20 frames) then 21 frames standing at its end, whose mean root position
    is 0.6 m from that middle, on a 0.5 m x 0.5 m region with 1 m of slack; checked on the
    placement applied by the pipeline's own ``apply_placement``."""
    from mocap_pipeline.cameras import Region, Rig
    from mocap_pipeline.config import PlacementConfig
    from mocap_pipeline.loader import FreshViews
    from mocap_pipeline.placement import apply_placement
    from tests.test_placement import walk

    h36m = load_rig("h36m")
    centre = h36m.region.centre_m[:2]
    small = Region(centre[0] + np.array([-0.25, 0.25]), centre[1] + np.array([-0.25, 0.25]))
    rig = Rig("small", h36m.cameras, small)
    windows = []
    for k in range(12):
        moving = walk(2.3, 20, heading_rad=0.5 * k, start=(k - 6.0, 3.0))
        windows.append(np.concatenate([moving, np.repeat(moving[-1:], 21, axis=0)]))
    world = np.stack(windows)                                     # (12, 41, 17, 3)
    settings = PlacementConfig(margin_px=10.0, near_m=0.5, root_slack_m=1.0, max_retries=16)
    views = FreshViews(rig, settings, root=0).draw(world, seed=1, epoch=0,
                                                  index=np.arange(12))
    assert views.fresh.sum() >= 10
    for k in np.flatnonzero(views.fresh):
        placement = Placement(rig.cameras[int(views.camera[k])], float(views.yaw_rad[k]),
                              views.offset_m[k], 0, 41)
        root = apply_placement(world[k], placement)[:, 0, :2]
        middle = (root.min(0) + root.max(0)) / 2
        assert small.contains(middle), (k, middle)
        assert np.all(root >= small.lo_m - 1.0 - 1e-9) and np.all(root <= small.hi_m + 1.0
                                                                     + 1e-9), k
        assert abs(root.mean(0) - middle).max() > 0.1   # the mean would be another pivot
