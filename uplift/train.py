"""Pre-train the uplifting model on a mocap-pipeline corpus (AMASS shards).

The paper's recipe: AdamW (lr 4e-5, weight decay 4e-6, both decayed by 0.99 per epoch;
the weight decay is the paper's per-step decay, not multiplied by lr as torch's AdamW
does, so torch gets ``weight_decay / lr`` and only lr is decayed),
loss 0.5 * sequence MPJPE + 0.5 * centre MPJPE, input strides drawn per window, flips as
within-batch augmentation (the second half of every batch is the mirrored first half),
evaluation on the centre frame averaged over the original and the mirrored input, and an
exponential moving average of the weights for evaluation.

    python -m uplift.train --corpus demo_out/corpus --out runs/pt --epochs 10
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.files import write_atomic, write_json
from mocap_pipeline.loader import Corpus, PoseWindows, ShardMixSampler, ShardStream, WindowSpec

from .metrics import auc, mpjpe, n_mpjpe, p_mpjpe, pck, uplift_loss
from .model import ModelConfig, UpliftUpsample, num_parameters


@dataclass
class TrainConfig:
    frames: int = 81
    out_stride: int = 2
    in_strides: tuple[int, ...] = (4, 10, 20)
    eval_stride: int = 10
    batch_size: int = 512
    epochs: int = 10
    lr: float = 4e-5
    weight_decay: float = 4e-6
    lr_decay: float = 0.99
    alpha: tuple[float, float] = (0.5, 0.5)
    ema: float = 0.0          # > 0: keep an EMA of the weights with this decay, evaluate it
    centre_stride: int = 1    # use every k-th frame as a window centre
    max_steps: int = 0        # > 0: stop after this many steps (smoke runs)
    seed: int = 0
    num_workers: int = 0
    device: str = "cpu"
    model: ModelConfig = field(default_factory=ModelConfig)

    def spec(self) -> WindowSpec:
        return WindowSpec(self.frames, self.out_stride, tuple(self.in_strides), self.eval_stride)


def flip_batch(pose_2d: torch.Tensor, pose_3d: torch.Tensor, perm: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror (B, M, J, 2) normalised 2D and (B, M, J, 3) camera 3D: x -> -x, sides swapped."""
    sign2 = torch.tensor([-1.0, 1.0], dtype=pose_2d.dtype, device=pose_2d.device)
    sign3 = torch.tensor([-1.0, 1.0, 1.0], dtype=pose_3d.dtype, device=pose_3d.device)
    return pose_2d[:, :, perm] * sign2, pose_3d[:, :, perm] * sign3


def with_flipped_half(batch: dict, perm: torch.Tensor) -> dict:
    """Within-batch augmentation: the first half of the batch, then its mirror image."""
    half = max(1, batch["pose_2d"].shape[0] // 2)
    p2, p3 = batch["pose_2d"][:half], batch["pose_3d"][:half]
    f2, f3 = flip_batch(p2, p3, perm)
    mask = batch["keyframe_mask"][:half]
    return {"pose_2d": torch.cat([p2, f2]), "pose_3d": torch.cat([p3, f3]),
            "keyframe_mask": torch.cat([mask, mask])}


@torch.no_grad()
def predict_centre(model: UpliftUpsample, pose_2d: torch.Tensor, mask: torch.Tensor,
                   perm: torch.Tensor, flip_average: bool = True) -> torch.Tensor:
    """(B, J, 3) centre predictions, averaged with the un-mirrored prediction of the
    mirrored input when `flip_average`."""
    _, centre = model(pose_2d, mask)
    if not flip_average:
        return centre
    sign = torch.tensor([-1.0, 1.0], dtype=pose_2d.dtype, device=pose_2d.device)
    _, fc = model(pose_2d[:, :, perm] * sign, mask)
    fc = fc[:, perm] * torch.tensor([-1.0, 1.0, 1.0], dtype=fc.dtype, device=fc.device)
    return (centre + fc) / 2


@torch.no_grad()
def evaluate(model: UpliftUpsample, loader, perm: torch.Tensor, device: str = "cpu",
             flip_average: bool = True, max_batches: int = 0, root: int = 0
             ) -> dict[str, float]:
    """Centre-frame MPJPE, N-MPJPE, P-MPJPE (mm), PCK at 150 mm and AUC over a loader;
    `root` is the joint set's root joint."""
    model.eval()
    keys = ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "pck150", "auc")
    sums, count = dict.fromkeys(keys, 0.0), 0
    for i, batch in enumerate(loader):
        if max_batches and i >= max_batches:
            break
        p2, mask = batch["pose_2d"].to(device), batch["keyframe_mask"].to(device)
        target = batch["pose_3d"][:, batch["pose_3d"].shape[1] // 2].to(device)
        pred = predict_centre(model, p2, mask, perm.to(device), flip_average)
        n = p2.shape[0]
        sums["mpjpe_mm"] += 1000 * float(mpjpe(pred, target, root)) * n
        sums["n_mpjpe_mm"] += 1000 * float(n_mpjpe(pred, target, root)) * n
        sums["p_mpjpe_mm"] += 1000 * float(p_mpjpe(pred, target)) * n
        sums["pck150"] += float(pck(1000 * pred, 1000 * target, 150.0, root)) * n
        sums["auc"] += float(auc(1000 * pred, 1000 * target, root)) * n
        count += n
    return {k: v / max(count, 1) for k, v in sums.items()}


def _loaders(corpus_dir: str | Path, cfg: TrainConfig, train_split: str = "train",
             val_split: str = "val"):
    spec = cfg.spec()
    train_ds = PoseWindows(Corpus(corpus_dir, train_split), spec, train=True,
                           centre_stride=cfg.centre_stride, seed=cfg.seed)
    val_corpus = Corpus(corpus_dir, val_split)
    val_ds = PoseWindows(val_corpus, spec, train=False, centre_stride=cfg.centre_stride) \
        if val_corpus.num_clips else None
    sampler = ShardMixSampler(train_ds, seed=cfg.seed)
    if cfg.num_workers > 0:  # each worker streams shard groups of its own
        train = torch.utils.data.DataLoader(ShardStream(train_ds, sampler),
                                            batch_size=cfg.batch_size,
                                            num_workers=cfg.num_workers)
    else:
        train = torch.utils.data.DataLoader(train_ds, batch_size=cfg.batch_size,
                                            sampler=sampler)
    val = torch.utils.data.DataLoader(val_ds, batch_size=cfg.batch_size,
                                      num_workers=cfg.num_workers) if val_ds else None
    perm = torch.as_tensor(train_ds.corpus.flip_perm, dtype=torch.long)
    return train_ds, sampler, train, val, perm


def pretrain(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig | None = None,
             init: str | Path | None = None, train_split: str = "train",
             val_split: str = "val") -> list[dict]:
    """Train on the corpus's `train_split`, evaluate on `val_split` every epoch, and write
    ``checkpoint.pt`` and ``history.json`` to `out_dir`. `init`: a checkpoint to start
    from (fine-tuning). Returns the per-epoch history."""
    cfg = cfg or TrainConfig()
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_ds, sampler, train, val, perm = _loaders(corpus_dir, cfg, train_split, val_split)
    if init is not None:
        model = load_checkpoint(init, cfg.device)
        mcfg = model.cfg
        if (mcfg.tokens, mcfg.num_joints) != (cfg.spec().tokens, len(train_ds.corpus.joint_names)):
            raise ValueError(f"{init}: model takes {mcfg.tokens} frames x {mcfg.num_joints} "
                             f"joints; the windows have {cfg.spec().tokens} x "
                             f"{len(train_ds.corpus.joint_names)}")
    else:
        mcfg = copy.deepcopy(cfg.model)
        mcfg.num_joints, mcfg.tokens = len(train_ds.corpus.joint_names), cfg.spec().tokens
        model = UpliftUpsample(mcfg).to(cfg.device)
    parameters = num_parameters(model)
    ema = copy.deepcopy(model) if cfg.ema > 0 else None
    # torch's AdamW decays by lr * weight_decay per step: divide so the per-step decay is
    # the paper's, and decaying lr alone then decays both by lr_decay per epoch
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr,
                            weight_decay=cfg.weight_decay / cfg.lr)
    centre = cfg.spec().tokens // 2
    root = train_ds.corpus.root
    history, step = [], 0
    for epoch in range(cfg.epochs):
        train_ds.set_epoch(epoch)
        sampler.set_epoch(epoch)
        model.train()
        t0, losses = time.perf_counter(), []
        for batch in train:
            b = with_flipped_half(batch, perm)
            seq, cen = model(b["pose_2d"].to(cfg.device), b["keyframe_mask"].to(cfg.device))
            loss = uplift_loss(seq, cen, b["pose_3d"].to(cfg.device), centre, cfg.alpha, root)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if ema is not None:
                with torch.no_grad():
                    for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                        pe.mul_(cfg.ema).add_(pm, alpha=1 - cfg.ema)
            losses.append(float(loss.detach()))
            step += 1
            if cfg.max_steps and step >= cfg.max_steps:
                break
        for group in opt.param_groups:  # per-step decay = lr * wd follows lr
            group["lr"] *= cfg.lr_decay
        scores = evaluate(ema or model, val, perm, cfg.device, root=root) \
            if val is not None else {}
        history.append({"epoch": epoch, "steps": step, "parameters": parameters,
                        "train_loss_m": float(np.mean(losses)),
                        "seconds": round(time.perf_counter() - t0, 2), **scores})
        state = {"model": (ema or model).state_dict(), "model_config": asdict(mcfg),
                 "train_config": asdict(cfg), "epoch": epoch}
        write_atomic(out / "checkpoint.pt", lambda tmp, state=state: torch.save(state, tmp))
        write_json(out / "history.json", history)
        if cfg.max_steps and step >= cfg.max_steps:
            break
    return history


def finetune(checkpoint: str | Path, corpus_dir: str | Path, out_dir: str | Path,
             cfg: TrainConfig | None = None, val_split: str = "test") -> list[dict]:
    """Fine-tune a pre-trained checkpoint on a target-dataset corpus (e.g. Human3.6M from
    ``mocap-pipeline h36m``) with the paper's fine-tuning rates (lr 2e-5, weight decay
    2e-6 unless `cfg` says otherwise), evaluating on `val_split` (S9, S11: ``test``)."""
    cfg = cfg or TrainConfig(lr=2e-5, weight_decay=2e-6)
    return pretrain(corpus_dir, out_dir, cfg, init=checkpoint, val_split=val_split)


def load_checkpoint(path: str | Path, device: str = "cpu") -> UpliftUpsample:
    """The model saved by `pretrain` (weights_only: nothing in the file can run code)."""
    ckpt = torch.load(path, map_location=device, weights_only=True)
    cfg = ckpt["model_config"]
    model = UpliftUpsample(ModelConfig(**{**cfg, "strides": tuple(cfg["strides"]),
                                          "paddings": tuple(cfg["paddings"])}))
    model.load_state_dict(ckpt["model"])
    return model.to(device)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Pre-train the uplifting model on a corpus.")
    ap.add_argument("--corpus", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    ap.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    ap.add_argument("--frames", type=int, default=TrainConfig.frames)
    ap.add_argument("--out-stride", type=int, default=TrainConfig.out_stride)
    ap.add_argument("--in-strides", type=int, nargs="+", default=[4, 10, 20])
    ap.add_argument("--eval-stride", type=int, default=None,
                    help="input stride for evaluation (default 10 if trained with it, else "
                         "the first of --in-strides)")
    ap.add_argument("--lr", type=float, default=None, help="default 4e-5 (2e-5 with --init)")
    ap.add_argument("--ema", type=float, default=0.0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--init", help="checkpoint to fine-tune (then lr 2e-5, weight decay 2e-6 "
                    "unless --lr is given, evaluated on --val-split)")
    ap.add_argument("--val-split", default=None, help="default: val, or test with --init")
    args = ap.parse_args(argv)
    lr = args.lr if args.lr is not None else (2e-5 if args.init else 4e-5)
    eval_stride = args.eval_stride or (10 if 10 in args.in_strides else args.in_strides[0])
    cfg = TrainConfig(frames=args.frames, out_stride=args.out_stride,
                      in_strides=tuple(args.in_strides), eval_stride=eval_stride,
                      batch_size=args.batch_size, epochs=args.epochs, lr=lr,
                      weight_decay=lr / 10, ema=args.ema, device=args.device,
                      num_workers=args.workers)
    val_split = args.val_split or ("test" if args.init else "val")
    history = finetune(args.init, args.corpus, args.out, cfg, val_split) if args.init else \
        pretrain(args.corpus, args.out, cfg, val_split=val_split)
    for row in history:
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
