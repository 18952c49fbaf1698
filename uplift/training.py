"""A training run's state and how it is built: ``setup`` makes a ``Training`` (model, EMA,
optimiser, AMP scaler, the batch of every step, validation windows and run state,
restored from ``checkpoint.pt`` on resume) for ``uplift.train.run_steps``;
``step_loader`` is the DataLoader of the steps still to run. Nothing here writes files.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.kinds import WORLD, manifest_kind
from mocap_pipeline.loader import Corpus, FreshViews, PoseWindows, ViewTally, WindowSpec
from mocap_pipeline.report.tables import read_manifest

from .checkpoint import (
    CorpusIdentity,
    RunState,
    check_same_corpus,
    checkpoint_config,
    ignore_sigint,
    load_checkpoint,
    read_resumable,
    restore,
    set_rng_state,
)
from .data import StreamBatches, WindowStream
from .distributed import SINGLE, Ranks
from .evaluate import JointInfo, ValidationSet, corpus_sequences
from .fresh_validation import FreshValidationSet
from .model import UpliftUpsample, num_parameters
from .optim import KerasAdamW
from .recipe import TrainConfig
from .refine import RefinedUplift, refine_stage, restore_refiner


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


@dataclass
class Training:
    """Everything a run holds from step to step (``setup`` builds it).

    cfg: the recipe. out: the output folder. device: where the model trains. model: the
    trained module (raw weights). ema: its EMA (None without ``cfg.ema``). opt: the
    optimiser (``build_optimizer``). scaler: the GradScaler of float16 AMP, else None.
    amp_dtype: the autocast dtype (None: float32). batches: item k is the batch of step
    k. joints: the corpus's joint set. val: the validation windows (None: no validation
    split). best_metric: the score ``best.pt`` is selected by (on ``cfg.val_split``). run:
    step, history, best, the epoch's sums. ranks: the processes of a data-parallel run
    (``SINGLE`` in one process); ``batches`` then builds this rank's share of a step.
    refined: with ``cfg.refine``, the frozen model and the refiner the steps train
    (``uplift.refine``; ``opt`` then holds the refiner's parameters), else None.
    corpus: what the run trains on (recorded in its checkpoints; a resume on another
    corpus is refused).
    """

    cfg: TrainConfig
    out: Path
    device: torch.device
    model: UpliftUpsample
    ema: UpliftUpsample | None
    opt: torch.optim.Optimizer
    scaler: torch.amp.GradScaler | None
    amp_dtype: torch.dtype | None
    batches: StreamBatches
    joints: JointInfo
    val: ValidationSet | None
    best_metric: str
    run: RunState = field(default_factory=RunState)
    ranks: Ranks = SINGLE
    refined: RefinedUplift | None = None
    corpus: CorpusIdentity | None = None


def setup(corpus_dir: str | Path, out_dir: str | Path, cfg: TrainConfig, *,
          init: str | Path | None = None, resume: bool = False,
          note: Callable[[str], None] | None = None, ranks: Ranks = SINGLE) -> Training:
    """A run ready for its first (or, with `resume`, its next) step; writes nothing. With
    fresh views (``cfg.views``) `note` is told the view rule and depth range, and the run
    state counts the drawn views (``RunState.views``).

    Parameters
    ----------
    corpus_dir : str or Path, the corpus folder (``cfg.train_split``, ``cfg.val_split``)
    out_dir : str or Path, the output folder; on resume it holds ``checkpoint.pt``
    cfg : TrainConfig (checked here: ``cfg.check``)
    init : checkpoint whose weights start the run (fine-tuning), or None
    resume : continue from ``out_dir/checkpoint.pt`` (its config must match)
    note : called with messages (resuming, selection metric)
    ranks : Ranks of a data-parallel run (``uplift.distributed``): this rank's device
        and share of every step; the windows a step loads must divide among them
    """
    cfg.check()
    ranks.check_share(cfg.loaded_per_step)
    out = Path(out_dir)
    device = ranks.device(cfg.device) if ranks.parallel else resolve_device(cfg.device)
    tell = note or (lambda _: None)
    saved = _resumable(out, cfg, resume)
    torch.manual_seed(cfg.seed)
    spec = cfg.spec()
    corpus = _training_corpus(corpus_dir, cfg)
    identity = CorpusIdentity.of(corpus)
    if saved is not None:
        check_same_corpus(saved, identity, out / "checkpoint.pt")
    batches = step_batches(corpus, cfg, view_device(cfg, device), ranks)
    joints = JointInfo.of_corpus(corpus)
    with warnings.catch_warnings():
        if not ranks.main:  # one voice: rank 0's (every rank finds the same split empty)
            warnings.simplefilter("ignore")
        val, best_metric = validation(corpus_dir, cfg, joints, tell)
    if val is not None:
        tell(f"validating on split {cfg.val_split!r}: best.pt is selected by {best_metric} "
             f"on it; checkpoint.pt holds the last weights")
    model = build_model(cfg, spec, len(joints.names), init).to(device)
    refined = refine_stage(model, cfg, joints.root, init, saved is not None) \
        if cfg.refine else None
    ema = copy.deepcopy(model) if cfg.ema > 0 else None
    if ema is not None:
        ema.requires_grad_(False)
    opt = build_optimizer(refined.refiner if refined else model, cfg)
    amp_dtype = _autocast_dtype(device, cfg)
    scaler = torch.amp.GradScaler("cuda") if amp_dtype == torch.float16 else None
    t = Training(cfg, out, device, model, ema, opt, scaler, amp_dtype, batches, joints, val,
                 best_metric, ranks=ranks, refined=refined, corpus=identity)
    if saved is not None:
        t.run = restore(saved, model, ema, opt, scaler, str(out / "checkpoint.pt"))
        if refined is not None:
            restore_refiner(refined, saved, str(out / "checkpoint.pt"))
        tell(f"resuming after step {t.run.step}")
    if ranks.parallel:
        _rank_rng(t, saved, tell)
    views = batches.dataset.views
    if views is not None:
        if t.run.views is None:
            t.run.views = ViewTally(views.rig_range_m)
        tell(views_note(views))
    return t


def start_lines(t: Training, corpus_dir: str | Path) -> list[str]:
    """What a run says before its first step: the model and where it runs, the windows,
    the schedule, the validation.

    Parameters
    ----------
    t : Training from ``setup``
    corpus_dir : the corpus folder (as the user named it)
    """
    cfg, m = t.cfg, t.model.cfg
    windows = len(t.batches.dataset)
    mirrors = " (each followed by its mirror)" if cfg.flip and cfg.in_batch_flip else ""
    passes = cfg.total_steps * cfg.loaded_per_step / max(windows, 1)
    lines = [
        f"model: {num_parameters(t.model):,} parameters ({m.tokens} tokens x {m.num_joints} "
        f"joints, d_joint {m.d_joint}, d_temp {m.d_temp}, blocks {m.spatial_blocks} spatial "
        f"+ {m.temporal_blocks} temporal + {m.strided_blocks} strided); device {t.device}, "
        f"precision {cfg.precision}",
        f"windows: {windows:,} per pass of split {cfg.train_split!r} of {corpus_dir} (N = "
        f"{cfg.frames}, s_out {cfg.out_stride}, s_in {list(cfg.in_strides)}, a centre "
        f"every {cfg.centre_stride} frame(s), views {cfg.views}); {cfg.loaded_per_step} "
        f"loaded per step{mirrors}, batch {cfg.batch_size}",
        f"steps: {cfg.total_steps:,} ({cfg.epochs} epochs of {cfg.steps_per_epoch:,}, "
        f"{passes:.1f} passes), lr {cfg.lr:g} x {cfg.lr_decay:g} per epoch, optimizer "
        f"{cfg.optimizer}, loss_root {cfg.loss_root}, ema {cfg.ema:g}"
        + (f"; resuming after step {t.run.step:,}" if t.run.step else ""),
    ]
    if t.refined is not None:
        lines.append(f"refinement: trained with the model frozen: "
                     f"{t.refined.refiner.describe()}")
    if t.val is not None:
        lines.append(f"validation: {len(t.val):,} windows of split {cfg.val_split!r} every "
                     f"{cfg.val_interval} epoch(s) and at the end")
    return lines


def views_note(views: FreshViews) -> str:
    """One line on the fresh views of a run: rule, floor rule, root depth range against
    the rig's own, where they are computed."""
    rule = views.rule
    own = "{:.2f}-{:.2f} m".format(*views.rig_range_m)
    if rule.rule == "authors":
        return (f"fresh views: rule authors (a camera of rig {views.rig.name!r} per window "
                f"and pass, no placement; the rig's own root depths {own}), on "
                f"{views.device}")
    depth = "{:.2f}-{:.2f} m".format(*rule.root_depth_m)
    return (f"fresh views: rule in_view, floor {rule.floor}, root depths {depth} (the "
            f"rig's own: {own}), {rule.attempts} attempts x {rule.candidates} floor points, "
            f"unplaced windows take the least-violating candidate and are counted "
            f"(view_unplaced), on {views.device}")


def view_device(cfg: TrainConfig, device: torch.device) -> torch.device:
    """Where fresh views are computed: ``cfg.view_device``, "auto" being the training
    device when batches are built in the main process (no loader workers), else the
    CPU (CUDA is not for forked workers)."""
    if cfg.view_device == "auto":
        return device if cfg.num_workers == 0 else torch.device("cpu")
    return resolve_device(cfg.view_device)


def _resumable(out: Path, cfg: TrainConfig, resume: bool) -> dict | None:
    """The checkpoint to resume from (None: a new run), checked before the corpus is read;
    a new run refuses a folder that holds one."""
    if resume:
        return read_resumable(out / "checkpoint.pt", cfg)
    if (out / "checkpoint.pt").is_file():
        raise ConfigError(f"{out}: holds a training checkpoint already; continue it with "
                          "--resume or choose another output folder")
    return None


def _training_corpus(corpus_dir: str | Path, cfg: TrainConfig) -> Corpus:
    """The training split; with the global shuffle every shard read now, before the
    loader's workers fork (they then share its pages)."""
    corpus = Corpus(corpus_dir, cfg.train_split, world=cfg.views == "fresh")
    if not corpus.num_clips:
        raise ConfigError(f"{corpus_dir}: no clips in split {cfg.train_split!r}")
    if cfg.shuffle == "global":  # random access to any window: every shard in memory
        corpus.cache_shards = max(corpus.cache_shards, len(corpus.shards))
        for i in range(len(corpus.shards)):
            corpus.shard_arrays(i)
    return corpus


def _rank_rng(t: Training, saved: dict | None, tell: Callable[[str], None]) -> None:
    """Each rank its own torch RNG (drop path draws per sample): rank 0 keeps the run's
    seed, as one process; on resume each rank takes its saved state, and a resume on
    another number of ranks draws ranks > 0 anew from (seed, rank, step)."""
    states = (saved or {}).get("train_state", {}).get("rank_rng")
    same = isinstance(states, list) and len(states) == t.ranks.world
    if saved is not None and not same:
        tell(f"the checkpoint was written by {len(states) if isinstance(states, list) else 1} "
             f"process(es), this run has {t.ranks.world}: ranks > 0 draw drop path anew "
             "(the data order and the global batch of every step are unchanged)")
    if t.ranks.rank == 0:
        return
    if saved is not None and same:
        set_rng_state(states[t.ranks.rank])
        return
    seed = np.random.SeedSequence([t.cfg.seed, t.ranks.rank, t.run.step])
    torch.manual_seed(int(seed.generate_state(1, np.uint64)[0] >> 1))


def step_batches(corpus: Corpus, cfg: TrainConfig,
                 views_on: torch.device | str = "cpu", ranks: Ranks = SINGLE
                 ) -> StreamBatches:
    """The batch of every step in the authors' order (``uplift.data``).

    Parameters
    ----------
    corpus : Corpus, the training split (opened with ``world=True`` for fresh views)
    cfg : TrainConfig (window spec, centre stride, batch size, flips, shuffle, seed,
        phase_draw, views)
    views_on : device fresh views are computed on (``view_device``)
    ranks : Ranks; this rank's share of every step (``WindowStream``)
    """
    windows = PoseWindows(corpus, cfg.spec(), train=True, centre_stride=cfg.centre_stride,
                          seed=cfg.seed, views=cfg.views, view_rule=cfg.view_rule,
                          view_root_depth_m=tuple(cfg.view_root_depth_m) or None,
                          view_device=views_on)
    stream = WindowStream(windows, cfg.loaded_per_step, cfg.flip and not cfg.in_batch_flip,
                          cfg.shuffle, cfg.shards_at_once, cfg.seed, rank=ranks.rank,
                          world=ranks.world)
    return StreamBatches(windows, stream, cfg.flip and cfg.in_batch_flip, corpus.flip_perm,
                         cfg.phase_draw)


def validation(corpus_dir: str | Path, cfg: TrainConfig, joints: JointInfo,
               note: Callable[[str], None]) -> tuple[ValidationSet | None, str]:
    """(the validation windows of ``cfg.val_split``, the metric ``best.pt`` is selected by);
    a split without clips warns and gives (None, ``cfg.best_metric``).

    Parameters
    ----------
    corpus_dir : the corpus folder
    cfg : TrainConfig (val_split, in_strides, val_centre_stride, best_metric, seed)
    joints : the corpus's joint set
    note : told when the metric falls back from AW-MPJPE (no actions in the split)
    """
    best_metric = cfg.best_metric
    val: ValidationSet | FreshValidationSet
    if manifest_kind(read_manifest(corpus_dir)) == WORLD:  # no stored views: draw them
        val = FreshValidationSet(corpus_dir, cfg.val_split, cfg.spec(), cfg.val_centre_stride,
                                 cfg.seed, view_rule=cfg.view_rule,
                                 view_root_depth_m=tuple(cfg.view_root_depth_m) or None)
        if not len(val):
            warnings.warn(f"{corpus_dir}: no sequences in split {cfg.val_split!r}: no "
                          "validation; best.pt will be the last weights", stacklevel=4)
            return None, best_metric
        note(f"validating on split {cfg.val_split!r} of a world corpus: {len(val)} windows, "
             f"each with one view drawn by the {cfg.view_rule} rule (seed {cfg.seed})")
    else:
        val_seqs, _ = corpus_sequences(corpus_dir, cfg.val_split)
        if not val_seqs:
            warnings.warn(f"{corpus_dir}: no clips in split {cfg.val_split!r}: no "
                          "validation; best.pt will be the last weights", stacklevel=4)
            return None, best_metric
        val = ValidationSet(val_seqs, cfg.spec(), cfg.in_strides, joints,
                            cfg.val_centre_stride, seed=cfg.seed)
    if best_metric == "auto":
        best_metric = "aw_mpjpe_mm" if val.actions else "mpjpe_mm"
    elif best_metric.startswith("aw_") and not val.actions:
        best_metric = best_metric[3:]  # as the authors: no actions, no AW
        note(f"split {cfg.val_split!r} has no actions: selecting by {best_metric}")
    return val, best_metric


def build_model(cfg: TrainConfig, spec: WindowSpec, num_joints: int,
                init: str | Path | None = None) -> UpliftUpsample:
    """The model to train, on the CPU: ``cfg.model`` for `spec`'s tokens and
    `num_joints` joints, or the weights of checkpoint `init`, which must take that shape
    (else a ConfigError naming the file and the fix).

    Parameters
    ----------
    cfg : TrainConfig (its ``model`` and window keys)
    spec : WindowSpec of the training windows (tokens M)
    num_joints : joints J of the corpus
    init : a ``checkpoint.pt`` (last weights) / ``best.pt`` (best on its run's
        ``val_split``) to start from, or None
    """
    if init is None:
        mcfg = copy.deepcopy(cfg.model)
        mcfg.num_joints, mcfg.tokens = num_joints, spec.tokens
        mcfg.check()
        return UpliftUpsample(mcfg)
    model = load_checkpoint(init, "cpu")
    mcfg = model.cfg
    if (mcfg.tokens, mcfg.num_joints) != (spec.tokens, num_joints):
        saved = checkpoint_config(init)
        fits = (f"--set frames={saved.frames} --set out_stride={saved.out_stride} (its "
                "training windows), or no --config (uplift finetune then takes the "
                "checkpoint's model and windows)") if saved is not None else \
            "the frames and out_stride the checkpoint was trained with"
        raise ConfigError(f"{init}: key model_config: the model takes {mcfg.tokens} tokens "
                          f"x {mcfg.num_joints} joints; the windows have {spec.tokens} x "
                          f"{num_joints} (frames {spec.frames}, out_stride "
                          f"{spec.out_stride}): use {fits}, on a corpus of its joint set")
    return model


def build_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """The optimiser of ``cfg.optimizer`` over `model`'s parameters: ``authors``
    (``KerasAdamW``: their tensorflow_addons AdamW, eps 1e-8 as their train.py passes) or
    ``torch`` (torch's AdamW, eps 1e-8). Rates are set per step (``set_step_rates``)."""
    if cfg.optimizer == "authors":
        return KerasAdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, eps=1e-8,
                             weight_decay=cfg.weight_decay / cfg.lr)


def _autocast_dtype(device: torch.device, cfg: TrainConfig) -> torch.dtype | None:
    """The autocast dtype of ``cfg.precision`` on `device`: None for fp32 (the authors'
    precision, the default), bfloat16 for bf16, float16 for fp16 (CUDA only). A request
    the device cannot serve is a ConfigError naming the key."""
    if cfg.precision == "fp32":
        return None
    if cfg.precision == "fp16":
        if device.type != "cuda":
            raise ConfigError(f"precision: fp16 needs a CUDA device (got {device}); use "
                              "precision: bf16 or fp32")
        return torch.float16
    if device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise ConfigError(f"precision: bf16: {device} has no bfloat16 support; use "
                          "precision: fp16 or fp32")
    return torch.bfloat16


def step_loader(t: Training) -> torch.utils.data.DataLoader:
    """The batches of steps ``t.run.step`` to the last, built by ``cfg.num_workers``
    workers (whole batches per item; Ctrl-C left to the main process)."""
    cfg = t.cfg
    views = t.batches.dataset.views
    on_cpu = views is None or views.device.type == "cpu"  # GPU views: already on the GPU
    return torch.utils.data.DataLoader(
        t.batches, batch_size=None, sampler=range(t.run.step, cfg.total_steps),
        num_workers=cfg.num_workers, pin_memory=t.device.type == "cuda" and on_cpu,
        worker_init_fn=ignore_sigint if cfg.num_workers else None,
        generator=torch.Generator().manual_seed(cfg.seed))  # not the global torch RNG
