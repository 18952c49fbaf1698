"""The uplifting model, its metrics and a short pre-training run on the demo corpus."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from uplift.metrics import mpjpe, n_mpjpe, p_mpjpe, procrustes_align
from uplift.model import Attention, ModelConfig, UpliftUpsample, num_parameters
from uplift.scores import pck_scores

TINY = dict(d_joint=8, d_temp=32, spatial_blocks=1, temporal_blocks=2, heads=2,
            drop_path=0.0)


@pytest.mark.parametrize("tokens,exact,published", [(41, 10_377_254, 10.36e6),
                                                    (71, 10_404_902, 10.39e6)])
def test_parameter_count_matches_the_authors_code(tokens, exact, published):
    """Exact counts of the authors' TF model (config/h36m_81.json, h36m_351.json); the
    paper rounds them to 10.36 M / 10.39 M."""
    n = num_parameters(UpliftUpsample(ModelConfig(tokens=tokens)))
    assert n == exact
    assert abs(n - published) / published < 0.002


def test_drop_path_activations_norms_and_init_follow_the_authors_code():
    """What only training sees (the fixtures compare eval outputs): drop path
    linspace(0, 0.1, depth) in the spatial and temporal stacks and 0 in the strided blocks,
    GELU only in the spatial MLPs, LayerNorm eps 1e-5 in blocks and 1e-6 after the spatial
    stack, no other norm, Keras init (Glorot-uniform, zero bias, truncated normal 0.02)."""
    torch.manual_seed(0)
    model = UpliftUpsample(ModelConfig(tokens=41))
    assert [b.drop.p for b in model.spatial] == pytest.approx([0, 0.1 / 3, 0.2 / 3, 0.1])
    assert [b.drop.p for b in model.temporal] == pytest.approx([0, 0.1 / 3, 0.2 / 3, 0.1])
    assert [b.drop.p for b in model.strided] == [0.0, 0.0, 0.0]
    assert all(isinstance(b.mlp[1], torch.nn.GELU) and b.mlp[1].approximate == "none"
               for b in model.spatial)
    assert all(isinstance(b.mlp[1], torch.nn.ReLU) for b in model.temporal)
    norms = {n: m.eps for n, m in model.named_modules() if isinstance(m, torch.nn.LayerNorm)}
    assert norms.pop("spatial_norm") == 1e-6
    assert len(norms) == 2 * 11 and set(norms.values()) == {1e-5}
    params = {n: p.detach() for n, p in model.named_parameters()}
    q = params["temporal.0.attn.qkv.weight"][:384]  # one (384, 384) Keras Dense
    assert float(q.abs().max()) <= math.sqrt(6 / 768) and float(q.std()) == pytest.approx(
        math.sqrt(2 / 768), rel=0.02)
    conv = params["strided.0.conv2.weight"]  # Conv1D fans include the kernel: 3 * (768 + 384)
    assert float(conv.std()) == pytest.approx(math.sqrt(2 / (3 * 1152)), rel=0.02)
    assert all(float(b.abs().max()) == 0 for n, b in params.items()
               if n.endswith("bias") and "norm" not in n)
    for name in ("frame_pos", "joint_pos", "upsample_token", "strided.1.pos"):
        assert float(params[name].abs().max()) <= 0.04
    assert float(params["frame_pos"].std()) == pytest.approx(0.0176, rel=0.05)  # 2-std cut


def test_drop_path_drops_whole_samples_and_keeps_the_expected_value():
    """Training: each sample (dim 0) is zeroed with probability p = 0.25, else scaled by
    1 / (1 - p) = 4/3, so the mean over samples stays the input's; evaluation: identity.
    20,000 samples: the kept share 0.75 within 0.015 (about 5 standard errors)."""
    from uplift.model import DropPath

    torch.manual_seed(0)
    drop = DropPath(0.25).train()
    x = torch.full((20_000, 3, 2), 1.5, dtype=torch.float64)
    y = drop(x)
    per_sample = y.reshape(len(y), -1)
    kept = per_sample[:, 0] != 0
    assert torch.equal(per_sample[kept], torch.full_like(per_sample[kept], 1.5 * 4 / 3))
    assert torch.equal(per_sample[~kept], torch.zeros_like(per_sample[~kept]))
    assert float(kept.double().mean()) == pytest.approx(0.75, abs=0.015)
    assert float(y.mean()) == pytest.approx(1.5, abs=0.03)
    assert drop.eval()(x) is x
    assert DropPath(0.0).train()(x) is x


@pytest.mark.parametrize("tokens,lengths", [(71, [23, 3, 1]), (41, [11, 3, 1]),
                                            (13, None), (27, None)])
def test_strided_blocks_reduce_to_one_token(tokens, lengths):
    model = UpliftUpsample(ModelConfig(tokens=tokens, **TINY)).eval()
    z = torch.randn(2, tokens, 32)
    seen = []
    for blk in model.strided:
        z = blk(z)
        seen.append(z.shape[1])
    assert seen[-1] == 1
    if lengths:
        assert seen == lengths
    seq, centre = model(torch.randn(2, tokens, 17, 2), torch.ones(2, tokens, dtype=torch.bool))
    assert seq.shape == (2, tokens, 17, 3) and centre.shape == (2, 17, 3)


def test_non_keyframe_inputs_and_masked_keys_have_no_effect():
    torch.manual_seed(0)
    model = UpliftUpsample(ModelConfig(tokens=41, **TINY)).eval()
    x = torch.randn(3, 41, 17, 2)
    mask = torch.zeros(3, 41, dtype=torch.bool)
    mask[:, ::5] = True
    y = x.clone()
    y[~mask] = torch.randn(int((~mask).sum()), 17, 2)  # change only non-key-frames
    a, b = model(x, mask), model(y, mask)
    assert torch.allclose(a[0], b[0]) and torch.allclose(a[1], b[1])
    assert not torch.allclose(model(x, mask)[1], model(x, torch.ones_like(mask))[1])
    attn = Attention(16, 2).eval()  # masked tokens give no keys or values
    t = torch.randn(2, 9, 16)
    keys = torch.tensor([True, False] * 4 + [True]).expand(2, 9)
    u = t.clone()
    u[:, ~keys[0]] += 5.0
    assert torch.allclose(attn(t, keys)[:, keys[0]], attn(u, keys)[:, keys[0]], atol=1e-6)


def _loop_mpjpe(p, g):
    total = 0.0
    for b in range(p.shape[0]):
        for j in range(p.shape[1]):
            total += math.dist((p[b, j] - p[b, 0]).tolist(), (g[b, j] - g[b, 0]).tolist())
    return total / (p.shape[0] * p.shape[1])


def test_metrics_against_plain_formulas():
    torch.manual_seed(1)
    g = torch.randn(4, 17, 3, dtype=torch.float64)
    p = g + 0.1 * torch.randn_like(g)
    assert float(mpjpe(p, g)) == pytest.approx(_loop_mpjpe(p, g), rel=1e-12)
    # N-MPJPE removes a global scale
    assert float(n_mpjpe(2.0 * (g - g[:, :1]), g)) == pytest.approx(0.0, abs=1e-9)
    # PCK and AUC of joint errors (pck_scores): 97 mm on 16 of 17 joints
    err = np.r_[0.0, np.full(16, 97.0)][None]
    got = pck_scores(err)
    assert got["pck150_pct"] == pytest.approx(100.0)
    assert got["auc_5_150_pct"] == pytest.approx(
        100 * np.mean([(1 + 16 * (t >= 100)) / 17 for t in range(5, 151, 5)]))
    assert got["auc_0_150_pct"] == pytest.approx(
        100 * np.mean([(1 + 16 * (t >= 100)) / 17 for t in range(0, 151, 5)]))


def horn_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Oracle: pred (J, 3) moved onto target by the least-squares similarity transform, by
    Horn's closed form (1987): the best rotation is the unit quaternion of the largest
    eigenvalue of a symmetric 4x4 matrix (always a rotation, never a reflection; no SVD)."""
    p, t = pred - pred.mean(0), target - target.mean(0)
    (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = p.T @ t
    n = np.array([[xx + yy + zz, yz - zy, zx - xz, xy - yx],
                  [yz - zy, xx - yy - zz, xy + yx, zx + xz],
                  [zx - xz, xy + yx, yy - xx - zz, yz + zy],
                  [xy - yx, zx + xz, yz + zy, zz - xx - yy]])
    w, x, y, z = np.linalg.eigh(n)[1][:, -1]
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    scale = np.sum(t * (p @ rot.T)) / np.sum(p * p)
    return scale * p @ rot.T + target.mean(0)


def rotation_about(axis, angle: float) -> np.ndarray:
    """Rodrigues' formula: rotation by `angle` about the unit vector of `axis`."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def test_p_mpjpe_of_a_similarity_transform_is_zero():
    """A target that is a known rotation (tilted axis), scale and shift of the prediction
    is matched exactly."""
    pred = np.random.default_rng(2).normal(size=(3, 17, 3))
    rot = rotation_about([1.0, -2.0, 0.5], 2.4)
    target = 0.8 * pred @ rot.T + [0.3, 1.0, -2.0]
    assert float(p_mpjpe(torch.from_numpy(pred), torch.from_numpy(target))) == \
        pytest.approx(0.0, abs=1e-9)


def test_p_mpjpe_hand_computed_square_to_rotated_rectangle():
    """A unit square against a 2 x 1 rectangle turned 90 degrees: after the rotation the
    best scale is (8 + 4) / 8 = 1.5 and every corner is off by (0.5, 0.5): sqrt(2) / 2.
    (Scale and shift alone would fit scale 0 and leave sqrt(5).)"""
    square = np.array([[1.0, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]])
    rectangle = square * [2.0, 1.0, 1.0] @ rotation_about([0, 0, 1], math.pi / 2).T
    got = p_mpjpe(torch.from_numpy(square[None]), torch.from_numpy(rectangle[None]))
    assert float(got) == pytest.approx(math.sqrt(2) / 2, rel=1e-9)


def test_p_mpjpe_matches_horns_quaternion_alignment():
    """Noisy poses, one of them mirrored (the best orthogonal fit would be a reflection,
    which Procrustes alignment must not use)."""
    rng = np.random.default_rng(3)
    target = rng.normal(size=(4, 17, 3))
    pred = 1.2 * target @ rotation_about([0.2, 1.0, -0.4], 1.1).T + 0.2 * rng.normal(
        size=target.shape)
    pred[3, :, 0] *= -1.0
    expected = [horn_align(p, t) for p, t in zip(pred, target, strict=True)]
    aligned = procrustes_align(torch.from_numpy(pred), torch.from_numpy(target)).numpy()
    np.testing.assert_allclose(aligned, expected, atol=1e-9)
    error = np.mean([np.linalg.norm(e - t, axis=-1).mean()
                     for e, t in zip(expected, target, strict=True)])
    assert float(p_mpjpe(torch.from_numpy(pred), torch.from_numpy(target))) == \
        pytest.approx(error, rel=1e-9)
    assert float(p_mpjpe(torch.from_numpy(pred), torch.from_numpy(target))) <= \
        float(mpjpe(torch.from_numpy(pred), torch.from_numpy(target)))


@pytest.fixture
def one_thread():
    """Two threads on a shared 2-core machine are several times slower than one."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_short_pretraining_run_learns_and_reloads(tmp_path, parquet_corpus, one_thread):
    from uplift.evaluate import ValidationSet, corpus_sequences
    from uplift.train import TrainConfig, load_checkpoint, pretrain

    corpus = parquet_corpus[0]
    cfg = TrainConfig(frames=25, out_stride=2, in_strides=(2, 4), batch_size=32,
                      steps_per_epoch=20, epochs=3, lr=2e-3, centre_stride=3,
                      val_centre_stride=6, device="cpu", model=ModelConfig(**TINY))
    seqs, joints = corpus_sequences(corpus, "val")
    val = ValidationSet(seqs, cfg.spec(), cfg.in_strides, joints, cfg.val_centre_stride)
    torch.manual_seed(cfg.seed)
    untrained = val.score(UpliftUpsample(ModelConfig(tokens=13, **TINY)))
    history = pretrain(corpus, tmp_path / "run", cfg)
    assert history[-1]["steps"] == 60
    assert all(math.isfinite(h["mpjpe_mm"]) for h in history)
    assert history[-1]["mpjpe_mm"] < 0.7 * untrained["mpjpe_mm"]  # it learned
    model = load_checkpoint(tmp_path / "run" / "best.pt")
    again = val.score(model)
    best = min(h["mpjpe_mm"] for h in history)
    assert again["mpjpe_mm"] == pytest.approx(best, rel=1e-5)
    assert again["p_mpjpe_mm"] <= again["mpjpe_mm"]


def test_an_architecture_that_cannot_be_built_is_a_config_error_naming_the_key():
    from mocap_pipeline.errors import ConfigError

    with pytest.raises(ConfigError, match="model.d_joint = 8 is not divisible by model.heads"):
        ModelConfig(tokens=5, d_joint=8, d_temp=24, heads=3).check()
    with pytest.raises(ConfigError, match="model.d_temp = 30 is not divisible"):
        ModelConfig(tokens=5, d_joint=8, d_temp=30, heads=4).check()
    # 41 tokens -> 13 -> 4 with strides 3, 3 and kernel 3: not one token
    with pytest.raises(ConfigError, match=r"^run.yaml: model.strides \(3, 3\) .* to 4, not 1"):
        ModelConfig(tokens=41, strides=(3, 3), strided_blocks=2).check("run.yaml")
    ModelConfig(tokens=41).check()  # the authors' N = 81 model
    ModelConfig(tokens=5, **TINY).check()


def _cli_args(corpus, out, *extra):
    args = ["train", "--config", "h36m_81", "--corpus", str(corpus), "--out", str(out),
            "--epochs", "1", "--steps-per-epoch", "2", "--batch-size", "8", "--device", "cpu",
            "--val-split", "val", "--no-progress", "--set", "frames=9", "--set",
            "out_stride=2", "--set", "in_strides=[4, 8]", "--set", "model.d_joint=8",
            "--set", "model.d_temp=16", "--set", "model.spatial_blocks=1", "--set",
            "model.temporal_blocks=1", "--set", "model.drop_path=0.0"]
    return args + list(extra)


def test_cli_user_errors_exit_2_and_bugs_keep_their_traceback(tmp_path, parquet_corpus,
                                                              monkeypatch, capsys):
    """Bad settings are one-line errors (exit 2); a ValueError from inside (a bug) is not
    turned into one: it propagates with its traceback."""
    import uplift.train as train_module
    from uplift.cli import main

    corpus = parquet_corpus[0]
    assert main(_cli_args(corpus, tmp_path / "a", "--set", "model.heads=3")) == 2
    err = capsys.readouterr().err
    assert "model.d_joint = 8 is not divisible by model.heads = 3" in err
    assert "Traceback" not in err

    def broken(*args, **kwargs):
        raise ValueError("a bug in the loss")

    monkeypatch.setattr(train_module, "uplift_loss", broken)
    with pytest.raises(ValueError, match="a bug in the loss"):
        main(_cli_args(corpus, tmp_path / "b", "--set", "model.heads=2"))


def test_the_loop_runs_on_any_iterable_of_step_batches(tmp_path, parquet_corpus, one_thread):
    """``setup`` + ``run_steps`` over the step batches taken by hand (what a data-parallel
    wrapper or a batch builder on the device would hand it) reach the weights, EMA and
    history of ``train`` over its DataLoader."""
    from uplift.recipe import TrainConfig
    from uplift.train import run_steps, setup, train

    cfg = TrainConfig(frames=9, out_stride=2, in_strides=(2, 4), batch_size=16,
                      steps_per_epoch=3, epochs=2, lr=1e-3, ema=0.9, centre_stride=5,
                      val_centre_stride=16, device="cpu",
                      model=ModelConfig(**{**TINY, "drop_path": 0.2}))
    corpus = parquet_corpus[0]
    history = train(corpus, tmp_path / "train", cfg)
    t = setup(corpus, tmp_path / "hand", cfg)
    (tmp_path / "hand").mkdir()
    run_steps(t, (t.batches[k] for k in range(cfg.total_steps)), module=t.model)
    a = torch.load(tmp_path / "train" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "hand" / "checkpoint.pt", weights_only=True)
    for key in ("model", "raw_model"):
        assert all(torch.equal(v, b[key][k]) for k, v in a[key].items()), key
    timing = ("seconds", "steps_per_s")
    assert [{k: v for k, v in r.items() if k not in timing} for r in t.run.history] == \
        [{k: v for k, v in r.items() if k not in timing} for r in history]
    assert len(history) == 2 and history[-1]["steps"] == 6
