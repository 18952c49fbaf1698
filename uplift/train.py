"""Train the uplifting model on a mocap-pipeline corpus with the authors' recipe.

The recipe (``uplift.recipe``, shipped as ``uplift/configs/*.yaml``): AdamW with
decoupled weight decay, lr and weight decay multiplied by 0.99 every 6,000 steps (one
"epoch"), loss 0.5 * sequence MPJPE + 0.5 * centre MPJPE, input strides and key-frame
phases drawn per window, flips in-batch (each loaded window followed by its mirror) or as
separate samples, an optional EMA of the weights with the authors' warm-up. Batches come
in the authors' order (``uplift.data``): pass after pass over all windows, each pass one
shuffle, every window used once per pass. Validation (``uplift.evaluate.ValidationSet``)
every ``val_interval`` epochs selects ``best.pt`` by ``best_metric`` (AW-MPJPE on
Human3.6M, MPJPE otherwise).

Files in the output folder: ``checkpoint.pt`` (everything needed to continue: model,
EMA, optimiser, AMP scaler, step, RNG states, history; written at every epoch end and on
Ctrl-C), ``best.pt`` (the evaluated weights of the best validation), ``history.json``,
``config.yaml`` (the full recipe) and with TensorBoard ``tb/``. ``resume=True`` continues
from ``checkpoint.pt`` to the same weights an uninterrupted run reaches (the batch of a
step depends on the step number alone; drop path draws from the restored torch RNG).

    uplift train --config amass_351 --corpus demo_out/corpus --out runs/pt
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tqdm import tqdm

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import write_atomic, write_json
from mocap_pipeline.loader import Corpus, PoseWindows

from .checkpoint import (
    CHECKPOINT_FORMAT,
    RunState,
    StopRequest,
    config_differences,
    ignore_sigint,
    load_checkpoint,
    save_checkpoint,
    set_rng_state,
    train_config,
)
from .data import StreamBatches, WindowStream, mirror
from .evaluate import JointInfo, ValidationSet, corpus_sequences, predict_centre
from .metrics import auc, mpjpe, n_mpjpe, p_mpjpe, pck, uplift_loss
from .model import ModelConfig, UpliftUpsample, num_parameters
from .recipe import (
    TrainConfig,
    config_to_mapping,
    ema_decay,
    load_recipe,
    lr_at,
    weight_decay_at,
)

__all__ = ["TrainConfig", "TrainingInterrupted", "evaluate", "finetune", "flip_batch",
           "load_checkpoint", "predict_centre", "pretrain", "resolve_device", "train"]


flip_batch = mirror  # the former name


class TrainingInterrupted(Exception):
    """Training stopped on request (Ctrl-C or a hook) after `step`; the checkpoint to
    continue from is `checkpoint`."""

    def __init__(self, step: int, checkpoint: Path) -> None:
        super().__init__(f"interrupted after step {step}; saved {checkpoint} (continue "
                         "with --resume)")
        self.step, self.checkpoint = step, checkpoint


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA when torch sees a GPU, else the CPU; ``cuda`` / ``cuda:N`` without
    CUDA is a ConfigError that says why."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else \
                f"built for CUDA {torch.version.cuda}, but no GPU is visible"
            raise ConfigError(f"device {name!r}: CUDA is not available (torch "
                              f"{torch.__version__} is {build}); use --device cpu or auto")
        index = int(name.split(":")[1]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"device {name!r}: only {torch.cuda.device_count()} GPU(s)")
    elif name != "cpu":
        raise ConfigError(f"device {name!r}: expected auto, cpu, cuda or cuda:N")
    return torch.device(name)


@torch.no_grad()
def evaluate(model: UpliftUpsample, loader, perm: torch.Tensor, device: str = "cpu",
             flip_average: bool = True, max_batches: int = 0, root: int = 0
             ) -> dict[str, float]:
    """Centre-frame MPJPE, N-MPJPE, P-MPJPE (mm), PCK at 150 mm and AUC (5:5:150 mm) over
    the batches of a PoseWindows loader (a quick score; the paper's protocol is
    ``uplift.evaluate.evaluate_sequences``); `root` is the joint set's root joint."""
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


# ------------------------------------------------------------------ training


def _log_line(row: dict) -> str:
    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return json.dumps({k: clean(v) for k, v in row.items()})


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ConfigError("TensorBoard logging needs the tensorboard package: pip install "
                          "'mocap-pipeline[train]' (or pip install tensorboard)") from None
    return SummaryWriter(str(out / "tb"))


def train(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig | None = None,
          init: str | Path | None = None, resume: bool = False, progress: bool = False,
          log: Callable[[str], None] | None = None, tensorboard: bool = False,
          on_step: Callable[[int], bool | None] | None = None,
          note: Callable[[str], None] | None = None) -> list[dict]:
    """Train on the corpus's ``cfg.train_split``, validating on ``cfg.val_split``.

    init: a checkpoint whose weights start the run (fine-tuning); resume: continue the run
    in `out_dir` from its ``checkpoint.pt`` (the config must match, except epochs,
    max_steps, workers and device). progress: a tqdm bar per epoch (loss, steps/s).
    log: called with one JSON line per epoch as it ends; note: with other messages
    (resuming, selection metric). on_step(step): called after each
    step; returning True stops the run like Ctrl-C (saves, raises TrainingInterrupted).
    Returns the history (one dict per epoch; validation scores in mm)."""
    cfg = copy.deepcopy(cfg or TrainConfig())
    cfg.check()
    out = Path(out_dir)
    device = resolve_device(cfg.device)
    say = log or (lambda _: None)
    tell = note or (lambda _: None)
    ckpt_path = out / "checkpoint.pt"
    saved = None
    if resume:
        if not ckpt_path.is_file():
            raise ConfigError(f"{ckpt_path}: nothing to resume (no checkpoint.pt)")
        saved = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if saved.get("format") != CHECKPOINT_FORMAT:
            raise ConfigError(f"{ckpt_path}: not a resumable training checkpoint")
        diff = config_differences(train_config(saved["train_config"], str(ckpt_path)), cfg)
        if diff:
            raise ConfigError(f"{ckpt_path}: the run was made with other values of "
                              f"{', '.join(diff)}; resume with the same config")
    elif ckpt_path.is_file():
        raise ConfigError(f"{out}: holds a training checkpoint already; continue it with "
                          "--resume or choose another output folder")

    torch.manual_seed(cfg.seed)
    spec = cfg.spec()
    corpus = Corpus(corpus_dir, cfg.train_split)
    if not corpus.num_clips:
        raise ConfigError(f"{corpus_dir}: no clips in split {cfg.train_split!r}")
    if cfg.shuffle == "global":  # random access to any window: every shard in memory,
        corpus.cache_shards = max(corpus.cache_shards, len(corpus.shards))
        for i in range(len(corpus.shards)):  # read before the workers fork (shared pages)
            corpus.shard_arrays(i)
    windows = PoseWindows(corpus, spec, train=True, centre_stride=cfg.centre_stride,
                          seed=cfg.seed)
    stream = WindowStream(windows, cfg.loaded_per_step, cfg.flip and not cfg.in_batch_flip,
                          cfg.shuffle, cfg.shards_at_once, cfg.seed)
    batches = StreamBatches(windows, stream, cfg.flip and cfg.in_batch_flip, corpus.flip_perm)
    joints = JointInfo(list(corpus.joint_names), int(corpus.root),
                       [int(i) for i in corpus.flip_perm])

    val_seqs, _ = corpus_sequences(corpus_dir, cfg.val_split)
    val = None
    best_metric = cfg.best_metric
    if not val_seqs:
        warnings.warn(f"{corpus_dir}: no clips in split {cfg.val_split!r}: no validation; "
                      "best.pt will be the last weights", stacklevel=2)
    else:
        val = ValidationSet(val_seqs, spec, cfg.in_strides, joints, cfg.val_centre_stride,
                            seed=cfg.seed)
        if best_metric == "auto":
            best_metric = "aw_mpjpe_mm" if val.actions else "mpjpe_mm"
        elif best_metric.startswith("aw_") and not val.actions:
            best_metric = best_metric[3:]  # as the authors: no actions, no AW
            tell(f"split {cfg.val_split!r} has no actions: selecting by {best_metric}")

    if init is not None:
        model = load_checkpoint(init, "cpu")
        mcfg = model.cfg
        if (mcfg.tokens, mcfg.num_joints) != (spec.tokens, len(corpus.joint_names)):
            raise ValueError(f"{init}: model takes {mcfg.tokens} frames x {mcfg.num_joints} "
                             f"joints; the windows have {spec.tokens} x "
                             f"{len(corpus.joint_names)}")
    else:
        mcfg = copy.deepcopy(cfg.model)
        mcfg.num_joints, mcfg.tokens = len(corpus.joint_names), spec.tokens
        model = UpliftUpsample(mcfg)
    model.to(device)
    ema = copy.deepcopy(model) if cfg.ema > 0 else None
    if ema is not None:
        ema.requires_grad_(False)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, eps=1e-8,
                            weight_decay=cfg.weight_decay / cfg.lr)
    amp_dtype = None
    if device.type == "cuda" and cfg.amp:
        amp_dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda") if amp_dtype == torch.float16 else None

    run = RunState()
    if saved is not None:
        model.load_state_dict(saved["raw_model"] if saved.get("raw_model") else saved["model"])
        if ema is not None:
            ema.load_state_dict(saved["model"])
        ts = saved["train_state"]
        opt.load_state_dict(ts["optimizer"])
        if scaler is not None and ts.get("scaler"):
            scaler.load_state_dict(ts["scaler"])
        run = RunState(saved["step"], ts["history"], ts["best"], *ts["epoch_loss"], ts["seconds"])
        set_rng_state(ts["rng"])
        tell(f"resuming after step {run.step}")
    out.mkdir(parents=True, exist_ok=True)
    config_text = yaml.safe_dump(config_to_mapping(cfg), sort_keys=False)
    write_atomic(out / "config.yaml", lambda tmp: tmp.write_text(config_text))
    writer = _tensorboard(out) if tensorboard else None

    parameters = num_parameters(model)
    centre, root, total = spec.tokens // 2, corpus.root, cfg.total_steps
    loader = torch.utils.data.DataLoader(
        batches, batch_size=None, sampler=range(run.step, total),
        num_workers=cfg.num_workers, pin_memory=device.type == "cuda",
        worker_init_fn=ignore_sigint if cfg.num_workers else None,
        generator=torch.Generator().manual_seed(cfg.seed))  # not the global torch RNG

    def end_epoch(epoch: int) -> None:
        e_model = ema or model
        scores = val.score(e_model, cfg.val_flip, cfg.batch_size, device) \
            if val is not None and (epoch % cfg.val_interval == 0 or run.step >= total) else {}
        steps_done = run.step - (epoch - 1) * cfg.steps_per_epoch
        row = {"epoch": epoch, "steps": run.step, "parameters": parameters,
               "lr": lr_at(cfg, run.step - 1), "weight_decay": weight_decay_at(cfg, run.step - 1),
               "train_loss_m": run.loss_sum / max(run.loss_count, 1),
               "seconds": round(run.seconds, 2),
               "steps_per_s": round(steps_done / run.seconds, 3) if run.seconds else None,
               **scores}
        if scores and best_metric in scores and (
                run.best is None or scores[best_metric] < run.best["value"]):
            run.best = {"metric": best_metric, "value": scores[best_metric], "epoch": epoch,
                        "step": run.step}
            _save_best(out, e_model, mcfg, joints, cfg, run, scores)
        elif val is None or not run.best:
            _save_best(out, e_model, mcfg, joints, cfg, run, scores)
        run.history.append(row)
        run.loss_sum, run.loss_count, run.seconds = 0.0, 0, 0.0
        write_json(out / "history.json", run.history)
        save_checkpoint(out, cfg, mcfg, joints, model, ema, opt, scaler, run, stream)
        say(_log_line(row))
        if writer is not None:
            for k, v in row.items():
                if isinstance(v, int | float) and k not in ("epoch", "parameters"):
                    writer.add_scalar(("val/" if k in scores else "train/") + k, v, epoch)
            writer.flush()

    bar = None
    try:
        with StopRequest() as stop:
            tick = time.perf_counter()
            model.train()
            for batch in loader:
                epoch = run.step // cfg.steps_per_epoch + 1
                if bar is None:
                    first = (epoch - 1) * cfg.steps_per_epoch
                    bar = tqdm(total=min(cfg.steps_per_epoch, total - first),
                               initial=run.step - first, desc=f"epoch {epoch}/{cfg.epochs}",
                               unit="step", disable=not progress, dynamic_ncols=True,
                               leave=False)
                set_step_rates(opt, cfg, run.step)
                p2 = batch["pose_2d"].to(device, non_blocking=True)
                mask = batch["keyframe_mask"].to(device, non_blocking=True)
                target = batch["pose_3d"].to(device, non_blocking=True)
                with torch.autocast(device.type, dtype=amp_dtype) if amp_dtype else \
                        contextlib.nullcontext():
                    seq, cen = model(p2, mask)
                loss = uplift_loss(seq.float(), cen.float(), target, centre, cfg.alpha, root)
                opt.zero_grad(set_to_none=True)
                if scaler is not None:
                    scaler.scale(loss).backward()
                    scaler.step(opt)
                    scaler.update()
                else:
                    loss.backward()
                    opt.step()
                if ema is not None:
                    _ema_update(ema, model, ema_decay(run.step, cfg.ema))
                run.step += 1
                run.loss_sum += float(loss.detach())
                run.loss_count += 1
                now = time.perf_counter()
                run.seconds += now - tick
                tick = now
                bar.update(1)
                bar.set_postfix(loss=f"{run.loss_sum / run.loss_count:.4f}")
                if run.step % cfg.steps_per_epoch == 0 or run.step >= total:
                    bar.close()
                    bar = None
                    end_epoch(epoch)
                    model.train()
                    tick = time.perf_counter()
                if (on_step is not None and on_step(run.step)) or stop.requested:
                    if run.step < total:
                        raise TrainingInterrupted(run.step, save_checkpoint(
                            out, cfg, mcfg, joints, model, ema, opt, scaler, run, stream))
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return run.history


def set_step_rates(opt: torch.optim.Optimizer, cfg: TrainConfig, step: int) -> None:
    """lr and weight decay of step `step` in every param group of a torch AdamW. Torch
    removes ``lr * weight_decay`` of each weight per step; the authors' (decoupled,
    tensorflow_addons) AdamW removes ``weight_decay`` itself, so torch gets
    ``weight_decay_at / lr_at``."""
    lr = lr_at(cfg, step)
    for group in opt.param_groups:
        group["lr"], group["weight_decay"] = lr, weight_decay_at(cfg, step) / lr


def _ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model, for every parameter and float buffer."""
    with torch.no_grad():
        for e, m in zip(ema.state_dict().values(), model.state_dict().values(), strict=True):
            if e.dtype.is_floating_point:
                e.mul_(decay).add_(m, alpha=1 - decay)
            else:
                e.copy_(m)


def _save_best(out: Path, model: torch.nn.Module, mcfg: ModelConfig, joints: JointInfo,
               cfg: TrainConfig, run: RunState, scores: dict) -> None:
    state = {"model": model.state_dict(), "model_config": asdict(mcfg), "joints": asdict(joints),
             "train_config": config_to_mapping(cfg), "step": run.step,
             "best": run.best, "scores": scores}
    write_atomic(out / "best.pt", lambda tmp: torch.save(state, tmp))


def pretrain(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig | None = None,
             init: str | Path | None = None, train_split: str | None = None,
             val_split: str | None = None, **kwargs: Any) -> list[dict]:
    """``train`` with the given splits (default: the config's, ``train`` / ``val``); the
    default config is ``TrainConfig()`` (the AMASS recipe). Writes ``checkpoint.pt``,
    ``best.pt`` and ``history.json`` to `out_dir`; returns the per-epoch history."""
    cfg = copy.deepcopy(cfg or TrainConfig())
    cfg.train_split = train_split or cfg.train_split
    cfg.val_split = val_split or cfg.val_split
    return train(corpus_dir, out_dir, cfg, init=init, **kwargs)


def finetune(checkpoint: str | Path, corpus_dir: str | Path, out_dir: str | Path,
             cfg: TrainConfig | None = None, val_split: str = "test",
             **kwargs: Any) -> list[dict]:
    """Fine-tune a pre-trained checkpoint on a target-dataset corpus (e.g. Human3.6M from
    ``mocap-pipeline h36m``), by default with the authors' fine-tuning recipe
    ``h36m_351_pt`` (3 epochs of 6,000 steps, lr 2e-5, weight decay 2e-6), validating
    and selecting on `val_split` (S9, S11: ``test``)."""
    cfg = copy.deepcopy(cfg or load_recipe("h36m_351_pt"))
    cfg.val_split = val_split
    return train(corpus_dir, out_dir, cfg, init=checkpoint, **kwargs)


def baseline_scores(corpus_dir: str | Path, cfg: TrainConfig, split: str = "val"
                      ) -> dict[str, float]:
    """Baselines for a learning check: validation MPJPE (mm) of the mean root-relative
    training pose and of the zero pose, on the centres of ``ValidationSet``."""
    train_seqs, joints = corpus_sequences(corpus_dir, cfg.train_split)
    rel = [s.pose_3d - s.pose_3d[:, joints.root: joints.root + 1] for s in train_seqs]
    mean_pose = np.concatenate(rel).mean(0)
    val_seqs, _ = corpus_sequences(corpus_dir, split)
    gts = np.concatenate([s.pose_3d[::cfg.val_centre_stride] for s in val_seqs])
    g = torch.from_numpy(gts.astype(np.float64))
    m = torch.from_numpy(np.broadcast_to(mean_pose, gts.shape).astype(np.float64))
    return {"mean_pose_mpjpe_mm": 1000 * float(mpjpe(m, g, joints.root)),
            "zero_pose_mpjpe_mm": 1000 * float(mpjpe(torch.zeros_like(g), g, joints.root))}


def main(argv: list[str] | None = None) -> int:
    """``python -m uplift.train ...`` = ``uplift train ...``."""
    from .cli import main as cli_main

    return cli_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
