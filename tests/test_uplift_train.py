"""The training recipe equals the authors' (configs, schedule, decoupled weight decay, EMA
warm-up, flips, data order) and the trainer resumes to identical weights."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import signal
import time
import warnings

import numpy as np
import pytest
import torch

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from tests.helpers import TINY, tiny_config, tiny_train_args
from uplift.data import StreamBatches, WindowStream, batch_diversity, mirror
from uplift.model import ModelConfig
from uplift.recipe import (
    PAPER_RECIPES,
    ema_decay,
    load_recipe,
    lr_at,
    recipe_path,
    weight_decay_at,
)

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread", "no_synthetic_notice")







# ------------------------------------------------------------------ the recipe files

#: the authors' config/*.json (goldbricklemon/uplift-upsample-3dhpe), in our key names
AUTHORS = {
    "amass_351": dict(frames=351, out_stride=5, in_strides=(5, 10, 20), batch_size=512,
                      in_batch_flip=True, epochs=100, lr=4e-5, weight_decay=4e-6, ema=0.0,
                      val_centre_stride=8, val_interval=2, best_metric="mpjpe_mm"),
    "h36m_351": dict(frames=351, out_stride=5, in_strides=(5, 10, 20), batch_size=512,
                     in_batch_flip=True, epochs=120, lr=4e-5, weight_decay=4e-6, ema=0.0,
                     val_centre_stride=4, val_interval=1, best_metric="aw_mpjpe_mm"),
    "h36m_351_pt": dict(frames=351, out_stride=5, in_strides=(5, 10, 20), batch_size=512,
                        in_batch_flip=True, epochs=3, lr=2e-5, weight_decay=2e-6, ema=0.0,
                        val_centre_stride=4, val_interval=1, best_metric="aw_mpjpe_mm"),
    "h36m_81": dict(frames=81, out_stride=2, in_strides=(4, 10, 20), batch_size=256,
                    in_batch_flip=False, epochs=120, lr=4e-5, weight_decay=4e-6, ema=0.999,
                    val_centre_stride=4, val_interval=2, best_metric="aw_mpjpe_mm"),
}


@pytest.mark.parametrize("name", PAPER_RECIPES)
def test_shipped_recipes_equal_the_authors_configs(name):
    cfg = load_recipe(name)
    for key, value in AUTHORS[name].items():
        assert getattr(cfg, key) == value, key
    assert (cfg.steps_per_epoch, cfg.lr_decay, cfg.alpha, cfg.flip) == (6000, 0.99,
                                                                        (0.5, 0.5), True)
    m = cfg.model
    assert (m.d_joint, m.d_temp, m.spatial_blocks, m.temporal_blocks, m.strided_blocks,
            m.heads, m.mlp_ratio, m.drop_path, m.qkv_bias, m.duta_blocks) == \
        (32, 384, 4, 4, 3, 8, 2.0, (0.1, 0.1, 0.0), True, 1)
    assert cfg.loaded_per_step == 256  # 256 windows (+ 256 mirrors, or mirrored samples)


def test_recipe_files_are_strict(tmp_path):
    text = recipe_path("h36m_81").read_text()
    bad_key = tmp_path / "typo.yaml"
    bad_key.write_text(text + "epoch: 3\n")
    with pytest.raises(ConfigError, match=r"typo\.yaml.*unknown key\(s\) epoch"):
        load_recipe(bad_key)
    bad_type = tmp_path / "type.yaml"
    bad_type.write_text(text.replace("epochs: 120", "epochs: ten"))
    with pytest.raises(ConfigError, match=r"type\.yaml: epochs: expected integer, got 'ten'"):
        load_recipe(bad_type)
    bad_model = tmp_path / "model.yaml"
    bad_model.write_text(text.replace("  heads: 8", "  head: 8"))
    with pytest.raises(ConfigError, match=r"model\.yaml.*unknown key\(s\) model\.head"):
        load_recipe(bad_model)
    with pytest.raises(ConfigError, match=r"in_strides\[1\]: expected integer"):
        load_recipe("h36m_81", ["in_strides=[4, 2.5]"])
    with pytest.raises(ConfigError, match="flip: expected true or false"):
        load_recipe("h36m_81", ["flip=1"])
    with pytest.raises(ConfigError, match="shuffle: one of global, shards"):
        load_recipe("h36m_81", ["shuffle=random"])
    cfg = load_recipe("h36m_81", ["epochs=3", "model.d_temp=64", "lr=1e-3"])
    assert (cfg.epochs, cfg.model.d_temp, cfg.lr) == (3, 64, 1e-3)


def test_lr_and_weight_decay_fall_by_0_99_every_6000_steps():
    cfg = load_recipe("amass_351")
    for step, k in ((0, 0), (5999, 0), (6000, 1), (11999, 1), (12000, 2), (599_999, 99)):
        # float32 values, as Keras's schedule computes them (1 ulp, 6e-8, per factor at
        # most; their exact values: test_authors_training against their optimiser)
        assert lr_at(cfg, step) == pytest.approx(4e-5 * 0.99 ** k, rel=2e-6)
        assert weight_decay_at(cfg, step) == pytest.approx(4e-6 * 0.99 ** k, rel=2e-6)
    assert cfg.total_steps == 600_000


@pytest.mark.parametrize("lr", [4e-5, 1e-2])
def test_weight_decay_is_decoupled_from_lr(lr):
    """With zero gradients an AdamW step only decays: every weight must lose exactly the
    scheduled weight decay (4e-6 * 0.99 after 6,000 steps), whatever lr is (the authors'
    tensorflow_addons AdamW; torch's would remove lr * wd)."""
    from uplift.train import set_step_rates

    cfg = dataclasses.replace(load_recipe("amass_351"), lr=lr)
    w = torch.nn.Parameter(torch.randn(50, dtype=torch.float64))
    opt = torch.optim.AdamW([w], lr=cfg.lr, weight_decay=0.0)
    before = w.detach().clone()
    set_step_rates(opt, cfg, 6000)
    w.grad = torch.zeros_like(w)
    opt.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(lr * 0.99)
    wd = float(np.float32(4e-6) * np.float32(0.99))  # the schedule's float32 value, Keras's
    torch.testing.assert_close(w.detach(), before * (1 - wd), rtol=1e-15, atol=0)


def test_ema_warm_up_values():
    """The authors' decay min(0.999, (1 + step) / (10 + step)) at 0-based global steps."""
    assert ema_decay(0, 0.999) == pytest.approx(0.1)
    assert ema_decay(1, 0.999) == pytest.approx(2 / 11)
    assert ema_decay(8, 0.999) == pytest.approx(0.5)
    assert ema_decay(90, 0.999) == pytest.approx(0.91)
    assert ema_decay(8990, 0.999) == pytest.approx(8991 / 9000)
    assert ema_decay(8991, 0.999) == 0.999 and ema_decay(10**6, 0.999) == 0.999
    from uplift.train import update_ema as _ema_update

    ema, model = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    e0, m0 = ema.weight.detach().clone(), model.weight.detach().clone()
    _ema_update(ema, model, ema_decay(0, 0.999))
    torch.testing.assert_close(ema.weight.detach(), 0.1 * e0 + 0.9 * m0)


# ------------------------------------------------------------------ data order


@pytest.fixture(scope="module")
def train_windows(parquet_corpus):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        corpus = Corpus(parquet_corpus[0], "train")
    return PoseWindows(corpus, WindowSpec(9, 2, (2, 4)), train=True, centre_stride=5, seed=3)


def test_in_batch_flips_use_every_window_once_per_pass(train_windows):
    """A batch of 32 = 16 loaded windows + their mirrors; over one pass every window is
    loaded exactly once (the former code loaded 32 and dropped the second half)."""
    ds = train_windows
    n, per_step = len(ds), 16
    stream = WindowStream(ds, per_step, separate_flips=False, seed=3)
    batches = StreamBatches(ds, stream, True, ds.corpus.flip_perm)
    perm = torch.as_tensor(ds.corpus.flip_perm)
    seen = []
    steps = -(-n // per_step) + 1  # one pass and a bit of the next
    for step in range(steps):
        b = batches[step]
        assert b["pose_2d"].shape[0] == 2 * per_step
        half = per_step
        assert not b["mirrored"][:half].any() and b["mirrored"][half:].all()
        assert torch.equal(b["index"][:half], b["index"][half:])
        assert torch.equal(b["keyframe_mask"][:half], b["keyframe_mask"][half:])
        f2, f3 = mirror(b["pose_2d"][:half], b["pose_3d"][:half], perm)
        assert torch.equal(f2, b["pose_2d"][half:]) and torch.equal(f3, b["pose_3d"][half:])
        assert torch.equal(b["camera"][:half], b["camera"][half:])
        assert torch.equal(b["root_3d"][:half] * torch.tensor([-1.0, 1.0, 1.0]),
                           b["root_3d"][half:])
        seen += list(zip(b["index"][:half].tolist(), b["pass"][:half].tolist(), strict=True))
    first_pass = [i for i, p in seen if p == 0]
    assert sorted(first_pass) == list(range(n))            # every window, once
    assert len(seen) - len(first_pass) == steps * per_step - n  # the rest: pass 1
    # the batch content is the dataset's window (stride and phase of pass 0)
    b0 = batches[0]
    ds.set_epoch(0)
    w = ds[int(b0["index"][0])]
    assert torch.equal(w["pose_2d"], b0["pose_2d"][0])


@pytest.mark.parametrize("separate_flips, in_batch", [(True, False), (False, True)])
def test_stream_batches_equal_the_windows_one_by_one(train_windows, separate_flips, in_batch):
    """The batched build equals ds[i] row by row, each under its own epoch (2 pass +
    mirrored), the mirrors applied after; steps that span two passes included."""
    ds = train_windows
    stream = WindowStream(ds, 16, separate_flips=separate_flips, seed=5)
    batches = StreamBatches(ds, stream, in_batch, ds.corpus.flip_perm)
    perm = torch.as_tensor(ds.corpus.flip_perm)
    for step in (0, 1, -(-len(ds) // 16) - 1, -(-len(ds) // 16)):
        b = batches[step]
        index, mirrored, passes = stream.windows(step)
        for r, (i, m, p) in enumerate(zip(index, mirrored, passes, strict=True)):
            ds.set_epoch(2 * int(p) + int(m))
            w = ds[int(i)]
            p2, p3, root = w["pose_2d"], w["pose_3d"], w["root_3d"]
            if m:
                f2, f3 = mirror(p2[None], p3[None], perm)
                p2, p3, root = f2[0], f3[0], root * torch.tensor([-1.0, 1.0, 1.0])
            assert torch.equal(b["pose_2d"][r], p2) and torch.equal(b["pose_3d"][r], p3)
            assert torch.equal(b["root_3d"][r], root)  # mirrored with its row
            assert torch.equal(b["camera"][r], w["camera"])  # the view's, mirrored or not
            assert torch.equal(b["keyframe_mask"][r], w["keyframe_mask"])
            assert int(b["clip"][r]) == int(w["clip"]) and int(b["frame"][r]) == int(w["frame"])


def test_flips_as_separate_samples_use_each_window_plain_and_mirrored_once(train_windows):
    """The N = 81 recipe: each window once plain, once mirrored per pass, in one shuffle;
    mirrored rows are the mirror image of the window (own stride / phase draw)."""
    ds = train_windows
    n = len(ds)
    stream = WindowStream(ds, 16, separate_flips=True, seed=3)
    batches = StreamBatches(ds, stream, False, ds.corpus.flip_perm)
    codes = np.concatenate([stream.codes(k)[0] for k in range(-(-2 * n // 16))])[: 2 * n]
    assert sorted(codes.tolist()) == list(range(2 * n))
    b = batches[1]
    assert b["pose_2d"].shape[0] == 16 and 0 < int(b["mirrored"].sum()) < 16
    row = int(np.nonzero(b["mirrored"].numpy())[0][0])
    ds.set_epoch(1)  # 2 * pass + mirrored
    w = ds[int(b["index"][row])]
    f2, f3 = mirror(w["pose_2d"][None], w["pose_3d"][None], torch.as_tensor(ds.corpus.flip_perm))
    assert torch.equal(f2[0], b["pose_2d"][row]) and torch.equal(f3[0], b["pose_3d"][row])
    assert abs(float(np.mean(codes >= n)) - 0.5) < 1e-12


def test_passes_are_new_shuffles_and_batches_depend_on_the_step_only(train_windows):
    ds = train_windows
    a = WindowStream(ds, 16, seed=3)
    b = WindowStream(ds, 16, seed=3)
    assert not np.array_equal(a.pass_order(0), a.pass_order(1))
    for step in (5, 0, 40, 3):  # any order of access gives the same batches
        assert np.array_equal(a.codes(step)[0], b.codes(step)[0])


def test_global_shuffle_mixes_more_clips_per_batch_than_shard_groups(train_windows):
    ds = train_windows
    glob = batch_diversity(ds, WindowStream(ds, 16, seed=0), 20)
    by_shard = batch_diversity(ds, WindowStream(ds, 16, shuffle="shards", shards_at_once=1,
                                                seed=0), 20)
    assert glob["shards_per_batch"] > by_shard["shards_per_batch"]
    assert by_shard["shards_per_batch"] < 1.5 <= glob["shards_per_batch"]
    assert glob["clips_per_batch"] > by_shard["clips_per_batch"]


# ------------------------------------------------------------------ the trainer


def _weights(path):
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    return ckpt


def mirror_name(name: str, left: str, right: str) -> str:
    """The joint name of the other side: prefix `left` <-> `right`; others unchanged."""
    for a, b in ((left, right), (right, left)):
        if name.startswith(a):
            return b + name[len(a):]
    return name


def val_mpjpe_by_hand(model, corpus, cfg) -> float:
    """The validation MPJPE (mm) of `model`, written out from the authors' description
    with the shards read by pyarrow: a window centred every ``val_centre_stride``-th frame
    of each val clip, grid frames centre + k * out_stride, those outside the clip replaced
    by the nearest grid frame inside; key-frames where (frame - centre) is a multiple of
    s_in (one stride only, so no draw); 2D as (X - [w, h] / 2) / (w / 2), zero elsewhere;
    the centre output averaged with the mirrored input's (x negated, left / right names
    swapped) un-mirrored; pelvis-relative joint errors averaged over joints and windows."""
    import pyarrow.parquet as pq

    assert len(cfg.in_strides) == 1 and cfg.val_flip
    s_in, half = cfg.in_strides[0], (cfg.frames - 1) // 2
    manifest = json.loads((corpus / "manifest.json").read_text())
    names = manifest["joint_set"]["names"]
    perm = [names.index(mirror_name(n, "left_", "right_")) for n in names]
    root = names.index("pelvis")
    inputs, masks, truths = [], [], []
    for shard in manifest["shards"]:
        for row in pq.read_table(corpus / shard["path"]).to_pylist():
            if row["split"] != cfg.val_split:
                continue
            px, cam = np.array(row["joints_2d"]), np.array(row["joints_3d_camera"])
            w, h, n = row["camera_width"], row["camera_height"], len(px)
            for centre in range(0, n, cfg.val_centre_stride):
                grid = list(range(centre - half, centre + half + 1, cfg.out_stride))
                inside = [g for g in grid if 0 <= g < n]
                frames = [inside[0] if g < 0 else inside[-1] if g >= n else g for g in grid]
                keys = np.array([(g - centre) % s_in == 0 for g in grid])
                pose = (px[frames] - [w / 2, h / 2]) / (w / 2)
                inputs.append(np.where(keys[:, None, None], pose, 0.0))
                masks.append(keys)
                truths.append(cam[centre] - cam[centre, root])
    x = torch.tensor(np.array(inputs), dtype=torch.float32)
    mask = torch.tensor(np.array(masks))
    model.eval()
    with torch.no_grad():
        plain = model(x, mask)[1].double()
        mirrored = model(x[:, :, perm] * torch.tensor([-1.0, 1.0]), mask)[1].double()
    pred = (plain + mirrored[:, perm] * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)) / 2
    pred = pred - pred[:, root:root + 1]
    error = torch.linalg.norm(pred - torch.tensor(np.array(truths)), dim=-1)
    return 1000 * float(error.mean())


def model_with(path, state: str = "model"):
    """The model of a checkpoint file with its weights ``state`` (``model``: the evaluated,
    EMA ones when there is an EMA; ``raw_model``: the trained ones)."""
    from uplift.checkpoint import load_checkpoint

    model = load_checkpoint(path)
    model.load_state_dict(torch.load(path, map_location="cpu", weights_only=True)[state])
    return model


def test_resume_after_an_interrupt_reaches_the_same_weights(tmp_path, parquet_corpus):
    """Stop mid-epoch (step 6 of 4 + 4 + 4), resume: model, EMA, optimiser and history
    equal those of an uninterrupted run (drop path active, so the RNG must be restored)."""
    from uplift.train import TrainingInterrupted, train

    corpus = parquet_corpus[0]
    cfg = tiny_config(epochs=3, ema=0.99, model=ModelConfig(**{**TINY, "drop_path": 0.2}))
    full = train(corpus, tmp_path / "full", cfg)
    with pytest.raises(TrainingInterrupted) as stop:
        train(corpus, tmp_path / "cut", cfg, on_step=lambda step: step == 6)
    assert stop.value.step == 6
    assert _weights(tmp_path / "cut" / "checkpoint.pt")["step"] == 6
    with pytest.raises(ConfigError, match="--resume"):  # no silent overwrite
        train(corpus, tmp_path / "cut", cfg)
    with pytest.raises(ConfigError, match="other values of lr"):
        train(corpus, tmp_path / "cut", dataclasses.replace(cfg, lr=2e-3), resume=True)
    resumed = train(corpus, tmp_path / "cut", cfg, resume=True)
    a, b = _weights(tmp_path / "full" / "checkpoint.pt"), _weights(tmp_path / "cut" /
                                                                  "checkpoint.pt")
    assert a["step"] == b["step"] == 12
    for key in ("model", "raw_model"):
        for name, value in a[key].items():
            assert torch.equal(value, b[key][name]), (key, name)
    for sa, sb in zip(a["train_state"]["optimizer"]["state"].values(),
                      b["train_state"]["optimizer"]["state"].values(), strict=True):
        assert torch.equal(sa["exp_avg"], sb["exp_avg"])
    skip = ("seconds", "steps_per_s")
    assert [{k: v for k, v in r.items() if k not in skip} for r in full] == \
        [{k: v for k, v in r.items() if k not in skip} for r in resumed]
    assert len(full) == 3 and "mpjpe_mm" in full[-1]


def test_training_run_writes_lines_as_it_goes_and_selects_best(tmp_path, parquet_corpus):
    """lr 0.1 is far too high: with the MPJPE loss (``loss_root: both``) the run is worse
    after epoch 1 (about 7,600 mm, then 38,300 and 18,400), so best.pt must keep epoch 1's
    weights, not the last ones."""
    from uplift.train import load_checkpoint, train

    lines = []
    cfg = tiny_config(epochs=3, lr=0.1, in_strides=(4,), loss_root="both")
    history = train(parquet_corpus[0], tmp_path / "run", cfg,
                    log=lambda line: lines.append((line, (tmp_path / "run" /
                                                          "history.json").exists())))
    assert [json.loads(line)["epoch"] for line, _ in lines] == [1, 2, 3]
    assert all(written for _, written in lines)  # printed when the epoch ends
    rows = json.loads((tmp_path / "run" / "history.json").read_text())
    assert rows == json.loads(json.dumps(history))
    best = torch.load(tmp_path / "run" / "best.pt", weights_only=True)
    assert best["best"]["metric"] == "mpjpe_mm"  # AMASS-like: no actions
    assert best["best"]["value"] == min(r["mpjpe_mm"] for r in history)
    assert best["best"]["epoch"] < 3 and best["best"]["value"] < rows[-1]["mpjpe_mm"]
    # best.pt holds the weights that scored it: their MPJPE, recomputed by hand
    by_hand = val_mpjpe_by_hand(load_checkpoint(tmp_path / "run" / "best.pt"),
                                parquet_corpus[0], cfg)
    assert by_hand == pytest.approx(best["best"]["value"], rel=1e-4)
    last = val_mpjpe_by_hand(model_with(tmp_path / "run" / "checkpoint.pt"), parquet_corpus[0],
                             cfg)
    assert last == pytest.approx(rows[-1]["mpjpe_mm"], rel=1e-4)
    assert load_checkpoint(tmp_path / "run" / "best.pt").cfg.tokens == 5
    assert history[0]["lr"] == pytest.approx(0.1) and history[1]["lr"] == pytest.approx(
        0.1 * 0.99)


def test_with_an_ema_the_ema_weights_are_validated_and_kept_as_best(tmp_path,
                                                                    parquet_corpus):
    """EMA on (decay 0.99 after the warm-up 0.1, 0.18, ...; lr 3e-3: the raw weights run
    ahead): best.pt holds checkpoint.pt's EMA weights, not its raw ones, and the logged
    validation MPJPE is that of the EMA weights, recomputed by hand."""
    from uplift.train import train

    cfg = tiny_config(epochs=1, lr=3e-3, ema=0.99, in_strides=(4,))
    history = train(parquet_corpus[0], tmp_path / "ema", cfg)
    best = _weights(tmp_path / "ema" / "best.pt")["model"]
    ckpt = _weights(tmp_path / "ema" / "checkpoint.pt")
    assert all(torch.equal(v, ckpt["model"][k]) for k, v in best.items())
    assert not all(torch.equal(v, ckpt["raw_model"][k]) for k, v in best.items())
    ema = val_mpjpe_by_hand(model_with(tmp_path / "ema" / "checkpoint.pt"), parquet_corpus[0],
                            cfg)
    raw = val_mpjpe_by_hand(model_with(tmp_path / "ema" / "checkpoint.pt", "raw_model"),
                            parquet_corpus[0], cfg)
    assert abs(ema - raw) > 1e-3 * raw           # the two weights score apart
    assert history[-1]["mpjpe_mm"] == pytest.approx(ema, rel=1e-4)


def test_no_validation_split_warns_and_cuda_without_gpu_is_a_clear_error(tmp_path,
                                                                         parquet_corpus):
    from uplift.train import resolve_device, train

    with pytest.warns(UserWarning, match="no clips in split 'nothing': no validation"):
        history = train(parquet_corpus[0], tmp_path / "nv",
                        tiny_config(epochs=1, val_split="nothing"))
    assert "mpjpe_mm" not in history[0] and (tmp_path / "nv" / "best.pt").is_file()
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(ConfigError, match="CUDA is not available"):
        resolve_device("cuda")
    assert resolve_device("auto") == torch.device("cpu")




def test_each_epochs_train_loss_is_the_mean_of_its_steps_losses(tmp_path, parquet_corpus,
                                                                 monkeypatch):
    """history's ``train_loss_m`` of epoch e: the mean of the losses of its own steps (4
    each here), recorded as train_step returns them; ``steps`` counts them."""
    import uplift.train as train_module

    real_step, losses = train_module.train_step, []

    def recorded(*args, **kw):
        loss = real_step(*args, **kw)
        losses.append(float(loss))
        return loss

    monkeypatch.setattr(train_module, "train_step", recorded)
    began = time.perf_counter()
    history = train_module.train(parquet_corpus[0], tmp_path / "run",
                                 tiny_config(epochs=3, val_split=None))
    elapsed = time.perf_counter() - began
    assert len(losses) == 12 and [r["steps"] for r in history] == [4, 8, 12]
    for e, row in enumerate(history):
        assert row["train_loss_m"] == pytest.approx(np.mean(losses[4 * e:4 * e + 4]),
                                                    rel=1e-6), e
        # the epoch's own 4 steps in its own seconds: the row rounds seconds to 0.01 and the
        # rate to 0.001, so the rate lies in [4 / (s + 0.005), 4 / (s - 0.005)] +- 0.0005
        s_lo, s_hi = row["seconds"] - 0.005, row["seconds"] + 0.005
        assert 4 / s_hi - 0.0005 <= row["steps_per_s"], e
        assert s_lo <= 0 or row["steps_per_s"] <= 4 / s_lo + 0.0005, e
    assert len({round(r["train_loss_m"], 9) for r in history}) == 3
    assert 0 < sum(r["seconds"] for r in history) <= elapsed + 0.02   # 3 rows rounded to 0.01


def test_before_the_first_validation_best_pt_holds_the_latest_weights(tmp_path,
                                                                      parquet_corpus):
    """val_interval 2: epoch 1 ends without validation, yet a run stopped there has a
    best.pt (its weights those of checkpoint.pt, nothing selected yet); epoch 2 validates
    and best.pt then records the selection."""
    from uplift.train import TrainingInterrupted, train

    cfg = tiny_config(epochs=2, val_interval=2)
    with pytest.raises(TrainingInterrupted):
        train(parquet_corpus[0], tmp_path / "run", cfg, on_step=lambda step: step == 4)
    best, last = (_weights(tmp_path / "run" / name) for name in ("best.pt", "checkpoint.pt"))
    assert last["step"] == 4 and not best.get("best")
    for name, value in last["model"].items():
        assert torch.equal(best["model"][name], value), name
    train(parquet_corpus[0], tmp_path / "run", cfg, resume=True)
    best = _weights(tmp_path / "run" / "best.pt")
    assert best["best"]["epoch"] == 2 and best["best"]["metric"] in ("mpjpe_mm", "aw_mpjpe_mm")


def test_cli_ctrl_c_saves_exits_130_without_traceback_and_resumes(tmp_path, parquet_corpus,
                                                                  monkeypatch, capsys):
    import uplift.train as train_module
    from uplift.cli import main

    real_loss, calls = train_module.uplift_loss, []

    def loss_then_ctrl_c(*args, **kw):
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)  # as the terminal does on Ctrl-C
        return real_loss(*args, **kw)

    monkeypatch.setattr(train_module, "uplift_loss", loss_then_ctrl_c)
    out = tmp_path / "run"
    assert main(tiny_train_args(parquet_corpus[0], out)) == 130
    err = capsys.readouterr().err
    assert "interrupted after step 3" in err and "--resume" in err and "Traceback" not in err
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == 3
    monkeypatch.setattr(train_module, "uplift_loss", real_loss)
    assert main(tiny_train_args(parquet_corpus[0], out, "--resume")) == 0
    captured = capsys.readouterr()
    rows = [json.loads(line) for line in captured.out.splitlines() if line.startswith("{")]
    assert [r["epoch"] for r in rows] == [1, 2] and rows[-1]["steps"] == 8
    assert "resuming after step 3" in captured.err


def test_cli_errors_exit_2_with_a_message(tmp_path, parquet_corpus, capsys):
    from uplift.cli import main

    assert main(tiny_train_args(tmp_path / "nothing", tmp_path / "o")) == 2
    assert "no manifest.json" in capsys.readouterr().err
    if not torch.cuda.is_available():
        args = tiny_train_args(parquet_corpus[0], tmp_path / "o2")
        args[args.index("--device") + 1] = "cuda"
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "CUDA is not available" in err and "Traceback" not in err
    assert main(tiny_train_args(parquet_corpus[0], tmp_path / "o3", "--set", "epoch=2")) == 2
    assert "unknown key(s) epoch" in capsys.readouterr().err


def test_finetune_default_recipe_is_the_authors_fine_tuning():
    from uplift import train as t

    cfg = copy.deepcopy(load_recipe("h36m_351_pt"))
    assert (cfg.epochs, cfg.lr, cfg.weight_decay, cfg.steps_per_epoch) == (3, 2e-5, 2e-6, 6000)
    assert t.finetune.__defaults__[1] == "test"  # selected on S9, S11


def test_loader_workers_give_the_same_weights(tmp_path, parquet_corpus):
    """Workers build whole batches (item k = batch of step k): same weights as in-process."""
    from uplift.train import train

    cfg = tiny_config(epochs=1, steps_per_epoch=3)
    train(parquet_corpus[0], tmp_path / "w0", cfg)
    train(parquet_corpus[0], tmp_path / "w2", dataclasses.replace(cfg, num_workers=2))
    a = _weights(tmp_path / "w0" / "checkpoint.pt")["model"]
    b = _weights(tmp_path / "w2" / "checkpoint.pt")["model"]
    assert all(torch.equal(v, b[k]) for k, v in a.items())


def test_tensorboard_without_the_package_says_how_to_install(tmp_path, parquet_corpus):
    from uplift.train import train

    try:
        import tensorboard  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match=r"mocap-pipeline\[train\]"):
            train(parquet_corpus[0], tmp_path / "tb", tiny_config(epochs=1), tensorboard=True)
    else:
        train(parquet_corpus[0], tmp_path / "tb", tiny_config(epochs=1), tensorboard=True)
        assert any((tmp_path / "tb" / "tb").iterdir())


def test_quick_loader_score_keeps_its_former_interface(parquet_corpus):
    from mocap_pipeline.loader import make_loader
    from uplift.model import UpliftUpsample
    from uplift.train import evaluate

    loader = make_loader(parquet_corpus[0], "val", WindowSpec(9, 2, (2, 4)), batch_size=64,
                         train=False, centre_stride=8)
    model = UpliftUpsample(ModelConfig(tokens=5, **TINY))
    perm = torch.as_tensor(loader.dataset.corpus.flip_perm)
    scores = evaluate(model, loader, perm, max_batches=2)
    assert set(scores) == {"mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "pck150", "auc"}
    assert scores["p_mpjpe_mm"] <= scores["mpjpe_mm"]


# ------------------------------------------------------------- a run that speaks


def test_progress_lines_come_every_interval_without_a_terminal():
    """No bar: one line per `interval_s` of the clock, with done / total, the postfix and
    the rate of this task's units (not counting those done before it started)."""
    from uplift.progress import Progress

    now, lines = [100.0], []
    p = Progress(bar=False, say=lines.append, interval_s=10.0, clock=lambda: now[0])
    p.start("epoch 2/3", 50, "step", initial=10)
    for _ in range(20):           # 20 steps at 1 s each: lines at 110 s and 120 s
        now[0] += 1.0
        p.update(1, "loss 0.5000")
    assert lines == ["epoch 2/3: 20/50 steps, loss 0.5000, 1.00 steps/s",
                     "epoch 2/3: 30/50 steps, loss 0.5000, 1.00 steps/s"]
    p.close()
    p.start("validation after epoch 2", 8, "window")
    now[0] += 4.0
    p.update(8)
    assert len(lines) == 2                                   # 4 s < 10 s: no line yet
    now[0] += 20.0
    p.update(0)
    assert lines[-1] == "validation after epoch 2: 8/8 windows, 0.33 windows/s"
    quiet = Progress(bar=False, say=None, clock=lambda: now[0])
    quiet.start("x", 3)
    now[0] += 60
    quiet.update(3)               # no say: nothing to call, no error


@pytest.mark.parametrize("flip, in_batch, loaded, mirrors", [
    (True, True, 8, True), (False, True, 16, False), (True, False, 16, False)])
def test_the_start_lines_say_how_many_windows_a_step_loads(tmp_path, parquet_corpus, flip,
                                                           in_batch, loaded, mirrors):
    """Batch 16: with in-batch flips 8 windows are loaded per step, each followed by its
    mirror; without flips, or with separate ones, all 16 are loaded and none is said to
    be followed by a mirror."""
    from uplift.training import setup, start_lines

    cfg = tiny_config(flip=flip, in_batch_flip=in_batch, val_split=None)
    lines = start_lines(setup(parquet_corpus[0], tmp_path / "run", cfg), parquet_corpus[0])
    (windows,) = [line for line in lines if line.startswith("windows: ")]
    assert f"); {loaded} loaded per step" in windows and windows.endswith(", batch 16")
    assert ("(each followed by its mirror)" in windows) == mirrors


def test_cli_train_says_what_it_runs_before_step_one_and_shows_progress(
        tmp_path, parquet_corpus, monkeypatch, capsys):
    """Without a terminal: the start block (parameters, windows per pass, steps,
    validation windows) comes before the first epoch's row, then a progress line per
    step and per validation batch (the interval set to 0 here)."""
    import uplift.progress as progress_module
    from uplift.cli import main
    from uplift.model import UpliftUpsample, num_parameters

    monkeypatch.setattr(progress_module, "LINE_INTERVAL_S", 0.0)
    args = [a for a in tiny_train_args(parquet_corpus[0], tmp_path / "run")
            if a != "--no-progress"]
    assert main(args) == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    model = UpliftUpsample(ModelConfig(tokens=5, num_joints=17, d_joint=8, d_temp=16,
                                       spatial_blocks=1, temporal_blocks=1, heads=2))
    windows = len(PoseWindows(Corpus(parquet_corpus[0], "train"), WindowSpec(9, 2, (4, 8)),
                              train=True, centre_stride=5))
    block = [line for line in err if line.startswith(("uplift: model:", "uplift: windows:",
                                                      "uplift: steps:",
                                                      "uplift: validation:"))]
    assert len(block) == 4
    assert f"{num_parameters(model):,} parameters" in block[0] and "device cpu" in block[0]
    assert f"uplift: windows: {windows:,} per pass of split 'train'" in block[1]
    assert "steps: 8 (2 epochs of 4" in block[2]
    steps = [line for line in err if line.startswith("uplift: epoch 1/2: ")]
    assert [s.split(": ")[2].split(" ")[0] for s in steps] == ["1/4", "2/4", "3/4", "4/4"]
    assert all("loss " in s and "steps/s" in s for s in steps)
    val = [line for line in err if line.startswith("uplift: validation after epoch 2: ")]
    assert val and val[-1].split(": ")[2].startswith(block[3].split(" ")[2].replace(",", ""))
    assert err.index(block[-1]) < err.index(steps[0])
    saved = json.loads((tmp_path / "run" / "baselines.json").read_text())
    assert (f"uplift: baselines on the validation centres: the mean training pose "
            f"{saved['mean_pose_mpjpe_mm']:.1f} mm, the zero pose "
            f"{saved['zero_pose_mpjpe_mm']:.1f} mm (MPJPE)") in err[:err.index(steps[0])]
    # the corpus is synthetic: said once, as a clean line, first
    notes = [line for line in err if "SYNTHETIC" in line]
    assert notes == [f"uplift: note: {parquet_corpus[0]}: built with the project's SYNTHETIC "
                     "body models (not SMPL): for trying the tool and testing, never for "
                     "research results"] and err[0] == notes[0]
    assert "Warning" not in captured.err
    # and so do what evaluate and predict write of it
    rep = tmp_path / "eval"
    assert main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--corpus",
                 str(parquet_corpus[0]), "--split", "val", "--out", str(rep)]) == 0
    assert json.loads(rep.with_suffix(".json").read_text())["notice"] == notes[0][14:]
    assert "SYNTHETIC body models" in rep.with_suffix(".md").read_text()
    assert main(["predict", "--checkpoint", str(tmp_path / "run"), "--input",
                 str(parquet_corpus[0]), "--split", "val", "--output",
                 str(tmp_path / "p.npz")]) == 0
    with np.load(tmp_path / "p.npz", allow_pickle=True) as z:
        assert z["metadata"].item()["notice"] == notes[0][14:]
    assert captured.out.splitlines()[0].startswith('{"epoch": 1')
