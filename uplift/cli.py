"""``uplift``: train, fine-tune, evaluate and run the uplifting model.

    uplift train --config amass_351 --corpus amass_corpus --out runs/pt
    uplift train --out runs/pt --corpus amass_corpus --resume        # after Ctrl-C / a crash
    uplift finetune --checkpoint runs/pt/best.pt --corpus h36m_corpus --out runs/ft  # AMASS val
    uplift evaluate --checkpoint runs/ft --corpus h36m_corpus --split test
    uplift refine --checkpoint runs/ft --corpus h36m_corpus --out runs/ref   # (*) rows
    uplift evaluate --checkpoint runs/ref --corpus h36m_corpus --no-refine   # without it
    uplift predict --checkpoint runs/ft --input data_2d_h36m_cpn_ft_h36m_dbb.npz \\
        --output poses_3d.npz

``--checkpoint`` takes a weights file or a run folder (the ``--out`` of ``train``); a run
folder gives the weights its recipe's ``eval_weights`` names: ``checkpoint.pt``, the last
weights, for the Human3.6M recipes (their ``best.pt`` is selected on S9 / S11, the test
subjects, so the authors' numbers come from the last weights), ``best.pt`` for the AMASS
recipe (selected on its val split, which is no test set). ``evaluate`` says which weights
it scores and, for a ``best.pt``, what it was selected on.

``--config`` takes a shipped recipe (the authors' amass_351, h36m_351, h36m_351_pt, h36m_81;
the CPU-sized demo_cpu, demo_cpu_ft for trying the tool in minutes) or a YAML
file; ``--set key=value`` (repeatable; ``model.key=value`` for the model) and the
shortcut flags override single keys (``--precision bf16``: bfloat16 autocast instead of
the authors' fp32). Exit status: 0 done, 2 bad input or config (the message says which
file / key), 130 interrupted (the checkpoint is saved; continue with ``--resume``).
``python -m uplift ...`` runs the same command.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

from mocap_pipeline.cli.common import input_limit_options, read_limits
from mocap_pipeline.errors import PipelineError, SyntheticDataWarning

from .cli_experiments import adaptive_args, adaptive_settings, experiment_args, experiments_of
from .predict import MISSING
from .recipe import RECIPES, apply_overrides, config_from_mapping, config_to_mapping, load_recipe

#: shortcut flag -> config key
_SHORTCUTS = {"epochs": "epochs", "steps_per_epoch": "steps_per_epoch",
              "max_steps": "max_steps", "batch_size": "batch_size", "lr": "lr",
              "weight_decay": "weight_decay", "ema": "ema", "device": "device",
              "workers": "num_workers", "seed": "seed", "train_split": "train_split",
              "val_split": "val_split", "precision": "precision"}


_FLAG_HELP = {
    "precision": "= --set precision=...: fp32 (default, the authors'), bf16 (autocast), "
                 "fp16 (CUDA, GradScaler)",
    "val_split": "= --set val_split=...: the split validated on, which best.pt is "
                 "selected on",
}
_WEIGHTS_HELP = ("weights file, or a run folder (the --out of train): its recipe's "
                 "eval_weights, checkpoint.pt (the last weights; Human3.6M recipes, whose "
                 "best.pt is selected on the test subjects) or best.pt (AMASS)")


def _training_args(p: argparse.ArgumentParser, default_config: str) -> None:
    p.add_argument("--corpus", required=True, help="corpus folder (manifest.json + shards)")
    p.add_argument("--out", required=True, help="output folder (checkpoint.pt: the last "
                   "weights; best.pt: the best validation on val_split; ...)")
    p.add_argument("--config", default=None,
                   help=f"recipe: {', '.join(RECIPES)} or a YAML file (default "
                        f"{default_config}; with --resume the run's own)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override one config key (YAML value)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its checkpoint.pt")
    p.add_argument("--tensorboard", action="store_true", help="write TensorBoard logs to "
                   "OUT/tb (needs the train extra)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    for flag, key in _SHORTCUTS.items():
        kind = {"lr": float, "weight_decay": float, "ema": float, "device": str,
                "train_split": str, "val_split": str, "precision": str}.get(flag, int)
        p.add_argument("--" + flag.replace("_", "-"), type=kind, default=None,
                       help=_FLAG_HELP.get(flag, f"= --set {key}=..."))


def _parser() -> argparse.ArgumentParser:
    from mocap_pipeline import __version__

    ap = argparse.ArgumentParser(prog="uplift", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version",
                    version=f"%(prog)s {__version__} (mocap-pipeline's training package)")
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train on a corpus (AMASS pre-training by default)")
    _training_args(t, "amass_351")
    t.add_argument("--init", help="start from the weights of this checkpoint file")
    f = sub.add_parser("finetune", help="fine-tune a pre-trained checkpoint")
    _training_args(f, "h36m_351_pt")
    f.add_argument("--checkpoint", required=True, help="pre-trained weights (.pt): "
                   "checkpoint.pt (last) or best.pt (best validation on its val_split)")
    rf = sub.add_parser("refine", help="train the 3D pose refinement (Cai et al.; the "
                        "paper's (*) rows) of a trained model, the model frozen",
                        description="Train the 3D pose refinement of Cai et al. (ICCV'19; "
                        "the paper's (*) rows) on a trained model, which stays frozen: "
                        "uplift finetune --set refine=true. Without --config: the "
                        "fine-tuning recipe h36m_351_pt with the checkpoint's model and "
                        "windows. The refinement reads the camera intrinsics of each view "
                        "and, with refine_root_depth gt (the default, as Li et al.), the "
                        "ground-truth root depth of the centre frame (fit: none). evaluate "
                        "and predict apply it and say so; --no-refine: without it.")
    _training_args(rf, "h36m_351_pt")
    rf.add_argument("--checkpoint", required=True, help="the trained model: a weights file "
                    "or a run folder (" + _WEIGHTS_HELP.split("(", 1)[1])
    e = sub.add_parser("evaluate", help="the paper's evaluation protocol")
    e.add_argument("--checkpoint", required=True, help=_WEIGHTS_HELP)
    e.add_argument("--corpus", required=True, help="corpus folder to score (a view corpus: "
                   "mocap-pipeline h36m, 3dhp-test, run)")
    e.add_argument("--split", default="test", help="split scored (default test)")
    e.add_argument("--protocol", default="auto", choices=("auto", "h36m", "3dhp", "frames"),
                   help="auto: h36m for a corpus with Human3.6M actions, 3dhp for "
                   "MPI-INF-3DHP, else frames (frame-wise means)")
    e.add_argument("--in-strides", type=int, nargs="+", default=None,
                   help="key-frame strides to evaluate (default: those of training)")
    e.add_argument("--model-fps", type=float, default=None,
                   help="frame rate the model runs at (3dhp default 25; clips at a higher "
                        "rate are sampled down and the predictions upsampled)")
    e.add_argument("--no-flip", action="store_true", help="no flip averaging")
    e.add_argument("--no-refine", action="store_true", help="score a refined checkpoint "
                   "(uplift refine) without its refinement (report: eval_<split>_unrefined)")
    e.add_argument("--batch-size", type=int, default=256, help="windows per forward pass")
    e.add_argument("--device", default="auto", help="auto (cuda when present), cpu, cuda, "
                   "cuda:N")
    e.add_argument("--out", default=None, help="report path without suffix, or a folder "
                   "(a trailing / or an existing folder: eval_<split> in it); default: "
                   "eval_<split> next to the checkpoint. Writes .json, .md, .png, .html")
    experiment_args(e)
    r = sub.add_parser("predict", help="3D poses from a 2D keypoint file or a corpus")
    r.add_argument("--checkpoint", required=True, help=_WEIGHTS_HELP)
    r.add_argument("--input", required=True, help="VideoPose3D-style .npz or corpus folder")
    r.add_argument("--output", required=True, help=".npz to write")
    r.add_argument("--split", default="test", help="split predicted when --input is a "
                   "corpus folder (default test)")
    r.add_argument("--in-stride", type=int, default=None,
                   help="key-frame stride s_in (default: the smallest of training)")
    r.add_argument("--width", type=float, default=None, help="image width, pixels")
    r.add_argument("--height", type=float, default=None, help="image height, pixels")
    r.add_argument("--no-flip", action="store_true", help="no flip averaging")
    r.add_argument("--no-refine", action="store_true", help="a refined checkpoint's model "
                   "without its refinement (applied to corpus input only: it reads the "
                   "cameras and root depths; a keypoint file has neither)")
    r.add_argument("--preview", default=None, metavar="FILE", help="also draw one "
                   "sequence's 2D input beside its 3D prediction (and the ground truth for a "
                   "corpus): .gif, .mp4 (ffmpeg) or .png; needs matplotlib (the viz extra)")
    r.add_argument("--preview-sequence", default=None, metavar="NAME", help="the sequence "
                   "--preview draws: a clip id of the corpus or SUBJECT/ACTION#CAMERA of a "
                   "keypoint file (default: the first)")
    r.add_argument("--batch-size", type=int, default=256, help="windows per forward pass")
    r.add_argument("--device", default="auto", help="auto (cuda when present), cpu, cuda, "
                   "cuda:N")
    adaptive_args(r, several=False)
    r.add_argument("--missing", choices=MISSING, default="fill", help="NaN / infinite 2D "
                   "(missed detections): fill (default: interpolated in time per joint, "
                   "said on stderr and listed in the output's metadata['filled_frames']) or "
                   "error (refused, naming the frames)")
    input_limit_options(r)
    return ap


def _config(args: argparse.Namespace, default: str):
    from .checkpoint import checkpoint_config

    overrides = _overrides(args)
    resumed = Path(args.out) / "checkpoint.pt"
    if args.config is None and args.resume and resumed.is_file():
        saved = checkpoint_config(resumed)
        if saved is not None:
            data = config_to_mapping(saved)
            return config_from_mapping(apply_overrides(data, overrides), str(resumed))
    if args.command in ("finetune", "refine") and args.config is None:
        return _finetune_config(args, default, overrides)
    return load_recipe(args.config or default, overrides)


#: what a fine-tuning without --config takes from the pre-trained checkpoint's config
_MODEL_KEYS = ("frames", "out_stride", "in_strides", "model")


def _finetune_config(args: argparse.Namespace, default: str, overrides: list[str]):
    """The fine-tuning recipe `default` with the window and model keys of the checkpoint
    it starts from (its model is trained on), then the overrides."""
    from .checkpoint import checkpoint_config, weights_file
    from .recipe import read_mapping, recipe_path

    path = weights_file(args.checkpoint)
    saved = checkpoint_config(path)
    data = read_mapping(recipe_path(default))
    if saved is not None:
        data.update({k: v for k, v in config_to_mapping(saved).items() if k in _MODEL_KEYS})
        _say(f"fine-tuning recipe {default} with the checkpoint's model and windows "
             f"(frames {saved.frames}, out_stride {saved.out_stride}, in_strides "
             f"{list(saved.in_strides)}; a --config sets them instead)")
    return config_from_mapping(apply_overrides(data, overrides), f"{default} + {path}")


def _overrides(args: argparse.Namespace) -> list[str]:
    """The ``key=value`` overrides of --set and the shortcut flags, in that order
    (``uplift refine``: then ``refine=true``)."""
    return list(args.overrides) + [f"{key}={getattr(args, flag)}"
                                   for flag, key in _SHORTCUTS.items()
                                   if getattr(args, flag) is not None] + \
        (["refine=true"] if args.command == "refine" else [])


def _say(text: str) -> None:
    print(f"uplift: {text}", file=sys.stderr, flush=True)


def _train(args: argparse.Namespace) -> int:
    from .distributed import Ranks

    cfg = _config(args, _default_recipe(args))
    ranks = Ranks.from_env(cfg.device)
    try:
        return _train_ranks(args, cfg, ranks)
    finally:
        ranks.close()


def _default_recipe(args: argparse.Namespace) -> str:
    return "h36m_351_pt" if args.command in ("finetune", "refine") else "amass_351"


def _train_ranks(args: argparse.Namespace, cfg, ranks) -> int:
    """``uplift train`` / ``finetune`` in this process (one rank of a torchrun run, or
    the whole run); rank 0 alone speaks."""
    from .checkpoint import WeightsInfo, checked_checkpoint, weights_file
    from .progress import Progress
    from .train import train

    default = _default_recipe(args)
    init = weights_file(args.checkpoint) if args.command != "train" else args.init
    if init is not None and not args.resume:
        checked_checkpoint(init)   # a damaged file is refused before the corpus is read
    if ranks.main:
        _note_synthetic(args.corpus)
        _say(f"recipe: {args.config or default}"
             + "".join(f" --set {o}" for o in _overrides(args))
             + (f"; data-parallel over {ranks.world} processes" if ranks.parallel else ""))
    terminal = sys.stderr.isatty()
    progress = Progress(bar=terminal and not args.no_progress,
                        say=None if terminal or args.no_progress else _say)
    history = train(args.corpus, args.out, cfg, init=None if args.resume else init,
                    resume=args.resume, progress=progress,
                    log=lambda line: print(line, flush=True), tensorboard=args.tensorboard,
                    note=_say, ranks=ranks)
    if history and ranks.main:
        out = Path(args.out)
        print(f"done: {history[-1]['steps']} steps; outputs in {out}", file=sys.stderr)
        if (out / "best.pt").is_file():
            print(f"uplift: {out / 'best.pt'} is {WeightsInfo.of(out / 'best.pt').describe()}; "
                  f"uplift evaluate --checkpoint {out} scores {weights_file(out).name} "
                  f"(eval_weights: {cfg.eval_weights})", file=sys.stderr)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from .checkpoint import (
        WeightsInfo,
        checkpoint_config,
        checkpoint_joints,
        load_checkpoint,
        weights_file,
    )
    from .evaluate import corpus_sequences
    from .experiments import evaluate_with_experiments
    from .report import write_report
    from .training import resolve_device

    device = resolve_device(args.device)
    weights = WeightsInfo.of(weights_file(args.checkpoint))
    print(f"uplift: evaluating {weights.path}: {weights.describe()}", file=sys.stderr)
    if weights.selected_by is not None and weights.split == args.split:
        print(f"uplift: note: {weights.path} was selected on split {args.split!r}, the one "
              "scored here, so these scores are not held out; the authors report the last "
              "weights (checkpoint.pt)", file=sys.stderr)
    model = load_checkpoint(weights.path, str(device))
    cfg = checkpoint_config(weights.path)
    spec, strides = _spec(model, cfg, args.in_strides)
    experiments = experiments_of(args, cfg.in_strides)   # bad options before the corpus
    seqs, joints = corpus_sequences(args.corpus, args.split)
    if not seqs:
        raise PipelineError(f"{args.corpus}: no clips in split {args.split!r}")
    trained = checkpoint_joints(weights.path)
    if trained.names != joints.names:
        raise PipelineError(f"{weights.path}: trained on joints {trained.names}; the corpus "
                            f"has {joints.names}")
    annot3 = _corpus_config(args.corpus).get("annot3", "annot3")
    post, refinement = _refinement(weights.path, model.cfg.num_joints, spec, args.no_refine,
                                   device)
    report = evaluate_with_experiments(
        model, seqs, spec, strides, joints, experiments, protocol=args.protocol,
        flip_average=not args.no_flip, model_fps=args.model_fps, batch_size=args.batch_size,
        device=device, annot3=annot3, post=post)
    report.update(checkpoint=str(weights.path), weights=weights.describe(),
                  corpus=str(args.corpus), split=args.split)
    if refinement:
        report["refinement"] = refinement
    notice = _note_synthetic(args.corpus)
    if notice:
        report["notice"] = notice
    skipped = refinement is not None and post is None    # --no-refine on a refined file
    out = _report_stem(args.out, weights.path.parent,
                       args.split + ("_unrefined" if skipped else ""))
    title = f"{weights.path.name} on {args.split}" + \
        (", refined" if post else ", unrefined" if skipped else "")
    js, md = write_report(report, out, title)
    print(Path(md).read_text())
    print(f"wrote {js} and {md}", file=sys.stderr)
    _evaluation_pictures(report, Path(md), title)
    return 0


def _refinement(path: Path, num_joints: int, spec, no_refine: bool, device):
    """(evaluate's hook applying the checkpoint's refinement, or None; what the report
    says of it: None for a checkpoint without one)."""
    from .refine import job_refinement, load_refiner

    refiner = load_refiner(path, num_joints, device)
    if refiner is None:
        return None, None
    if no_refine:
        _say("--no-refine: the checkpoint's refinement is not applied")
        return None, f"not applied (--no-refine): {refiner.describe()}"
    _say(f"with {refiner.describe()}; --no-refine: without it")
    return job_refinement(refiner, spec), refiner.describe()


def _evaluation_pictures(report: dict, md: Path, title: str) -> None:
    """``<out>.png`` and ``<out>.html`` beside the report; without matplotlib one line."""
    from mocap_pipeline.report.viz import VizMissing

    from .eval_page import write_evaluation_page

    try:
        png, page = write_evaluation_page(report, md.read_text(), md.with_suffix(""), title)
    except VizMissing as missing:
        print(f"uplift: no figure: {missing}", file=sys.stderr)
        return
    print(f"wrote {png} and {page}", file=sys.stderr)


def _report_stem(given: str | None, run: Path, split: str) -> Path:
    """Where evaluate's report goes, without suffix: `given` (a folder, named with a
    trailing slash or existing: ``eval_<split>`` in it), else ``eval_<split>`` beside the
    weights."""
    if given is None:
        return run / f"eval_{split}"
    if given.endswith(("/", "\\")) or Path(given).is_dir():
        Path(given).mkdir(parents=True, exist_ok=True)
        return Path(given) / f"eval_{split}"
    return Path(given)


def _corpus_config(corpus: str) -> dict:
    """The settings a corpus was made with (its manifest's ``config``; the manifest was
    checked when its clips were read)."""
    import json

    return json.loads((Path(corpus) / "manifest.json").read_text()).get("config", {})


def _spec(model, cfg, strides):
    from mocap_pipeline.loader import WindowSpec

    if cfg is None:
        raise PipelineError("the checkpoint stores no training config (frames, strides)")
    strides = list(strides or cfg.in_strides)
    spec = WindowSpec(cfg.frames, cfg.out_stride, tuple(strides))
    if spec.tokens != model.cfg.tokens:
        raise PipelineError(f"model takes {model.cfg.tokens} tokens, the config "
                            f"{spec.tokens}")
    return spec, strides


def _predict(args: argparse.Namespace) -> int:
    from .checkpoint import checkpoint_config, checkpoint_joints, load_checkpoint, weights_file
    from .predict import predict_file
    from .refine import load_refiner
    from .training import resolve_device

    device = resolve_device(args.device)
    path = weights_file(args.checkpoint)
    model = load_checkpoint(path, str(device))
    cfg = checkpoint_config(path)
    s_in = args.in_stride or (cfg.eval_stride if cfg and cfg.eval_stride else None) or \
        (min(cfg.in_strides) if cfg else None)
    spec, _ = _spec(model, cfg, [s_in])
    adaptive = adaptive_settings(args, cfg.in_strides)[0] if args.adaptive else None
    post, refinement = None, None
    if Path(args.input).is_dir() or args.no_refine:
        post, refinement = _refinement(path, model.cfg.num_joints, spec, args.no_refine,
                                       device)
    elif load_refiner(path, model.cfg.num_joints) is not None:
        _say("the checkpoint's refinement is not applied: it reads camera intrinsics and "
             "root depths, which a keypoint file lacks (predict a corpus for it)")
    summary = predict_file(model, args.input, args.output, spec, s_in,
                           checkpoint_joints(path), args.split, not args.no_flip,
                           args.width, args.height, args.batch_size, device,
                           preview=args.preview, preview_sequence=args.preview_sequence,
                           adaptive=adaptive, post=post, refinement=refinement,
                           missing=args.missing, limits=read_limits(args),
                           warn=lambda line: _say(f"warning: {line}"))
    print(json.dumps(summary))
    _note_synthetic(args.input)
    return 0


def _note_synthetic(folder: str | Path) -> str | None:
    """The corpus's synthetic-data notice, said on stderr as ``uplift: note: ...``."""
    from mocap_pipeline.cli.common import note_synthetic

    return note_synthetic(folder, "uplift: ")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``uplift`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():  # the commands say it in one line (_note_synthetic)
        warnings.simplefilter("ignore", SyntheticDataWarning)
        return _command(args)


def _command(args: argparse.Namespace) -> int:
    from .train import TrainingInterrupted

    try:
        if args.command in ("train", "finetune", "refine"):
            return _train(args)
        if args.command == "evaluate":
            return _evaluate(args)
        return _predict(args)
    except TrainingInterrupted as exc:
        if os.environ.get("RANK", "0") == "0":  # torchrun's other ranks stopped with it
            print(f"uplift: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("uplift: interrupted", file=sys.stderr)
        return 130
    except PipelineError as exc:  # bad input / config (ConfigError): the message says which
        rank = os.environ.get("RANK", "0")
        print(f"uplift{'' if rank == '0' else f' (rank {rank})'}: error: {exc}",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
