"""The training recipe: one dataclass, the paper's recipes as strict YAML files, overrides.

The authors' configs (``config/amass_351.json``, ``h36m_351.json``, ``h36m_351_pt.json``,
``h36m_81.json`` of github.com/goldbricklemon/uplift-upsample-3dhpe) ship as
``uplift/configs/<name>.yaml`` with this package's key names. What their code does and
this module reproduces:

- An "epoch" is ``steps_per_epoch`` = 6,000 optimiser steps, not a pass over the data;
  the data stream runs on across epochs (pass after pass, each its own shuffle).
- lr and weight decay are both multiplied by ``lr_decay`` = 0.99 every 6,000 steps
  (Keras ``ExponentialDecay`` with ``staircase``): ``lr_at`` / ``weight_decay_at``.
- The optimiser (``optimizer: authors``) is their tensorflow_addons AdamW as Keras
  steps it (``uplift.optim.KerasAdamW``): weight decay decoupled and not multiplied by
  lr (``w -= wd * w`` first), eps added to sqrt(v) with the bias correction in the step
  size, float32 rates and betas. ``optimizer: torch`` is torch's AdamW (eps on the
  bias-corrected sqrt(v)), handed ``weight_decay_at / lr_at`` at every step.
- The loss (``loss_root: authors``) makes the ground truth root-relative, not the
  prediction: the model learns to put its root at zero (``uplift.metrics.uplift_loss``;
  ``both``: the predicted root subtracted too).
- Precision: fp32 as theirs (``precision: fp32``); ``bf16`` (autocast, any device) and
  ``fp16`` (CUDA, with a GradScaler) on request.
- Key-frame draws: ``phase_draw: authors`` (the h36m_81 recipe) reproduces their two
  lockstep numpy generators (``mocap_pipeline.loader.lockstep_draws``: the draw of the
  k-th window of the run is a function of k, so a resume is exact); ``uniform`` (the N =
  351 recipes, where their draws are effectively uniform) draws stride and phase
  uniformly per (seed, pass, window).
- ``eval_weights``: what ``uplift evaluate --checkpoint RUN_FOLDER`` scores. The
  Human3.6M recipes validate on S9 / S11, the test subjects, so their ``best.pt`` is
  selected on the test set; they say ``last`` (``checkpoint.pt``, the last weights, as
  the authors report). The AMASS recipe validates on its own val split: ``best``.
- EMA (N = 81 recipe): decay ``min(ema, (1 + step) / (10 + step))`` at 0-based step
  ``step``, applied after the optimiser step (``ema_decay``).
- ``batch_size`` counts every window of a step, mirrors included: with ``in_batch_flip``
  a step loads ``batch_size / 2`` windows and appends their mirrors; without it (and
  ``flip``) every window appears twice per pass, plain and mirrored, as separate samples
  of one shuffle (half of all samples are mirrored).
- ``views``: "stored" (the corpus's views) or "fresh" (a camera of the corpus's rig for
  every window and pass, ``loader.views``; corpora with world joints): ``view_rule``
  "authors" (their projection: a rig camera, no placement) or "in_view" (the window
  placed inside the image, in ``view_root_depth_m`` or the rig's own depth range),
  computed on ``view_device`` ("auto": the training device without loader workers).
- ``shuffle``: "global" (the authors': one permutation of all windows per pass) holds the
  training split in memory (read before DataLoader workers fork, so they share it);
  "shards" streams a few shards at a time through the loader's ``ShardMixSampler`` for
  corpora beyond memory, with less diverse batches (``uplift.data.batch_diversity``;
  figures in ``benchmarks/bench_train.py``).
- ``refine``: train the 3D pose refinement (``uplift.refine``, the paper's (*) rows) of
  the trained model a run starts from, the model frozen: ``refine_fc_size`` and
  ``refine_drop_rate`` (the authors' REFINE_FC_SIZE 1024, REFINE_DROP_RATE 0.5),
  ``refine_root_depth`` (gt: the ground-truth root depth, as Li et al.; fit: none).
"""

from __future__ import annotations

import copy
import re
import types
import typing
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import VIEW_RULES, WindowSpec, lockstep_supported
from mocap_pipeline.strict_yaml import check_keys, read_mapping

from .metrics import LOSS_ROOTS
from .model import MODEL_RANGES, ModelConfig
from .ranges import Range, check_numbers

#: recipe names shipped in uplift/configs
#: the authors' recipes (their configs), then CPU-sized ones for trying the tool
PAPER_RECIPES = ("amass_351", "h36m_351", "h36m_351_pt", "h36m_81")
RECIPES = PAPER_RECIPES + ("demo_cpu", "demo_cpu_ft")
SHUFFLES = ("global", "shards")
OPTIMIZERS = ("authors", "torch")
PHASE_DRAWS = ("uniform", "authors")
PRECISIONS = ("fp32", "bf16", "fp16")
EVAL_WEIGHTS = ("best", "last")
VIEWS = ("stored", "fresh")
#: where the refinement's back-projection takes the root depth from (``uplift.refine``)
REFINE_ROOT_DEPTHS = ("gt", "fit")
METRICS = ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "aw_mpjpe_mm", "aw_n_mpjpe_mm",
           "aw_p_mpjpe_mm")


@dataclass
class TrainConfig:
    """Everything a training run needs besides the corpus. Defaults: the AMASS
    pre-training recipe (``amass_351.yaml``) except ``val_interval`` 1, ``best_metric``
    auto and ``views`` stored (any corpus; the recipe draws fresh views, which need world
    joints). Units: lr per step, weight decay as the
    fraction of each weight removed per step (decoupled), ``frames`` and strides in
    frames of the corpus (50 Hz)."""

    frames: int = 351                          # N, frames a window spans
    out_stride: int = 5                        # s_out
    in_strides: tuple[int, ...] = (5, 10, 20)  # s_in, drawn per training window
    eval_stride: int = 0                       # s_in for predict (0: first of in_strides)
    batch_size: int = 512                      # windows per step, mirrors included
    in_batch_flip: bool = True                 # each loaded window followed by its mirror
    flip: bool = True                          # flip augmentation at all
    shuffle: str = "global"                    # "global" (corpus in memory) or "shards"
    shards_at_once: int = 4                    # shards per group with shuffle "shards"
    views: str = "stored"                      # "fresh": a view drawn per window and pass
    view_rule: str = "in_view"                 # fresh views: "in_view" or "authors"
    view_root_depth_m: tuple[float, ...] = ()  # in_view root depths [min, max] m; []: rig's
    view_device: str = "auto"                  # fresh views built on: auto, cpu, cuda[:N]
    steps_per_epoch: int = 6000
    epochs: int = 100
    lr: float = 4e-5
    weight_decay: float = 4e-6
    lr_decay: float = 0.99                     # lr and wd factor every steps_per_epoch
    alpha: tuple[float, float] = (0.5, 0.5)    # sequence, centre loss weights
    loss_root: str = "authors"                 # root-relative target only; "both": MPJPE
    optimizer: str = "authors"                 # tfa's AdamW as Keras steps; "torch": AdamW
    phase_draw: str = "uniform"                # key-frame draws; "authors": their generators
    precision: str = "fp32"                    # fp32 (the authors'), bf16, fp16 (CUDA)
    eval_weights: str = "best"                 # what `uplift evaluate RUN` scores: best, last
    ema: float = 0.0                           # > 0: EMA of the weights, evaluated
    centre_stride: int = 1                     # every k-th frame a training centre
    val_centre_stride: int = 8                 # every k-th frame a validation centre
    val_interval: int = 1                      # validate every k epochs (and at the end)
    val_flip: bool = True                      # flip-averaged validation
    best_metric: str = "auto"                  # "auto": aw_mpjpe_mm with actions, else mpjpe
    max_steps: int = 0                         # > 0: stop after this many steps in all
    seed: int = 0
    num_workers: int = 0
    device: str = "auto"                       # auto, cpu, cuda, cuda:N
    train_split: str = "train"
    val_split: str = "val"
    refine: bool = False                       # train the refinement of a trained model
    refine_fc_size: int = 1024                 # its hidden FC width (REFINE_FC_SIZE)
    refine_drop_rate: float = 0.5              # its dropout (REFINE_DROP_RATE)
    refine_root_depth: str = "gt"              # root depth it reads: gt, or fit (no GT)
    model: ModelConfig = field(default_factory=ModelConfig)

    def spec(self) -> WindowSpec:
        return WindowSpec(self.frames, self.out_stride, tuple(self.in_strides),
                          self.eval_stride or None)

    @property
    def loaded_per_step(self) -> int:
        """Windows read from the corpus per step (half the batch with in-batch flips)."""
        return self.batch_size // 2 if self.flip and self.in_batch_flip else self.batch_size

    @property
    def total_steps(self) -> int:
        total = self.epochs * self.steps_per_epoch
        return min(total, self.max_steps) if self.max_steps else total

    def check(self, where: str = "config") -> None:
        """ConfigError naming the key when a value is out of range."""
        def bad(key: str, why: str) -> ConfigError:
            return ConfigError(f"{where}: {key}: {why}")

        check_numbers(self, TRAIN_RANGES, where)
        check_numbers(self.model, MODEL_RANGES, where, "model.")
        if self.flip and self.in_batch_flip and self.batch_size % 2:
            raise bad("batch_size", f"must be even with in_batch_flip, got {self.batch_size}")
        if not any(self.alpha):
            raise bad("alpha", f"{list(self.alpha)}: one of the two loss weights must be "
                      "positive")
        self._check_views(bad)
        self._check_refine(bad)
        for key, allowed in (("shuffle", SHUFFLES), ("loss_root", LOSS_ROOTS),
                             ("optimizer", OPTIMIZERS), ("phase_draw", PHASE_DRAWS),
                             ("precision", PRECISIONS), ("eval_weights", EVAL_WEIGHTS),
                             ("refine_root_depth", REFINE_ROOT_DEPTHS)):
            if getattr(self, key) not in allowed:
                raise bad(key, f"one of {', '.join(allowed)}, got {getattr(self, key)!r}")
        if self.best_metric not in ("auto",) + METRICS:
            raise bad("best_metric", f"one of auto, {', '.join(METRICS)}, got "
                      f"{self.best_metric!r}")
        if self.device != "auto" and self.device != "cpu" and \
                not self.device.split(":")[0] == "cuda":
            raise bad("device", f"auto, cpu, cuda or cuda:N, got {self.device!r}")
        try:
            spec = self.spec()
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if self.phase_draw == "authors" and not lockstep_supported(spec):
            raise bad("phase_draw", f"'authors' needs every input stride above out_stride "
                      f"{self.out_stride} (got in_strides {list(self.in_strides)}): their "
                      "generators then fall out of step; use phase_draw: uniform")

    def _check_refine(self, bad: Any) -> None:
        """The refinement keys (``uplift.refine``; their numbers: ``TRAIN_RANGES``)."""
        if self.refine and self.ema:
            raise bad("ema", f"{self.ema}: a refinement run keeps no EMA; set ema: 0")
        if self.refine and self.views != "stored":
            raise bad("views", "the refinement trains on stored views (the cameras of a "
                      "view corpus); set views: stored")

    def _check_views(self, bad: Any) -> None:
        """The fresh-view keys (``loader.views``)."""
        if self.views not in VIEWS:
            raise bad("views", f"one of {', '.join(VIEWS)}, got {self.views!r}")
        if self.view_rule not in VIEW_RULES:
            raise bad("view_rule", f"one of {', '.join(VIEW_RULES)}, got {self.view_rule!r}")
        depth = tuple(self.view_root_depth_m)
        if depth and not (len(depth) == 2 and 0 < depth[0] < depth[1]):
            raise bad("view_root_depth_m", "[] (the rig's own range) or [min, max] metres "
                      f"with 0 < min < max, got {list(depth)}")
        if self.view_device not in ("auto", "cpu") and \
                not self.view_device.split(":")[0] == "cuda":
            raise bad("view_device", f"auto, cpu, cuda or cuda:N, got {self.view_device!r}")
        if self.view_device.startswith("cuda") and self.num_workers:
            raise bad("view_device", f"{self.view_device!r}: fresh views on a GPU are drawn "
                      "in the main process; set num_workers: 0 (or view_device: cpu)")


#: the allowed values of every numeric TrainConfig key (``uplift.ranges``; the model's:
#: ``MODEL_RANGES``). Wide: far beyond the authors' recipes, short of what no run can be
#: (a window of 10,001 frames is 200 s at 50 Hz; theirs span 81 and 351).
TRAIN_RANGES = {
    "frames": Range(1, 10_001, "frames a window spans, odd"),
    "out_stride": Range(1, 1000, "s_out, frames between output-grid frames"),
    "in_strides": Range(1, 1000, "s_in, frames between key-frames", min_items=1),
    "eval_stride": Range(0, 1000, "s_in of predict; 0: the first of in_strides"),
    "batch_size": Range(1, 1 << 20, "windows per step, mirrors included"),
    "shards_at_once": Range(1, 100_000, "shards per group with shuffle: shards"),
    "view_root_depth_m": Range(0, 1000, "root depth range of fresh views, metres",
                               lo_open=True),
    "steps_per_epoch": Range(1, 10**9, "optimiser steps per epoch"),
    "epochs": Range(1, 10**6, "epochs of the run"),
    "lr": Range(0, 1, "learning rate per step", lo_open=True),
    "weight_decay": Range(0, 1, "fraction of each weight removed per step", hi_open=True),
    "lr_decay": Range(0, 1, "lr and weight decay factor per epoch", lo_open=True),
    "alpha": Range(0, 1000, "sequence and centre loss weights"),
    "ema": Range(0, 1, "EMA decay; 0: no EMA", hi_open=True),
    "centre_stride": Range(1, 100_000, "every k-th frame a training centre"),
    "val_centre_stride": Range(1, 100_000, "every k-th frame a validation centre"),
    "val_interval": Range(1, 10**6, "validate every k epochs"),
    "max_steps": Range(0, 10**15, "stop after this many steps; 0: no limit"),
    "seed": Range(0, 2**63 - 1, "random seed"),
    "num_workers": Range(0, 1024, "DataLoader worker processes"),
    "refine_fc_size": Range(1, 65_536, "hidden width of the refinement's FC layers"),
    "refine_drop_rate": Range(0, 1, "dropout of the refinement", hi_open=True),
}


def _decayed(initial: float, cfg: TrainConfig, step: int) -> float:
    """``initial * lr_decay ** (step // steps_per_epoch)`` in float32 arithmetic, as the
    authors' Keras ``ExponentialDecay`` (staircase) computes it: the rates their optimiser
    used (within an ulp of the float64 value at the first epochs, 1e-6 relative at 100)."""
    k = np.float32(step // cfg.steps_per_epoch)
    return float(np.float32(initial) * np.float32(cfg.lr_decay) ** k)


def lr_at(cfg: TrainConfig, step: int) -> float:
    """Learning rate of 0-based step `step`: ``lr * lr_decay ** (step // steps_per_epoch)``
    (float32, ``_decayed``)."""
    return _decayed(cfg.lr, cfg, step)


def weight_decay_at(cfg: TrainConfig, step: int) -> float:
    """Decoupled weight decay of step `step` (fraction of each weight removed), decayed
    like lr (float32, ``_decayed``)."""
    return _decayed(cfg.weight_decay, cfg, step)


def ema_decay(step: int, decay: float) -> float:
    """The authors' EMA decay with warm-up at 0-based step `step`:
    ``min(decay, (1 + step) / (10 + step))`` (0.1 at step 0, 0.5 at step 8)."""
    return min(decay, (1.0 + step) / (10.0 + step))


# ------------------------------------------------------------------ strict YAML


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}s"
        return f"a list of {len(args)} {_describe(args[0])}s"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(tp))
    return {bool: "true or false", int: "integer", float: "number", str: "text"}.get(
        tp, getattr(tp, "__name__", str(tp)))


_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """`value` as type `tp` (bool, int, float, str, tuple[...], unions of them), or a
    ConfigError naming `where`."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return _coerce(value, option, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        return tuple(_coerce(v, a, f"{where}[{i}]")
                     for i, (v, a) in enumerate(zip(value, args, strict=True)))
    ok = {bool: lambda v: isinstance(v, bool),
          int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          float: lambda v: isinstance(v, int | float) and not isinstance(v, bool),
          str: lambda v: isinstance(v, str)}
    if tp not in ok:
        raise TypeError(f"unsupported field type {tp!r}")
    if tp is float and isinstance(value, str) and _EXPONENT.fullmatch(value.strip()):
        value = float(value)  # YAML 1.1 (PyYAML) reads 1e-3 as text; YAML 1.2 as a number
    if not ok[tp](value):
        raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
    return float(value) if tp is float else value


def _model_from_mapping(data: dict, where: str) -> ModelConfig:
    hints = typing.get_type_hints(ModelConfig)
    names = [f.name for f in fields(ModelConfig)]
    check_keys(data, names, where, prefix="model.")
    kwargs = {}
    for key, value in data.items():
        kwargs[key] = _coerce(value, hints[key], f"{where}: model.{key}")
    return ModelConfig(**kwargs)


def config_from_mapping(data: dict, where: str) -> TrainConfig:
    """A TrainConfig from a YAML-style mapping (``model`` a nested mapping); unknown keys
    and wrong types are ConfigErrors naming the key and `where` (the file)."""
    hints = typing.get_type_hints(TrainConfig)
    names = [f.name for f in fields(TrainConfig)]
    check_keys(data, names, where)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "model":
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: model: expected a mapping of model keys")
            kwargs["model"] = _model_from_mapping(value, where)
        else:
            kwargs[key] = _coerce(value, hints[key], f"{where}: {key}")
    cfg = TrainConfig(**kwargs)
    cfg.check(where)
    return cfg


def recipe_path(name_or_path: str | Path) -> Path:
    """A shipped recipe name (``amass_351``) or a YAML file path."""
    text = str(name_or_path)
    if text in RECIPES:
        return Path(str(resources.files("uplift.configs").joinpath(f"{text}.yaml")))
    path = Path(text)
    if not path.is_file():
        raise ConfigError(f"{text}: no such config file (shipped recipes: "
                          f"{', '.join(RECIPES)})")
    return path


def load_recipe(name_or_path: str | Path, overrides: list[str] | None = None) -> TrainConfig:
    """The recipe of a shipped name or YAML file, with ``key=value`` overrides (values in
    YAML syntax, nested model keys as ``model.d_temp=64``)."""
    path = recipe_path(name_or_path)
    data = read_mapping(path)
    if overrides:
        data = apply_overrides(data, overrides)
    return config_from_mapping(data, str(path))


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """A copy of mapping `data` with each ``key=value`` (``model.key=value``) applied; the
    value is parsed as YAML (``in_strides=[5, 10]``, ``ema=0.999``)."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected key=value")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: invalid value ({exc})") from None
        if key.startswith("model."):
            model = data.setdefault("model", {})
            if not isinstance(model, dict):
                raise ConfigError(f"override {item!r}: model is not a mapping")
            model[key[len("model."):]] = value
        else:
            data[key] = value
    return data


def config_to_mapping(cfg: TrainConfig) -> dict:
    """Plain YAML/JSON-able mapping of `cfg` (tuples as lists); the inverse of
    ``config_from_mapping``."""
    def plain(v: Any) -> Any:
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(asdict(cfg))
