"""Views drawn afresh in the loader (``PoseWindows(views="fresh")``, corpora with world
joints): a batch equals the per-window reference views of the same windows read from the
shard files (both rules, flips, training and evaluation), equals its samples one by one,
changes with the pass, reads nothing but the world joints, and flags the windows no
candidate places."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import load_rig, mirror_points
from mocap_pipeline.cameras.depth import rig_depth_range
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec, window_indices
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread")

FILES = ("CMU/01/01_01_poses.npz", "KIT/3/turn_left01_poses.npz",
         "TotalCapture/s1/walking2_poses.npz")
SPEC = WindowSpec(81, 2, (4, 10, 20))
H36M = load_rig("h36m")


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


def sample_indices(ds: PoseWindows, count: int = 40) -> np.ndarray:
    """Some samples of every clip, its first and last centres among them (edge padding)."""
    edges = np.r_[ds._starts[:-1], ds._starts[1:] - 1]
    return np.unique(np.r_[np.random.default_rng(0).integers(0, len(ds), count), edges])


def world_windows(ds: PoseWindows, idx: np.ndarray) -> np.ndarray:
    """(B, M, J, 3) float64 world joints of samples idx, read from the shard files with
    the loader's grid and edge padding (``window_indices``)."""
    clips, out = {}, []
    for i in idx.tolist():
        si, ci, centre = ds.locate(i)
        path = ds.corpus.shards[si].path
        clips.setdefault(path, read_shard(path)[0])
        clip = clips[path][int(ds.corpus.shards[si].clip_ids[ci])]
        _, frames = window_indices(centre, clip.num_frames, ds.spec)
        out.append(clip.joints_3d_world[frames].astype(np.float64))
    return np.stack(out)


@pytest.mark.parametrize("rule", ["in_view", "authors"])
@pytest.mark.parametrize("train", [True, False])
def test_fresh_windows_are_the_reference_views(world_corpus, rule, train):
    """Every window of a batch (float64 views, then float32 as the loader returns them)
    equals the reference rule's view of the same world joints (``view_rules``, one window
    at a time, through the pipeline's placement and projection): the drawn camera's
    intrinsics, root-relative camera-frame joints, root, normalised 2D at key-frames and 0
    elsewhere; a flipped window is, for the in_view rule, the mirror image of its view,
    for the authors rule the view of the world window mirrored, through the same camera."""
    ds = windows(world_corpus, flip="random", train=train, view_rule=rule,
                 view_dtype=torch.float64)
    ds.set_epoch(3)
    idx = sample_indices(ds)[::-1]                      # unsorted: across both shards
    batch = ds.batch(idx)
    flip = batch["flipped"].numpy()
    assert 0 < flip.sum() < len(idx)
    world = world_windows(ds, idx)
    perm = ds.corpus.flip_perm
    mirrored = flip if rule == "authors" else None
    refs = ds.views.draw_reference(world, ds.seed, 3, idx, mirrored, perm)
    for k, ref in enumerate(refs):
        j3d, p2d = ref.joints_3d_camera, ref.pose_2d
        if rule == "in_view" and flip[k]:
            j3d, p2d = mirror_points(j3d, perm), mirror_points(p2d, perm)
        keys = batch["keyframe_mask"][k].numpy()
        camera = H36M.cameras[ref.camera]
        assert int(batch["view_camera"][k]) == ref.camera
        assert bool(batch["view_unplaced"][k]) == (not ref.placed)
        assert batch["camera"][k].tolist() == pytest.approx(
            [camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height])
        np.testing.assert_allclose(batch["root_3d"][k], j3d[:, 0], atol=1e-6)
        np.testing.assert_allclose(batch["pose_3d"][k], j3d - j3d[:, :1], atol=1e-6)
        np.testing.assert_allclose(batch["pose_2d"][k], np.where(keys[:, None, None], p2d, 0),
                                   atol=1e-6)
        assert float(batch["view_root_depth_m"][k]) == pytest.approx(j3d[20, 0, 2], abs=1e-6)
    single = windows(world_corpus, flip="random", train=train, view_rule=rule)
    single.set_epoch(3)
    fast = single.batch(idx)                            # the default: float32 views
    same = fast["view_camera"] == batch["view_camera"]
    assert float(same.float().mean()) > 0.95
    for key in ("pose_3d", "root_3d", "pose_2d"):
        np.testing.assert_allclose(fast[key][same], batch[key][same], atol=2e-5, rtol=2e-5)


@pytest.mark.parametrize("rule", ["in_view", "authors"])
def test_fresh_batch_equals_samples(world_corpus, rule):
    ds = windows(world_corpus, flip="random", train=True, view_rule=rule)
    ds.set_epoch(1)
    idx = sample_indices(ds)[::-3]  # unsorted, across both shards
    batch = ds.batch(idx)
    samples = [ds[int(i)] for i in idx]
    assert set(batch) == set(samples[0])
    for key, value in batch.items():
        assert torch.equal(value, torch.stack([s[key] for s in samples])), key
    assert 0 < int(batch["flipped"].sum()) < len(idx)


def test_views_are_drawn_anew_each_pass_and_seeded(world_corpus):
    """Another pass, other views; the same (seed, pass, window), the same views in another
    dataset; another seed, others."""
    ds = windows(world_corpus)
    idx = sample_indices(ds)
    ds.set_epoch(2)
    first = ds.batch(idx)
    assert len(set(first["view_camera"].tolist())) >= 8       # the whole rig
    ds.set_epoch(3)
    assert (ds.batch(idx)["view_camera"] != first["view_camera"]).float().mean() > 0.5
    other = windows(world_corpus)
    other.set_epoch(2)
    assert torch.equal(other.batch(idx)["pose_2d"], first["pose_2d"])
    reseeded = PoseWindows(Corpus(world_corpus, None, world=True), SPEC, seed=6,
                           views="fresh")
    reseeded.set_epoch(2)
    assert (reseeded.batch(idx)["view_camera"] != first["view_camera"]).any()


@pytest.mark.parametrize("rule", ["in_view", "authors"])
def test_fresh_views_read_nothing_but_the_world_joints(world_corpus, rule, monkeypatch):
    """With the corpus's arrays cut down to what a world corpus holds (the clips' frame
    offsets and world joints: no stored 2D, camera-frame joints or cameras), batches are
    the same."""
    ds = windows(world_corpus, flip="random", view_rule=rule)
    idx = sample_indices(ds)
    want = ds.batch(idx)
    ds = windows(world_corpus, flip="random", view_rule=rule)
    full = ds.corpus.shard_arrays

    def world_only(index, keep=True):
        arrays = full(index, keep)
        return {"offsets": arrays["offsets"], "joints_3d_world": arrays["joints_3d_world"]}

    monkeypatch.setattr(ds.corpus, "shard_arrays", world_only)
    got = ds.batch(idx)
    for key, value in want.items():
        assert torch.equal(got[key], value), key


def test_unplaceable_windows_are_flagged_and_get_the_fallback(world_corpus):
    """A root depth range of 5 cm fits hardly any window: those are flagged, keep a view
    of the rig (finite, not the stored one) and their root depths leave the range."""
    ds = windows(world_corpus, flip="none", train=False, view_root_depth_m=(4.0, 4.05))
    stored = PoseWindows(Corpus(world_corpus, None), SPEC, seed=5, train=False)
    idx = sample_indices(ds)
    batch = ds.batch(idx)
    unplaced = batch["view_unplaced"]
    assert float(unplaced.float().mean()) > 0.8
    depth = batch["root_3d"][unplaced][..., 2]
    assert bool(((depth < 4.0) | (depth > 4.05)).any(1).all())
    assert bool(torch.isfinite(batch["pose_2d"]).all())
    assert not torch.equal(batch["pose_3d"], stored.batch(idx)["pose_3d"])


def test_fresh_views_need_world_joints(parquet_corpus):
    with pytest.raises(ConfigError, match="keep_world"):
        Corpus(parquet_corpus[0], None, world=True)
    with pytest.raises(ConfigError, match="world=True"):
        PoseWindows(Corpus(parquet_corpus[0], None), SPEC, views="fresh")
    with pytest.raises(ConfigError, match="view_rule"):
        PoseWindows(Corpus(parquet_corpus[0], None), SPEC, view_rule="nearest")


def test_root_depths_keep_the_range_the_rigs_own_by_default(world_corpus, tmp_path):
    """A corpus placed by the 'view' rule (configured 3-10 m): fresh in_view views put
    every frame's root in the rig's own range (3.06-7.33 m) by default, in a given range
    when asked, and keep every joint in view; an unknown placement rule is refused."""
    folder = tmp_path / "view-rule"
    shutil.copytree(world_corpus, folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["config"]["placement"].update(method="view", min_root_depth_m=3.0,
                                           max_root_depth_m=10.0)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    for given, (lo, hi) in ((None, rig_depth_range(H36M)), ((3.5, 6.0), (3.5, 6.0))):
        ds = windows(folder, flip="none", view_root_depth_m=given)
        batch = ds.batch(sample_indices(ds))
        placed = ~batch["view_unplaced"]
        assert float(placed.float().mean()) > 0.9
        depth = batch["root_3d"][placed][..., 2]
        assert bool(((depth >= lo - 1e-5) & (depth <= hi + 1e-5)).all())
        for k in torch.nonzero(placed).flatten()[:10].tolist():
            camera = H36M.cameras[int(batch["view_camera"][k])]
            cam3d = (batch["pose_3d"][k] + batch["root_3d"][k][:, None]).double().numpy()
            assert camera.visible(cam3d, 9.99, 0.5).all()
    manifest["config"]["placement"]["method"] = "grid"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match="placement.method"):
        windows(folder)
