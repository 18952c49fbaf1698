"""Train the uplifting model on a mocap-pipeline corpus with the authors' recipe.

The recipe (``uplift.recipe``, shipped as ``uplift/configs/*.yaml``): the authors' AdamW
as Keras steps it (``uplift.optim``; decoupled weight decay), lr and weight decay
multiplied by 0.99 every 6,000 steps (one "epoch"), fp32, loss 0.5 * sequence error + 0.5
* centre error against the root-relative ground truth (the prediction is not made
root-relative, as theirs), input strides and key-frame phases drawn per window, flips
in-batch (each loaded window followed by its mirror) or as separate samples, an optional
EMA of the weights with the authors' warm-up. Batches come in the authors' order
(``uplift.data``): pass after pass over all windows, each pass one shuffle, every window
used once per pass. Validation (``uplift.evaluate.ValidationSet``) every ``val_interval``
epochs on ``val_split`` selects ``best.pt`` by ``best_metric`` (AW-MPJPE on Human3.6M,
MPJPE otherwise). The Human3.6M recipes validate on split ``test`` (S9 / S11, the test
subjects), so their ``best.pt`` is selected on the test set; the authors report the last
weights (``checkpoint.pt``), which ``uplift evaluate --checkpoint RUN`` scores for them
(``eval_weights: last``).

Files in the output folder: ``checkpoint.pt`` (everything needed to continue: model,
EMA, optimiser, AMP scaler, step, RNG states, history; written at every epoch end and on
Ctrl-C), ``best.pt`` (the evaluated weights of the best validation on ``val_split``; its
``best`` entry names the metric and the split), ``history.json``,
``config.yaml`` (the full recipe) and with TensorBoard ``tb/``. With fresh views
(``views: fresh``) every epoch's row also counts the drawn views: ``view_rows``,
``view_unplaced`` (windows the in_view rule could not place; they took the
least-violating candidate), its share and the run's totals, and the root depths against
the rig's own range (shares below / inside / above, percentiles 5 / 50 / 95).
``resume=True`` continues from ``checkpoint.pt`` to the same weights an uninterrupted
run reaches (the batch of a step depends on the step number alone, fresh views
included; drop path draws from the restored torch RNG).

    uplift train --config amass_351 --corpus demo_out/corpus --out runs/pt

One loop of small steps, so that data parallelism or another source of batches wraps it
rather than forks it: ``uplift.training.setup`` builds a ``Training`` (model, EMA,
optimiser, AMP scaler, step batches, validation set, run state; on resume
``checkpoint.restore``) and ``step_loader`` the DataLoader of the remaining steps;
``run_steps`` takes any iterable of batches and runs, per step, ``set_step_rates``,
``train_step`` (forward, loss, backward, optimiser step) on the module it is given (the
model, or a data-parallel wrapper of it) and ``update_ema``, and at every epoch end
``end_epoch`` (validation, ``best.pt``, history, ``checkpoint.pt``, the log line).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import write_atomic, write_json
from mocap_pipeline.loader import ViewTally

from .baselines import corpus_baselines, run_baselines
from .checkpoint import (
    RunState,
    StopRequest,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    write_checkpoint,
)
from .data import mirror
from .distributed import SINGLE, Ranks
from .evaluate import evaluate, predict_centre
from .figures import write_learning_curve
from .metrics import uplift_loss
from .model import num_parameters
from .optim import KerasAdamW
from .progress import Progress
from .recipe import (
    TrainConfig,
    config_to_mapping,
    ema_decay,
    load_recipe,
    lr_at,
    weight_decay_at,
)
from .refine import job_refinement, refine_entries, refine_loss
from .training import Training, resolve_device, setup, start_lines, step_loader

__all__ = ["Training", "TrainConfig", "TrainingInterrupted", "end_epoch", "evaluate",
           "finetune", "flip_batch", "load_checkpoint", "predict_centre", "pretrain",
           "resolve_device", "run_steps", "setup", "step_loader", "train", "train_step",
           "update_ema"]


flip_batch = mirror  # the former name


class TrainingInterrupted(Exception):
    """Training stopped on request (Ctrl-C or a hook) after `step`; the checkpoint to
    continue from is `checkpoint`."""

    def __init__(self, step: int, checkpoint: Path) -> None:
        super().__init__(f"interrupted after step {step}; saved {checkpoint} (continue "
                         "with --resume)")
        self.step, self.checkpoint = step, checkpoint


# ------------------------------------------------------------------ steps and epochs


def train_step(model: torch.nn.Module, opt: torch.optim.Optimizer,
               scaler: torch.amp.GradScaler | None, batch: dict[str, torch.Tensor],
               cfg: TrainConfig, *, root: int, amp_dtype: torch.dtype | None = None
               ) -> torch.Tensor:
    """One optimiser step on one batch: forward (under autocast with `amp_dtype`), the
    loss ``uplift_loss`` in float32, backward and the step (through `scaler` when given).
    Returns the loss (0-d, detached). The lr of the step is set before
    (``set_step_rates``); the EMA is updated after (``update_ema``).

    Parameters
    ----------
    model : the module to run (the model, or a data-parallel wrapper of it); the batch
        goes to the device of its parameters
    opt : the optimiser of its parameters; scaler : float16 AMP GradScaler or None
    batch : ``pose_2d`` (B, M, J, 2), ``keyframe_mask`` (B, M) bool, ``pose_3d``
        (B, M, J, 3) root-relative metres
    cfg : TrainConfig (``alpha``: sequence and centre loss weights; ``loss_root``)
    root : int, the root joint; amp_dtype : autocast dtype or None (float32)
    """
    if cfg.refine:  # model: a RefinedUplift (or its wrapper); only the refiner learns
        loss = refine_loss(model, batch, root=root, amp_dtype=amp_dtype)
    else:
        loss = _uplift_batch_loss(model, batch, cfg, root, amp_dtype)
    opt.zero_grad(set_to_none=True)
    if scaler is not None:
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
    else:
        loss.backward()
        opt.step()
    return loss.detach()


def _uplift_batch_loss(model: torch.nn.Module, batch: dict[str, torch.Tensor],
                       cfg: TrainConfig, root: int, amp_dtype: torch.dtype | None
                       ) -> torch.Tensor:
    """The forward pass and ``uplift_loss`` of ``train_step``."""
    device = next(model.parameters()).device
    p2 = batch["pose_2d"].to(device, non_blocking=True)
    mask = batch["keyframe_mask"].to(device, non_blocking=True)
    target = batch["pose_3d"].to(device, non_blocking=True)
    with torch.autocast(device.type, dtype=amp_dtype) if amp_dtype else \
            contextlib.nullcontext():
        seq, cen = model(p2, mask)
    return uplift_loss(seq.float(), cen.float(), target, target.shape[1] // 2, cfg.alpha,
                       root, loss_root=cfg.loss_root)


def count_views(run: RunState, batch: dict[str, torch.Tensor], ranks: Ranks = SINGLE
                ) -> None:
    """Add a step's fresh views (rows, unplaced rows, centre root depths; every rank's
    share of it) to the epoch's tally and the run's totals (nothing for stored views)."""
    if run.views is None or "view_unplaced" not in batch:
        return
    shares = ranks.gather((batch["view_unplaced"].cpu().numpy(),
                           batch["view_root_depth_m"].cpu().numpy()))
    unplaced = np.concatenate([u for u, _ in shares])
    run.views.add(unplaced, np.concatenate([d for _, d in shares]))
    run.view_totals = [run.view_totals[0] + len(unplaced),
                       run.view_totals[1] + int(unplaced.sum())]


def set_step_rates(opt: torch.optim.Optimizer, cfg: TrainConfig, step: int) -> None:
    """lr and weight decay of step `step` (``lr_at``, ``weight_decay_at``) in the
    optimiser. The authors' (decoupled, tensorflow_addons) AdamW removes ``weight_decay``
    of each weight per step: ``KerasAdamW`` takes it as it is; torch's AdamW removes
    ``lr * weight_decay``, so it gets ``weight_decay_at / lr_at``."""
    lr, wd = lr_at(cfg, step), weight_decay_at(cfg, step)
    if isinstance(opt, KerasAdamW):
        opt.set_rates(lr, wd)
        return
    for group in opt.param_groups:
        group["lr"], group["weight_decay"] = lr, wd / lr


def update_ema(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model, for every parameter and float buffer."""
    with torch.no_grad():
        for e, m in zip(ema.state_dict().values(), model.state_dict().values(), strict=True):
            if e.dtype.is_floating_point:
                e.mul_(decay).add_(m, alpha=1 - decay)
            else:
                e.copy_(m)


def run_steps(t: Training, batches: Iterable[dict[str, torch.Tensor]], *,
              module: torch.nn.Module | None = None, progress: bool | Progress = False,
              log: Callable[[str], None] | None = None, writer: Any = None,
              on_step: Callable[[int], bool | None] | None = None) -> None:
    """Train on `batches` (those of steps ``t.run.step`` on): per step the rates, a
    ``train_step`` and the EMA update; ``end_epoch`` at every epoch end. Ctrl-C (first
    press) or `on_step` returning True stops after the step: the checkpoint is saved and
    TrainingInterrupted raised.

    Parameters
    ----------
    t : Training from ``setup``
    batches : an iterable of step batches (``step_loader(t)``)
    module : what the steps run (default ``t.model``; a data-parallel wrapper of it: the
        EMA and checkpoints keep ``t.model``'s weights and keys)
    progress : a Progress (a bar, or lines every few seconds), or True for a tqdm bar per
        epoch; log : called with each epoch's JSON line
    writer : a TensorBoard SummaryWriter or None
    on_step : called with the number of steps done after each step (before that step's
        epoch end); in a data-parallel run True on any rank stops every rank there
    """
    cfg, run, total = t.cfg, t.run, t.cfg.total_steps
    module = module or t.refined or t.model
    bar = progress if isinstance(progress, Progress) else Progress(bar=bool(progress))
    try:
        with StopRequest() as stop:
            tick = time.perf_counter()
            module.train()
            for batch in batches:
                epoch = run.step // cfg.steps_per_epoch + 1
                _open_epoch(bar, cfg, epoch, run.step)
                set_step_rates(t.opt, cfg, run.step)
                loss = train_step(module, t.opt, t.scaler, batch, cfg, root=t.joints.root,
                                  amp_dtype=t.amp_dtype)
                if t.ema is not None:
                    update_ema(t.ema, t.model, ema_decay(run.step, cfg.ema))
                run.step += 1
                count_views(run, batch, t.ranks)
                asked = stop.requested or (on_step is not None and bool(on_step(run.step)))
                loss_m, stopping = t.ranks.step_end(loss, asked)  # every rank stops together
                run.loss_sum += loss_m
                run.loss_count += 1
                now = time.perf_counter()
                run.seconds += now - tick
                tick = now
                bar.update(1, f"loss {run.loss_sum / run.loss_count:.4f}")
                if run.step % cfg.steps_per_epoch == 0 or run.step >= total:
                    bar.close()
                    end_epoch(t, epoch, log=log, writer=writer, progress=bar)
                    module.train()
                    tick = time.perf_counter()
                if (stopping or (stop.requested and not t.ranks.parallel)) and \
                        run.step < total:
                    raise TrainingInterrupted(run.step, _save(t))
    finally:
        bar.close()


def _open_epoch(progress: Progress, cfg: TrainConfig, epoch: int, step: int) -> None:
    """The progress of epoch `epoch` (steps done: `step` in all), unless it is shown."""
    if progress.active:
        return
    first = (epoch - 1) * cfg.steps_per_epoch
    progress.start(f"epoch {epoch}/{cfg.epochs}",
                   min(cfg.steps_per_epoch, cfg.total_steps - first), "step", step - first)


def end_epoch(t: Training, epoch: int, *, log: Callable[[str], None] | None = None,
              writer: Any = None, progress: Progress | None = None) -> dict[str, Any]:
    """The end of epoch `epoch`: validation (every ``val_interval`` epochs and at the end)
    of the evaluated weights (the EMA when kept), ``best.pt`` (selected on
    ``cfg.val_split``), the history row (returned; also in ``history.json``),
    ``checkpoint.pt``, the log line and TensorBoard scalars.

    Parameters
    ----------
    t : Training after the epoch's last step
    epoch : int, 1-based
    log : called with the row as one JSON line; writer : SummaryWriter or None
    progress : shows the validation's windows as they are scored (None: silent)
    """
    cfg, run = t.cfg, t.run
    evaluated = t.ema or t.model
    due = epoch % cfg.val_interval == 0 or run.step >= cfg.total_steps
    scores = _validate(t, evaluated, epoch, progress) if t.val is not None and due else {}
    steps_done = run.step - (epoch - 1) * cfg.steps_per_epoch
    row = {"epoch": epoch, "steps": run.step, "parameters": num_parameters(t.model),
           "lr": lr_at(cfg, run.step - 1), "weight_decay": weight_decay_at(cfg, run.step - 1),
           "train_loss_m": run.loss_sum / max(run.loss_count, 1),
           "seconds": round(run.seconds, 2),
           "steps_per_s": round(steps_done / run.seconds, 3) if run.seconds else None,
           **_view_fields(run), **scores}
    if t.refined is not None:  # what a refinement run trains (``parameters``: the model's)
        row["refiner_parameters"] = num_parameters(t.refined.refiner)
    if scores and t.best_metric in scores and (
            run.best is None or scores[t.best_metric] < run.best["value"]):
        run.best = {"metric": t.best_metric, "value": scores[t.best_metric], "epoch": epoch,
                    "step": run.step}
        _save_best(t, evaluated, scores)
    elif t.val is None or not run.best:
        _save_best(t, evaluated, scores)
    run.history.append(row)
    run.loss_sum, run.loss_count, run.seconds = 0.0, 0, 0.0
    if t.ranks.main:
        write_json(t.out / "history.json", run.history)
    _save(t)
    if log is not None:
        log(_log_line(row))
    if writer is not None:
        for k, v in row.items():
            if isinstance(v, int | float) and k not in _NOT_SCALARS:
                writer.add_scalar(("val/" if k in scores else "train/") + k, v, epoch)
        writer.flush()
    return row


def _validate(t: Training, model: torch.nn.Module, epoch: int,
              progress: Progress | None) -> dict[str, float]:
    """The validation scores of `model` (mm), its windows shown as they are scored."""
    progress = progress or Progress(bar=False)
    progress.start(f"validation after epoch {epoch}", len(t.val), "window")
    try:
        # a refinement runs on stored views (TrainConfig.check), so on a ValidationSet
        refine = {"post": job_refinement(t.refined.refiner, t.val.spec)} if t.refined else {}
        return t.val.score(model, t.cfg.val_flip, t.cfg.batch_size, t.device,
                           on_batch=progress.update, ranks=t.ranks, **refine)
    finally:
        progress.close()


def _view_fields(run: RunState) -> dict[str, Any]:
    """The epoch's fresh-view figures for its row (``ViewTally.summary``: rows, unplaced
    and its share, root depths against the rig's own range, percentiles) and the run's
    totals so far; the epoch's tally starts again. Empty for stored views."""
    if run.views is None:
        return {}
    fields = run.views.summary()
    fields["view_rows_total"], fields["view_unplaced_total"] = run.view_totals
    run.views = ViewTally(run.views.range_m)
    return fields


def _save(t: Training) -> Path:
    """``checkpoint.pt``, written by rank 0 (every rank calls it: the ranks' RNG states
    are gathered into it)."""
    rank_rng = t.ranks.gather(rng_state()) if t.ranks.parallel else None
    path = t.out / "checkpoint.pt"
    if t.ranks.main:
        save_checkpoint(t.out, t.cfg, t.model.cfg, t.joints, t.model, t.ema, t.opt,
                        t.scaler, t.run, t.batches.stream, rank_rng=rank_rng,
                        extra=refine_entries(t.refined), corpus=t.corpus)
    return path


def _save_best(t: Training, model: torch.nn.Module, scores: dict) -> None:
    if not t.ranks.main:
        return
    state = {"model": model.state_dict(), "model_config": asdict(t.model.cfg),
             "joints": asdict(t.joints), "train_config": config_to_mapping(t.cfg),
             "step": t.run.step, "best": t.run.best, "scores": scores,
             **refine_entries(t.refined),
             "corpus": asdict(t.corpus) if t.corpus is not None else None}
    write_checkpoint(t.out / "best.pt", state)


#: history row entries that are no curves
_NOT_SCALARS = ("epoch", "parameters", "refiner_parameters")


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


# ------------------------------------------------------------------ the run


def train(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig | None = None,
          init: str | Path | None = None, resume: bool = False,
          progress: bool | Progress = False,
          log: Callable[[str], None] | None = None, tensorboard: bool = False,
          on_step: Callable[[int], bool | None] | None = None,
          note: Callable[[str], None] | None = None, ranks: Ranks = SINGLE) -> list[dict]:
    """Train on the corpus's ``cfg.train_split``, validating on ``cfg.val_split``:
    ``setup``, ``config.yaml``, then ``run_steps`` over ``step_loader``.

    Parameters
    ----------
    corpus_dir : str or Path, the corpus folder
    out_dir : str or Path, the output folder (see the module docstring)
    cfg : TrainConfig, default ``TrainConfig()`` (the AMASS recipe)
    init : a checkpoint whose weights start the run (fine-tuning), or None
    resume : continue the run in `out_dir` from its ``checkpoint.pt`` (the config must
        match, except epochs, max_steps, workers and device)
    progress : True for a tqdm bar per epoch (loss, steps/s), or a Progress (a bar, or a
        line every few seconds where there is no terminal)
    log : called with one JSON line per epoch as it ends
    tensorboard : write TensorBoard logs to ``out_dir/tb`` (the ``train`` extra)
    on_step : called with the step count after each step; returning True stops the run
        like Ctrl-C (saves, raises TrainingInterrupted)
    note : called with other messages (resuming, selection metric)
    ranks : the processes of a data-parallel run (``uplift.distributed.Ranks.from_env``
        under torchrun): each trains on its share of every step's windows; rank 0 alone
        writes files, logs and shows progress

    Returns
    -------
    list of dict, the history: one row per epoch (validation scores in mm).
    """
    cfg = copy.deepcopy(cfg or TrainConfig())
    if not ranks.main:  # one voice: rank 0's
        progress, log, tensorboard, note = False, None, False, None
    t = setup(corpus_dir, out_dir, cfg, init=init, resume=resume, note=note, ranks=ranks)
    t.out.mkdir(parents=True, exist_ok=True)
    if note is not None:
        for line in start_lines(t, corpus_dir):
            note(line)
        base = run_baselines(t)   # saved in the run folder: the learning curve draws them
        if base is not None:
            note(f"baselines on the validation centres: the mean training pose "
                 f"{base['mean_pose_mpjpe_mm']:.1f} mm, the zero pose "
                 f"{base['zero_pose_mpjpe_mm']:.1f} mm (MPJPE)")
    if ranks.main:
        config_text = yaml.safe_dump(config_to_mapping(cfg), sort_keys=False)
        write_atomic(t.out / "config.yaml", lambda tmp: tmp.write_text(config_text))
    writer = _tensorboard(t.out) if tensorboard else None
    try:
        run_steps(t, step_loader(t), module=ranks.wrap(t.refined or t.model, t.device),
                  progress=progress, log=log, writer=writer, on_step=on_step)
    except TrainingInterrupted:
        if ranks.main:
            write_learning_curve(t, note)
        raise
    finally:
        if writer is not None:
            writer.close()
    if ranks.main:
        write_learning_curve(t, note)
    return t.run.history


def pretrain(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig | None = None,
             init: str | Path | None = None, train_split: str | None = None,
             val_split: str | None = None, **kwargs: Any) -> list[dict]:
    """``train`` with the given splits (default: the config's, ``train`` / ``val``); the
    default config is ``TrainConfig()`` (the AMASS recipe). Writes ``checkpoint.pt``,
    ``best.pt`` (selected on `val_split`) and ``history.json`` to `out_dir`; returns the
    per-epoch history.

    Parameters
    ----------
    corpus_dir, out_dir, cfg, init : as for ``train``
    train_split, val_split : str or None (None: the config's)
    kwargs : the other keyword arguments of ``train``
    """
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
    and selecting on `val_split` (S9, S11: ``test``).

    Parameters
    ----------
    checkpoint : str or Path, the pre-trained ``checkpoint.pt`` (last weights) /
        ``best.pt`` (best on the pre-training's val split)
    corpus_dir, out_dir : as for ``train``
    cfg : TrainConfig or None (None: ``h36m_351_pt``)
    val_split : str, the split validated and selected on
    kwargs : the other keyword arguments of ``train``
    """
    cfg = copy.deepcopy(cfg or load_recipe("h36m_351_pt"))
    cfg.val_split = val_split
    return train(corpus_dir, out_dir, cfg, init=checkpoint, **kwargs)


def baseline_scores(corpus_dir: str | Path, cfg: TrainConfig, split: str = "val"
                    ) -> dict[str, float]:
    """Baselines for a learning check: validation MPJPE (mm) of the mean root-relative
    training pose and of the zero pose (``uplift.baselines.corpus_baselines``)."""
    return corpus_baselines(corpus_dir, cfg, split)
