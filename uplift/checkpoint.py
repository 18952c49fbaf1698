"""Checkpoints and the run state they hold: model, optimiser, schedule, EMA, RNG and data
order (so ``--resume`` reaches the same weights), and the Ctrl-C request that stops a run
at the next step.

A run's ``checkpoint.pt`` is written by ``save_checkpoint`` and read back in two steps:
``read_resumable`` (before the corpus is read: is it a training checkpoint of this
config?) and ``restore`` (into the freshly built model, EMA, optimiser and AMP scaler;
returns the run state and sets the RNG).

Every file written (``write_checkpoint``: ``checkpoint.pt``, ``best.pt``) holds the sha256
of the rest of its content (``content_sha256``: tensors' bytes and every other value),
checked on every read (``read_checkpoint``), so one flipped bit is a one-line error
instead of other weights; files written before it have none and are read as before. A
training checkpoint also records the corpus it trained on (``CorpusIdentity``), and a
resume on another is refused (``check_same_corpus``)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import pickle
import signal
import sys
import threading
import warnings
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import write_atomic
from mocap_pipeline.loader import Corpus, ViewTally
from mocap_pipeline.regressors import load_joint_set
from mocap_pipeline.shards.manifest import corpus_digest

from .data import WindowStream
from .evaluate import JointInfo
from .model import ModelConfig, UpliftUpsample
from .recipe import TrainConfig, config_from_mapping, config_to_mapping

CHECKPOINT_FORMAT = "uplift-train-2"
#: what checkpoints of format 1 (before the authors' loss, optimiser, precision, window
#: edges and key-frame draws) were trained with, for keys they lack
_FORMAT_1 = {"loss_root": "both", "optimizer": "torch", "phase_draw": "uniform",
             "eval_weights": "best"}
#: config keys that may differ between a run and its resumed continuation
RESUMABLE_CHANGES = ("epochs", "max_steps", "num_workers", "device")


def read_checkpoint(path: str | Path, device: str = "cpu") -> dict[str, Any]:
    """The content of a checkpoint file, read with ``weights_only`` (nothing in the file
    can run code); a missing or unreadable file is a ConfigError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint file")
    try:
        with warnings.catch_warnings():  # a damaged pickle may make torch warn, then fail
            warnings.simplefilter("ignore", UserWarning)
            content = torch.load(path, map_location=device, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError,
            zipfile.BadZipFile, KeyError, IndexError, TypeError, AttributeError) as error:
        # not a torch file, cut short, a code payload, or a flipped bit in its structure
        # (torch's unpickler then fails on whatever the damaged opcodes build)
        text = str(error).strip().split(". ")[0].splitlines()[0] if str(error).strip() \
            else ""
        reason = f"{type(error).__name__}: {text}" if text else type(error).__name__
        raise ConfigError(f"{path}: not a checkpoint of uplift train, or damaged ({reason}); "
                          "give a checkpoint.pt / best.pt it wrote") from None
    if not isinstance(content, dict) or "model" not in content:
        raise ConfigError(f"{path}: holds a {type(content).__name__}, not a checkpoint of "
                          "uplift train (a dict with 'model' and 'model_config'); give a "
                          "checkpoint.pt / best.pt it wrote")
    check_sealed(content, path)
    return content


#: the key of a checkpoint's checksum (``content_sha256`` of the rest); files written
#: before it was recorded have none and are read unchecked
DIGEST_KEY = "sha256"
#: every top-level key a checkpoint of uplift holds: another is damage (a flipped bit in
#: the name of the checksum's key would otherwise make the file pass as an unchecked one)
CHECKPOINT_KEYS = frozenset({"format", "model", "raw_model", "model_config", "train_config",
                             "joints", "epoch", "step", "train_state", "best", "scores",
                             "corpus", "refine", "refine_config", DIGEST_KEY})


def content_sha256(content: dict[str, Any]) -> str:
    """Hex sha256 of a checkpoint's content besides its checksum: every tensor's dtype,
    shape and bytes and every other value's type and ``repr``, nested containers in their
    order. One flipped bit in anything ``torch.load`` returns changes it.

    Parameters
    ----------
    content : dict, a checkpoint as ``torch.save`` is given it or ``torch.load`` returns it
    """
    h = hashlib.sha256()
    _hash_into(h, {k: v for k, v in content.items() if k != DIGEST_KEY})
    return h.hexdigest()


def _hash_into(h: Any, value: Any) -> None:
    if isinstance(value, torch.Tensor):
        flat = value.detach().cpu().contiguous().reshape(-1)
        h.update(f"tensor {flat.dtype} {tuple(value.shape)}:".encode())
        h.update(flat.view(torch.uint8).numpy())
    elif isinstance(value, dict):  # OrderedDict (state dicts) and dict alike
        h.update(f"{{{len(value)}".encode())
        for k, v in value.items():
            _hash_into(h, k)
            _hash_into(h, v)
        h.update(b"}")
    elif isinstance(value, list | tuple):
        h.update(f"[{len(value)}".encode())
        for v in value:
            _hash_into(h, v)
        h.update(b"]")
    else:
        h.update(f"{type(value).__name__} {value!r};".encode())


def check_sealed(content: dict[str, Any], path: str | Path) -> None:
    """ConfigError naming `path` when the checkpoint holds a key no checkpoint of uplift
    has, or its content does not hash to its recorded checksum (``content_sha256``); a
    file without a checksum (written before one was recorded) passes."""
    unknown = sorted(map(str, set(content) - CHECKPOINT_KEYS))
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}: not a checkpoint of uplift "
                          "train, or damaged or edited; use another copy or train again")
    saved = content.get(DIGEST_KEY)
    if saved is None:
        return
    try:
        actual = content_sha256(content)
    except (RuntimeError, TypeError):  # a tensor no checkpoint holds (its dtype damaged)
        actual = None
    if saved != actual:
        raise ConfigError(f"{path}: damaged: its content does not hash to the sha256 "
                          "recorded when it was saved (a flipped bit, or an edited file); "
                          "use another copy (best.pt, a backup) or train again")


def write_checkpoint(path: Path, content: dict[str, Any]) -> Path:
    """Write `content` with its checksum (``DIGEST_KEY``) to `path`, atomically."""
    sealed = {**content, DIGEST_KEY: content_sha256(content)}
    write_atomic(path, lambda tmp: torch.save(sealed, tmp))
    return path


def load_checkpoint(path: str | Path, device: str = "cpu") -> UpliftUpsample:
    """The evaluated model of a ``checkpoint.pt`` (the last weights) or ``best.pt`` (the
    best validation's, on its run's ``val_split``: ``WeightsInfo``); the EMA weights when
    the run kept an EMA."""
    ckpt, cfg = checked_checkpoint(path, device)
    model = UpliftUpsample(cfg)
    model.load_state_dict(ckpt["model"])
    return model.to(device)


def checked_checkpoint(path: str | Path, device: str = "cpu"
                       ) -> tuple[dict[str, Any], ModelConfig]:
    """(the content, the model config) of a checkpoint whose weights fit its
    ``model_config`` and are finite (``check_weights``); ConfigError naming the file and
    the key otherwise. Nothing of the model is allocated."""
    ckpt = read_checkpoint(path, device)
    if "model_config" not in ckpt:
        raise ConfigError(f"{path}: no key model_config (the model's shape); not a "
                          "checkpoint of uplift train, or edited")
    cfg = model_config(ckpt["model_config"], str(path))
    check_weights(ckpt["model"], cfg, str(path))
    return ckpt, cfg


def check_weights(state: Any, cfg: ModelConfig, where: str, key: str = "model") -> None:
    """ConfigError unless `state` holds exactly the tensors of `cfg`'s model, with their
    shapes, all finite. The model is built on the meta device (no memory), so a file that
    declares a huge model is refused without allocating it.

    Parameters
    ----------
    state : the checkpoint's ``model`` entry (a state dict)
    cfg : ModelConfig, the checkpoint's ``model_config``
    where : the file, for the message; key : the checkpoint's key holding `state`
    """
    shapes = cfg.parameter_shapes()
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor)
                                              for v in state.values()):
        raise ConfigError(f"{where}: key {key}: not a dict of tensors; the file is damaged "
                          "or not uplift's")
    missing = sorted(shapes.keys() - state.keys())
    extra = sorted(state.keys() - shapes.keys())
    wrong = sorted(k for k in shapes.keys() & state.keys() if tuple(state[k].shape) != shapes[k])
    if missing or extra or wrong:
        first = (f"{wrong[0]} has shape {tuple(state[wrong[0]].shape)}, model_config gives "
                 f"{shapes[wrong[0]]}") if wrong else f"e.g. {(missing or extra)[0]!r}"
        raise ConfigError(f"{where}: key {key}: weights of another model than its "
                          f"model_config ({len(missing)} missing, {len(extra)} unexpected, "
                          f"{len(wrong)} of other shapes; {first}); the file is damaged or "
                          "edited")
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise ConfigError(f"{where}: key {key}: {bad[0]} holds NaN or infinite values ({len(bad)} "
                          "tensors); the run diverged or the file is damaged: take an earlier "
                          "checkpoint")


def weights_file(path: str | Path) -> Path:
    """The weights file a ``--checkpoint`` argument names: a file as it is; a run folder
    (the ``--out`` of ``uplift train``) the file its recipe's ``eval_weights`` says:
    ``checkpoint.pt`` (last: the Human3.6M recipes, whose ``best.pt`` is selected on the
    test subjects) or ``best.pt`` (best). ConfigError naming the folder when it holds no
    run."""
    path = Path(path)
    if not path.is_dir():
        return path
    last = path / "checkpoint.pt"
    if not last.is_file():
        raise ConfigError(f"{path}: a folder without checkpoint.pt (not the --out of uplift "
                          "train); give the run folder or a weights file")
    cfg = checkpoint_config(last)
    best = path / "best.pt"
    if cfg is not None and cfg.eval_weights == "best" and best.is_file():
        return best
    return last


@dataclasses.dataclass
class WeightsInfo:
    """What the weights of a checkpoint file are: the last weights of a run (`selected_by`
    None: ``checkpoint.pt``, or a ``best.pt`` of a run without validation) or those
    ``best.pt`` kept, selected by metric `selected_by` on split `split` at `epoch`."""

    path: Path
    step: int | None
    selected_by: str | None = None
    split: str | None = None
    epoch: int | None = None

    @classmethod
    def of(cls, path: str | Path) -> WeightsInfo:
        ckpt = read_checkpoint(path)
        best = ckpt.get("best")
        split = (ckpt.get("train_config") or {}).get("val_split")
        if not best:
            return cls(Path(path), ckpt.get("step"))
        return cls(Path(path), best.get("step"), best.get("metric"), split,
                   best.get("epoch"))

    def describe(self) -> str:
        if self.selected_by is None:
            return f"the last weights of the run (step {self.step})"
        return (f"the best validation's weights, selected by {self.selected_by} on split "
                f"{self.split!r} at epoch {self.epoch} (step {self.step})")


def checkpoint_config(path: str | Path) -> TrainConfig | None:
    """The TrainConfig a checkpoint was trained with (None for files without one)."""
    ckpt = read_checkpoint(path)
    data = ckpt.get("train_config")
    return None if data is None else train_config(data, str(path))


def checkpoint_joints(path: str | Path) -> JointInfo:
    """The joint set (names, root, flip permutation) a checkpoint's model was trained on;
    files without it (17 joints) are taken as ``h36m17``."""
    ckpt = read_checkpoint(path)
    if ckpt.get("joints"):
        j = ckpt["joints"]
        return JointInfo(list(j["names"]), int(j["root"]), [int(i) for i in j["flip_perm"]])
    n = int(ckpt["model_config"]["num_joints"])
    if n != 17:
        raise ConfigError(f"{path}: no joint set stored and {n} joints (not h36m17)")
    js = load_joint_set("h36m17")
    return JointInfo(js.names, js.root, [int(i) for i in js.flip_permutation()])


def model_config(data: Any, where: str = "checkpoint") -> ModelConfig:
    """The ModelConfig of a checkpoint's ``model_config`` mapping (ConfigError naming
    `where` and the key for another content: not a mapping, unknown keys, bad values)."""
    known = {f.name for f in dataclasses.fields(ModelConfig)}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: key model_config: not a mapping of the model's settings")
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: key model_config: unknown keys {unknown} (another "
                          "version's file, or edited)")
    data = dict(data)
    try:
        data["strides"] = tuple(data.get("strides", ()))
        data["paddings"] = tuple(tuple(p) for p in data.get("paddings", ()))
        cfg = ModelConfig(**data)
        cfg.check(f"{where}: key model_config")
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where}: key model_config: {error}") from None
    return cfg


def train_config(data: dict, where: str) -> TrainConfig:
    """The TrainConfig of a checkpoint's ``train_config`` mapping; one written by an
    earlier version gets the values it was trained with for keys it lacks (``_FORMAT_1``;
    ``amp: true``, bf16 autocast on CUDA, becomes ``precision: bf16``)."""
    data = copy.deepcopy(data)
    if "amp" in data:
        data["precision"] = "bf16" if data.pop("amp") else "fp32"
        for key, value in _FORMAT_1.items():
            data.setdefault(key, value)
    data["model"] = {k: v for k, v in data["model"].items()
                     if k not in ("num_joints", "tokens")}
    return config_from_mapping(data, where)


# ------------------------------------------------------------------ Ctrl-C


class StopRequest:
    """First SIGINT, or a SIGTERM (a scheduler's, or torchrun's when its own Ctrl-C
    reaches it): stop after the current step (the handler only sets a flag, so no step
    is cut in half); a second SIGINT aborts at once. Installed only in the main thread;
    restored on exit."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return
        self.requested = True
        print("\nstopping after this step (Ctrl-C again to abort without saving)",
              file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        for sig, previous in self._previous.items():
            if previous is not None:
                signal.signal(sig, previous)


def ignore_sigint(_: int) -> None:
    """DataLoader workers leave Ctrl-C to the main process, which saves and shuts them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ------------------------------------------------------------------ state


def rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _check_optimizer_state(opt: torch.optim.Optimizer) -> None:
    """ValueError when a restored per-parameter state tensor (moments) has another shape
    than its parameter (torch's load_state_dict checks groups, not shapes)."""
    for group in opt.param_groups:
        for p in group["params"]:
            for name, value in opt.state.get(p, {}).items():
                if isinstance(value, torch.Tensor) and value.ndim and value.shape != p.shape:
                    raise ValueError(f"state {name!r} has shape {tuple(value.shape)}, its "
                                     f"parameter {tuple(p.shape)}")


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def config_differences(saved: TrainConfig, now: TrainConfig) -> list[str]:
    a, b = config_to_mapping(saved), config_to_mapping(now)
    for d in (a, b):
        d["model"] = {k: v for k, v in d["model"].items() if k not in ("num_joints", "tokens")}
    return [k for k in a if k not in RESUMABLE_CHANGES and a[k] != b.get(k)]


@dataclasses.dataclass(frozen=True)
class CorpusIdentity:
    """The corpus a run trains on: its folder as named and ``corpus_digest`` of its
    manifest (shards, joint set, world block), recorded in every checkpoint."""

    folder: str
    digest: str

    @classmethod
    def of(cls, corpus: Corpus) -> CorpusIdentity:
        return cls(str(corpus.folder), corpus_digest(corpus.manifest))


def check_same_corpus(saved: dict[str, Any], corpus: CorpusIdentity, path: Path) -> None:
    """ConfigError naming the checkpoint, both corpora and the fix when a run would be
    resumed on another corpus than the one it trained on (its ``corpus`` entry; files
    written before it was recorded pass). Fine-tuning on another corpus (``--init``,
    ``uplift finetune``) is not resuming and is not checked.

    Parameters
    ----------
    saved : dict, the checkpoint (``read_resumable``)
    corpus : CorpusIdentity of the corpus the resumed run was given
    path : the checkpoint file, for the message
    """
    before = saved.get("corpus")
    if before is None:
        return
    if not (isinstance(before, dict) and isinstance(before.get("digest"), str)
            and isinstance(before.get("folder"), str)):
        raise ConfigError(f"{path}: key corpus: damaged (not a folder and a digest); the "
                          f"run cannot be continued: start a new one with --init {path}")
    if before["digest"] == corpus.digest:
        return
    moved = Path(before["folder"]).resolve() == Path(corpus.folder).resolve()
    now = "has changed since" if moved else "is another corpus"
    raise ConfigError(f"{path}: key corpus: the run trained on {before['folder']} (corpus "
                      f"digest {before['digest'][:12]}), and --corpus {corpus.folder} {now} "
                      f"(digest {corpus.digest[:12]}): resume with the original corpus, or "
                      f"train from scratch in a new --out (--init {path} starts from its "
                      "weights)")


@dataclasses.dataclass
class RunState:
    """Where a run stands: `step` steps done, the per-epoch `history` rows, the `best`
    validation so far (metric, value, epoch, step; None before one), and the current
    epoch's loss sum, step count and seconds (reset at each epoch end); with fresh views
    the current epoch's ``views`` tally (rows, unplaced, root depths) and the run's
    ``view_totals`` [rows, unplaced]."""

    step: int = 0
    history: list = dataclasses.field(default_factory=list)
    best: dict | None = None
    loss_sum: float = 0.0
    loss_count: int = 0
    seconds: float = 0.0
    views: ViewTally | None = None
    view_totals: list = dataclasses.field(default_factory=lambda: [0, 0])


def save_checkpoint(out: Path, cfg: TrainConfig, mcfg: ModelConfig, joints: JointInfo,
                     model, ema, opt, scaler, run: RunState, stream: WindowStream, *,
                     rank_rng: list[dict[str, Any]] | None = None,
                     extra: dict[str, Any] | None = None,
                     corpus: CorpusIdentity | None = None) -> Path:
    """Write ``out/checkpoint.pt`` (atomically): everything ``restore`` needs to continue
    the run, and the evaluated weights for ``load_checkpoint``; returns its path.

    Parameters
    ----------
    out : Path, the run's output folder
    cfg : TrainConfig of the run; mcfg : ModelConfig of the model; joints : its joint set
    model : the trained module (raw weights); ema : its EMA module or None
    opt : the torch optimiser; scaler : torch.amp.GradScaler or None
    run : RunState after the last step; stream : the run's WindowStream (data order)
    rank_rng : the RNG state of every rank of a data-parallel run (rank 0's is ``rng``)
    extra : further top-level entries (a refinement run's ``uplift.refine.refine_entries``)
    corpus : the corpus trained on (``check_same_corpus`` on resume), or None
    """
    state = {
        "format": CHECKPOINT_FORMAT,
        "model": (ema or model).state_dict(),
        "raw_model": model.state_dict() if ema is not None else None,
        "model_config": asdict(mcfg), "train_config": config_to_mapping(cfg),
        "joints": asdict(joints), "epoch": run.step // cfg.steps_per_epoch, "step": run.step,
        "corpus": asdict(corpus) if corpus is not None else None,
        "train_state": {
            "optimizer": opt.state_dict(),
            "scaler": scaler.state_dict() if scaler is not None else None,
            "rng": rng_state(), "history": run.history, "best": run.best,
            "epoch_loss": [run.loss_sum, run.loss_count], "seconds": run.seconds,
            "views": run.views.to_dict() if run.views is not None else None,
            "view_totals": list(run.view_totals),
            "stream": {"step": run.step, "per_step": stream.per_step,
                       "pass_length": stream.pass_length, "seed": stream.seed,
                       "shuffle": stream.shuffle},
            "rank_rng": rank_rng,
        },
    }
    state.update(extra or {})
    return write_checkpoint(out / "checkpoint.pt", state)


def read_resumable(path: Path, cfg: TrainConfig) -> dict[str, Any]:
    """The content of a run's ``checkpoint.pt`` to continue with `cfg`; ConfigError
    naming the file when it is missing, is not a training checkpoint, or was made with
    other values of keys besides ``RESUMABLE_CHANGES``.

    Parameters
    ----------
    path : Path, the run's ``checkpoint.pt``
    cfg : TrainConfig the run is to continue with
    """
    if not path.is_file():
        raise ConfigError(f"{path}: nothing to resume (no checkpoint.pt)")
    saved = read_checkpoint(path)
    if saved.get("format") == "uplift-train-1":
        raise ConfigError(f"{path}: written by an earlier uplift (torch AdamW, windows "
                          "clamped at clip edges), which this one cannot continue exactly; "
                          "evaluate it, or start a new run from its weights with --init")
    if saved.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: not a resumable training checkpoint")
    diff = config_differences(train_config(saved["train_config"], str(path)), cfg)
    if diff:
        raise ConfigError(f"{path}: the run was made with other values of "
                          f"{', '.join(diff)}; resume with the same config")
    _check_train_state(saved, path, cfg)
    return saved


#: what a resumable checkpoint's ``train_state`` holds, with the type of each entry
_TRAIN_STATE = {"optimizer": dict, "rng": dict, "history": list, "epoch_loss": list,
                "seconds": (int, float)}


def _check_train_state(saved: dict[str, Any], path: Path, cfg: TrainConfig) -> None:
    """ConfigError naming the file and the key when what a resume restores is damaged:
    the step, the weights (``check_weights``), the optimiser, RNG and epoch state."""
    fix = f"the run cannot be continued: start a new one from its weights with --init {path}"
    step = saved.get("step")
    if not isinstance(step, int) or isinstance(step, bool) or not 0 <= step <= cfg.total_steps:
        raise ConfigError(f"{path}: key step: {step!r} is not a step of this run (0 .. "
                          f"{cfg.total_steps}); {fix}")
    mcfg = model_config(saved.get("model_config"), str(path))
    for key in ("model", "raw_model"):
        if saved.get(key) is not None:
            check_weights(saved[key], mcfg, str(path), key)
    ts = saved.get("train_state")
    if not isinstance(ts, dict):
        raise ConfigError(f"{path}: key train_state: missing or not a mapping; {fix}")
    for key, kind in _TRAIN_STATE.items():
        if not isinstance(ts.get(key), kind):
            raise ConfigError(f"{path}: key train_state.{key}: missing or damaged; {fix}")
    rng = ts["rng"].get("torch")
    if not isinstance(rng, torch.Tensor) or rng.dtype != torch.uint8:
        raise ConfigError(f"{path}: key train_state.rng: not a torch RNG state; {fix}")
    if len(ts["epoch_loss"]) != 2:
        raise ConfigError(f"{path}: key train_state.epoch_loss: damaged; {fix}")


def restore(saved: dict[str, Any], model: torch.nn.Module, ema: torch.nn.Module | None,
            opt: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None,
            where: str = "checkpoint.pt") -> RunState:
    """Load a checkpoint read by ``read_resumable`` into a run built afresh: raw weights
    into `model`, the EMA into `ema`, optimiser and AMP scaler state; the torch (and CUDA)
    RNG is set to the saved state. Returns the run state (step, history, best, the
    unfinished epoch's loss sums and seconds).

    Parameters
    ----------
    saved : dict, what ``read_resumable`` returned
    model : the module being trained (built with the checkpoint's model config)
    ema : its EMA module, or None when the run keeps none
    opt : the optimiser over ``model.parameters()``
    scaler : the float16 AMP GradScaler, or None
    where : the file, for messages
    """
    model.load_state_dict(saved["raw_model"] if saved.get("raw_model") else saved["model"])
    if ema is not None:
        ema.load_state_dict(saved["model"])
    ts = saved["train_state"]
    try:  # torch checks what it is given against the optimiser and the generator
        opt.load_state_dict(ts["optimizer"])
        _check_optimizer_state(opt)
        if scaler is not None and ts.get("scaler"):
            scaler.load_state_dict(ts["scaler"])
        set_rng_state(ts["rng"])
    except (ValueError, RuntimeError, KeyError, TypeError) as error:
        raise ConfigError(f"{where}: key train_state: the optimiser or RNG state does not "
                          f"fit this run ({str(error).splitlines()[0][:160]}); start a new run "
                          f"from its weights with --init {where}") from None
    views = ViewTally.from_dict(ts["views"]) if ts.get("views") else None
    return RunState(saved["step"], ts["history"], ts["best"], *ts["epoch_loss"], ts["seconds"],
                    views, list(ts.get("view_totals", [0, 0])))
