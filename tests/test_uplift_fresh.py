"""``uplift train`` with views drawn afresh (``views: fresh``): the recipe keys, the
authors' flips (the world window mirrored under the same camera, in-batch and as
separate samples), the view counts in the epoch rows, and an exact resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from mocap_pipeline.runner import run
from tests.test_loader_views import world_windows
from tests.test_uplift_train import _weights, tiny_config
from uplift.data import StreamBatches, WindowStream, mirror
from uplift.recipe import load_recipe
from uplift.training import view_device

pytestmark = pytest.mark.usefixtures("one_torch_thread", "no_synthetic_notice")


@pytest.fixture(scope="module")
def world_corpus(workspace):
    """The session's demo corpus (parquet.yaml) with its world joints kept."""
    cfg = load_config(workspace / "parquet.yaml", output=str(workspace / "corpus-world"))
    cfg.keep_world = True
    run(cfg, workers=1, progress=False)
    return workspace / "corpus-world"


def fresh_windows(folder, rule: str) -> PoseWindows:
    corpus = Corpus(folder, "train", world=True)
    return PoseWindows(corpus, WindowSpec(9, 2, (2, 4)), train=True, centre_stride=5,
                       seed=3, views="fresh", view_rule=rule, view_dtype=torch.float64)


def reference_rows(ds: PoseWindows, index, epoch: int, mirrored) -> tuple[np.ndarray, ...]:
    """(pose_2d with key-frames only, root-relative pose_3d) of windows ``index`` in pass
    ``epoch`` by the per-window reference rule, mirrored in the world where asked."""
    idx = np.asarray(index)
    world = world_windows(ds, idx)
    refs = ds.views.draw_reference(world, ds.seed, epoch, idx, np.asarray(mirrored),
                                   ds.corpus.flip_perm)
    ds.set_epoch(epoch)
    keys = ds.batch(idx)["keyframe_mask"].numpy()
    p2d = np.stack([r.pose_2d for r in refs]) * keys[:, :, None, None]
    p3d = np.stack([r.joints_3d_camera - r.joints_3d_camera[:, :1] for r in refs])
    return p2d, p3d


def test_authors_in_batch_mirrors_are_the_world_mirrored_under_the_same_camera(world_corpus):
    """The second half of an in-batch step is the reference view of each window's world
    mirror through the camera its plain row drew (not the image mirror, which is off by
    the principal point and the lens)."""
    ds = fresh_windows(world_corpus, "authors")
    stream = WindowStream(ds, 16, separate_flips=False, seed=5)
    batch = StreamBatches(ds, stream, True, ds.corpus.flip_perm)[1]
    index, _, passes = stream.windows(1)
    assert (passes == 0).all()
    assert batch["mirrored"][16:].all() and not batch["mirrored"][:16].any()
    for half, flips in ((slice(0, 16), np.zeros(16, bool)), (slice(16, 32), np.ones(16, bool))):
        p2d, p3d = reference_rows(ds, index, 0, flips)
        np.testing.assert_allclose(batch["pose_2d"][half], p2d, atol=1e-6)
        np.testing.assert_allclose(batch["pose_3d"][half], p3d, atol=1e-6)
    image, _ = mirror(batch["pose_2d"][:16], batch["pose_3d"][:16],
                      torch.as_tensor(ds.corpus.flip_perm))
    assert (image - batch["pose_2d"][16:]).abs().max() > 1e-3


def test_authors_separate_flips_mirror_the_world_of_their_own_draw(world_corpus):
    """Flips as separate samples: a mirrored row is the reference view of the world
    mirror, through the camera of its own draw (pass 2 p + 1)."""
    ds = fresh_windows(world_corpus, "authors")
    stream = WindowStream(ds, 16, separate_flips=True, seed=5)
    batch = StreamBatches(ds, stream, False, ds.corpus.flip_perm)[2]
    index, mirrored, passes = stream.windows(2)
    assert 0 < mirrored.sum() < 16 and (passes == 0).all()
    for m in (False, True):
        rows = np.flatnonzero(mirrored == m)
        p2d, p3d = reference_rows(ds, index[rows], int(m), np.full(len(rows), m))
        np.testing.assert_allclose(batch["pose_2d"][rows], p2d, atol=1e-6)
        np.testing.assert_allclose(batch["pose_3d"][rows], p3d, atol=1e-6)


def test_in_view_in_batch_mirrors_mirror_the_image(world_corpus):
    ds = fresh_windows(world_corpus, "in_view")
    stream = WindowStream(ds, 16, separate_flips=False, seed=5)
    batch = StreamBatches(ds, stream, True, ds.corpus.flip_perm)[0]
    f2, f3 = mirror(batch["pose_2d"][:16], batch["pose_3d"][:16],
                    torch.as_tensor(ds.corpus.flip_perm))
    assert torch.equal(f2, batch["pose_2d"][16:]) and torch.equal(f3, batch["pose_3d"][16:])
    assert torch.equal(batch["view_unplaced"][:16], batch["view_unplaced"][16:])


def test_recipe_view_keys():
    """The AMASS recipe draws fresh in_view views in the rig's own depth range; the keys
    are checked and name themselves."""
    cfg = load_recipe("amass_351")
    assert (cfg.views, cfg.view_rule, cfg.view_root_depth_m, cfg.view_device) == \
        ("fresh", "in_view", (), "auto")
    assert load_recipe("h36m_351").views == "stored"
    for override, key in (("views=random", "views"), ("view_rule=nearest", "view_rule"),
                          ("view_root_depth_m=[7, 3]", "view_root_depth_m"),
                          ("view_root_depth_m=[3]", "view_root_depth_m"),
                          ("view_device=tpu", "view_device")):
        with pytest.raises(ConfigError, match=key):
            load_recipe("amass_351", [override])
    with pytest.raises(ConfigError, match="num_workers: 0"):
        load_recipe("amass_351", ["view_device=cuda", "num_workers=2"])
    auto = load_recipe("amass_351")
    assert view_device(auto, torch.device("cuda")) == torch.device("cuda")
    auto.num_workers = 2
    assert view_device(auto, torch.device("cuda")) == torch.device("cpu")


@pytest.mark.parametrize("rule", ["in_view", "authors"])
def test_fresh_view_training_resumes_exactly_and_counts_the_views(tmp_path, world_corpus,
                                                                  rule):
    """Stopped after step 6 of 3 x 4 and resumed: the same weights, optimiser state and
    epoch rows (view counts included) as the uninterrupted run; each row counts its
    epoch's rows (4 steps x 16) and the totals add up."""
    from uplift.train import TrainingInterrupted, train

    cfg = tiny_config(epochs=3, views="fresh", view_rule=rule, view_root_depth_m=(3.0, 7.5))
    notes: list[str] = []
    full = train(world_corpus, tmp_path / "full", cfg, note=notes.append)
    assert any(n.startswith(f"fresh views: rule {rule}") for n in notes)
    with pytest.raises(TrainingInterrupted):
        train(world_corpus, tmp_path / "cut", cfg, on_step=lambda step: step == 6)
    resumed = train(world_corpus, tmp_path / "cut", cfg, resume=True)
    a, b = (_weights(tmp_path / name / "checkpoint.pt") for name in ("full", "cut"))
    for name, value in a["model"].items():
        assert torch.equal(value, b["model"][name]), name
    for sa, sb in zip(a["train_state"]["optimizer"]["state"].values(),
                      b["train_state"]["optimizer"]["state"].values(), strict=True):
        assert torch.equal(sa["exp_avg_sq"], sb["exp_avg_sq"])
    skip = ("seconds", "steps_per_s")
    assert [{k: v for k, v in r.items() if k not in skip} for r in full] == \
        [{k: v for k, v in r.items() if k not in skip} for r in resumed]
    assert [r["view_rows"] for r in full] == [64, 64, 64]
    assert [r["view_rows_total"] for r in full] == [64, 128, 192]
    assert full[-1]["view_unplaced_total"] == sum(r["view_unplaced"] for r in full)
    assert all(0 <= r["view_root_depth_in_rig_range"] <= 1 for r in full)
    if rule == "authors":
        assert all(r["view_unplaced"] == 0 for r in full)
