"""Transfer: does pre-training on a synthetic AMASS-like world corpus help a small
Human3.6M-format target at equal compute? (issue 18, part 5)

Pre-training: the long-locomotion archive plus the demo archive through the shipped
configs: ``amass_h36m_world`` (``store: world``, trained with ``views: fresh``, rule
``in_view``: a camera of the Human3.6M rig drawn and the window placed for every window
and pass) and ``amass_h36m`` (the same motions as 4 stored views, ``views: stored``);
the AMASS split table, ``train`` split (15,741 world frames at 50 Hz).

Target: ``mocap-pipeline h36m`` on VideoPose3D-layout files written here
(``data_3d_h36m.npz``, 32 joints of which the 17 kept are real; a 2D detection file).
Other motions: another archive (``write_archive`` seed 18: other motion seeds, body
shapes, frame rates), its in-place kinds and walks only (stand, arm swing, squat, jump,
turn, walk), each turned to a random heading, centred on the stage and cut to its span
inside all four cameras' images, as Human3.6M subjects stay in view; the subject's real
calibrated cameras (no placement). S1, S5, S6, S7, S8 train, S9, S11 test, one 4 s
sequence per kind and subject: 23,664 training frames (4 cameras), Human3.6M has 1.5 M.
Detector-like 2D (px, 1000 x 1000 images): per-joint Gaussian noise, 2.5 px on the torso
to 6 px on wrists and ankles (detectors localise extremities worst), AR(1) over frames
with rho 0.8 at 50 Hz (neighbouring images look alike, so errors persist), and outlier
bursts (0.3 % of joint-frames start one, 3-10 frames, Student-t offset, 3 dof, 15 px
scale: the heavy tail of wrong peaks). Pre-training 2D is the clean projection.

Arms per seed, one recipe for all (``bench_train``'s 245 k-parameter model; N = 61,
s_out = 5, 13 tokens, s_in 5 / 10 / 20; lr and weight decay x ``lr_decay`` every
``EPOCH_STEPS`` steps from each run's start; no per-arm tuning): (a) scratch, F target
steps; (b) scratch, P + F (equal compute; (a) is that run stopped at F, a step's batch
and rates depend on the step alone, and (b) resumes it); (c) fresh-view pre-training P,
then F target steps; (d) the same on the 4 stored views. Plus the mean root-relative
training pose of the target. Scored by the authors' protocol (``evaluate_sequences``,
h36m; last weights) on S9 / S11: AW-MPJPE at s_in 5 / 10 / 20, all frames and
key-frames, mean and [min-max] over seeds. Diagnostics: validation curves (S9 / S11,
``history.json``), scratch at F, 2F, ..., the pre-trained weights zero-shot on the
target with detector and with clean 2D, and ``--train-subjects`` for a smaller target.

    python benchmarks/bench_transfer.py --out transfer.json        # ~25 min, 1 thread
    python benchmarks/bench_transfer.py --quick --out quick.json   # ~2 min smoke run
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline import synthetic
from mocap_pipeline.cli import main as pipeline_cli
from mocap_pipeline.cli.h36m_demo import ARCHIVE_KINDS, world_motions
from mocap_pipeline.config import load_config
from mocap_pipeline.loader import Corpus
from mocap_pipeline.runner import run
from mocap_pipeline.shipped_configs import PIPELINE_DIR
from mocap_pipeline.sources import h36m
from mocap_pipeline.synthetic.h36m_prepared import write_prepared
from uplift.checkpoint import load_checkpoint
from uplift.evaluate import corpus_sequences, evaluate_sequences, score_predictions
from uplift.model import ModelConfig
from uplift.recipe import TrainConfig
from uplift.train import train

SUBJECTS = h36m.TRAIN_SUBJECTS + h36m.TEST_SUBJECTS
#: target kinds (write_archive's cycle of 8; runs and long walks leave the stage) -> action
TARGET_ACTIONS = {"walk": "Walking", "turn": "Turning", "arm_swing": "ArmSwing",
                  "squat": "Squat", "jump": "Jumping", "stand": "Standing"}
EPOCH_STEPS = 100
FRAMES, S_IN = 61, (5, 10, 20)


@dataclass(frozen=True)
class Sizes:
    """How big the run is: pre-training steps P, fine-tuning steps F (multiples of
    EPOCH_STEPS), seeds, windows per step (mirrors included), target seconds."""

    pre_steps: int = 2100
    fine_steps: int = 700
    seeds: int = 3
    batch: int = 32
    seconds: float = 4.0
    train_subjects: int = 5  # the first k of S1, S5, S6, S7, S8 (fewer: a smaller target)


QUICK = Sizes(pre_steps=200, fine_steps=100, seeds=1, batch=32, seconds=2.0)


# ------------------------------------------------------------------ corpora


def shipped_corpus(name: str, root: Path, source: Path, out: Path) -> Path:
    """Run the shipped pipeline config `name` on the synthetic archive `source`."""
    cfg = load_config(PIPELINE_DIR / f"{name}.yaml", input=str(source),
                      body_models=str(root / "models"), output=str(out),
                      regressor="h36m17", splits="amass", shard_frames=200_000)
    run(cfg, workers=1, progress=False)
    return out


def pretraining_corpora(root: Path) -> tuple[Path, Path]:
    """(world corpus, 4-view corpus) of the long archive plus the demo archive."""
    synthetic.write_demo_archive(root / "pre")
    synthetic.write_long_archive(root / "pre")
    return (shipped_corpus("amass_h36m_world", root, root / "pre", root / "pre_world"),
            shipped_corpus("amass_h36m", root, root / "pre", root / "pre_views4"))


def target_motions(root: Path, seconds: float) -> dict[str, dict[str, np.ndarray]]:
    """{subject: {action: (T, 17, 3) world metres}}: write_archive's sequences (group g of
    8 kinds -> subject g), joints by the world-corpus pipeline, kinds not in
    TARGET_ACTIONS dropped."""
    arch = synthetic.write_archive(root / "tgt_amass", ARCHIVE_KINDS * len(SUBJECTS), seconds,
                                   seed=18)
    world = shipped_corpus("amass_h36m_world", root, arch, root / "tgt_world")
    return world_motions(world, SUBJECTS, TARGET_ACTIONS)


def videopose3d_files(motions: dict, folder: Path, keep: tuple[str, ...], seed: int = 5
                      ) -> tuple[Path, Path, dict]:
    """data_3d_h36m.npz and a noisy 2D detection file of the staged motions of the
    subjects in `keep` (``synthetic.h36m_prepared``); their paths and statistics."""
    files = write_prepared(motions, folder, keep=keep, seed=seed, min_frames=FRAMES)
    return files.data_3d, files.data_2d, files.stats


def h36m_corpus(out: Path, data_3d: Path, data_2d: Path | None) -> Path:
    """``mocap-pipeline h36m`` (without `data_2d`: the 2D projected from the 3D)."""
    args = ["h36m", "--data-3d", str(data_3d), "--output", str(out)]
    code = pipeline_cli(args + (["--data-2d", str(data_2d)] if data_2d else []))
    if code:
        raise SystemExit(f"mocap-pipeline h36m failed ({code})")
    return out


def target_corpora(root: Path, sizes: Sizes) -> tuple[Path, Path, dict]:
    """The Human3.6M-format target corpus with detector-like 2D, the same with the clean
    projection (for the domain-gap diagnostics), and the 2D noise statistics."""
    keep = h36m.TRAIN_SUBJECTS[:sizes.train_subjects] + h36m.TEST_SUBJECTS
    p3, p2, stats = videopose3d_files(target_motions(root, sizes.seconds), root / "vp3d",
                                      keep)
    noisy = h36m_corpus(root / "target", p3, p2)
    stats["train_frames"] = int(sum(n.sum() for n in Corpus(noisy, "train").clip_lengths()))
    return noisy, h36m_corpus(root / "target_clean", p3, None), stats


# ------------------------------------------------------------------ training


def recipe(sizes: Sizes, seed: int, steps: int, **keys) -> TrainConfig:
    """The one recipe of every run (keys: views, val_split); `steps` in all."""
    return TrainConfig(frames=FRAMES, out_stride=5, in_strides=S_IN, batch_size=sizes.batch,
                       steps_per_epoch=EPOCH_STEPS, epochs=-(-steps // EPOCH_STEPS),
                       max_steps=steps, lr=1e-3, weight_decay=1e-5, lr_decay=0.93,
                       val_centre_stride=8, val_interval=max(1, sizes.fine_steps
                                                             // EPOCH_STEPS // 2),
                       eval_weights="last", seed=seed, device="cpu",
                       model=ModelConfig(d_joint=16, d_temp=64, spatial_blocks=1,
                                         temporal_blocks=2, heads=4, drop_path=0.0),
                       **keys)


def score(run_dir: Path, target: Path) -> dict:
    """AW-MPJPE (mm) of the run's last weights on the target's test split, per s_in."""
    model = load_checkpoint(run_dir / "checkpoint.pt")
    seqs, joints = corpus_sequences(target, "test")
    cfg = recipe(Sizes(), 0, 1)
    report = evaluate_sequences(model, seqs, cfg.spec(), S_IN, joints, "h36m")
    return summary(report["results"])


def summary(results: list[dict]) -> dict:
    """{"all_5": mm, "key_5": mm, ...} from evaluate_sequences / score_predictions."""
    out = {}
    for s_in, r in zip(S_IN, results, strict=True):
        out[f"all_{s_in}"] = r["all_frames"]["aw_mpjpe_mm"]
        out[f"key_{s_in}"] = r["key_frames"]["aw_mpjpe_mm"]
    return out


def mean_pose_scores(target: Path) -> dict:
    """The mean root-relative training pose, scored as a prediction by the protocol."""
    train_seqs, joints = corpus_sequences(target, "train")
    mean = np.concatenate([s.pose_3d - s.pose_3d[:, joints.root:joints.root + 1]
                           for s in train_seqs]).mean(0)
    seqs, _ = corpus_sequences(target, "test")
    preds = [np.broadcast_to(mean, s.pose_3d.shape) for s in seqs]
    return summary([score_predictions(seqs, preds, s, joints, "h36m") for s in S_IN])


def curve(run_dir: Path) -> list[list[float]]:
    """[steps, validation AW-MPJPE mm] of a run's validations."""
    rows = json.loads((run_dir / "history.json").read_text())
    return [[r["steps"], round(r.get("aw_mpjpe_mm", r.get("mpjpe_mm")), 1)]
            for r in rows if "mpjpe_mm" in r]


def timed(fn, *args, **kwargs) -> float:
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t0


def scratch_arms(target: Path, runs: Path, sizes: Sizes, seed: int) -> dict:
    """(a) at F and every F after it up to (b) at P + F: one run, resumed."""
    out, seconds, d = {}, {}, runs / f"scratch_s{seed}"
    total = sizes.pre_steps + sizes.fine_steps
    stops = sorted({*range(sizes.fine_steps, total, sizes.fine_steps), total})
    for steps in stops:
        cfg = recipe(sizes, seed, total, val_split="test")
        cfg = replace(cfg, max_steps=steps)
        seconds[steps] = round(timed(train, target, d, cfg, resume=steps != stops[0]), 1)
        out[steps] = score(d, target)
    return {"a": out[sizes.fine_steps], "b": out[total], "scratch_by_steps": out,
            "seconds_a": seconds[stops[0]], "seconds_ab": round(sum(seconds.values()), 1),
            "curve_b": curve(d)}


def pretrained_arm(pre: Path, views: str, target: dict[str, Path], runs: Path, sizes: Sizes,
                   seed: int) -> dict:
    """Pre-train P steps on `pre` with `views`, fine-tune F steps on the noisy target;
    the pre-trained weights scored zero-shot on the noisy and the clean target too."""
    p, f = runs / f"pre_{views}_s{seed}", runs / f"fine_{views}_s{seed}"
    t_pre = timed(train, pre, p, recipe(sizes, seed, sizes.pre_steps, views=views))
    t_fine = timed(train, target["noisy"], f, recipe(sizes, seed, sizes.fine_steps,
                                                     val_split="test"),
                   init=p / "checkpoint.pt")
    return {"scores": score(f, target["noisy"]), "seconds_pre": round(t_pre, 1),
            "seconds_fine": round(t_fine, 1),
            "zero_shot": {k: score(p, v) for k, v in target.items()},
            "curve_pre": curve(p), "curve_fine": curve(f)}


# ------------------------------------------------------------------ report


ARMS = (("a", "scratch, F steps"), ("b", "scratch, P+F steps"),
        ("c", "fresh views P + F"), ("d", "4 stored views P + F"))


def cells(runs: list[dict], cols: list[str]) -> str:
    """' | '-joined mean [min-max] of each column over the runs."""
    return " | ".join(f"{np.mean([r[c] for r in runs]):.1f} [{min(r[c] for r in runs):.1f}-"
                      f"{max(r[c] for r in runs):.1f}]" for c in cols)


def arm_seconds(row: dict) -> dict[str, float]:
    """Wall seconds of each arm of one seed ((a) is part of (b))."""
    return {"a": row["seconds_a"], "b": row["seconds_ab"],
            **{k: row[f"detail_{k}"]["seconds_pre"] + row[f"detail_{k}"]["seconds_fine"]
               for k in "cd"}}


def table(results: dict, sizes: Sizes) -> str:
    """Markdown: mean [min-max] over seeds of every arm and score, the mean pose, the
    pre-trained weights zero-shot, and wall seconds per arm."""
    cols = [f"{w}_{s}" for w in ("all", "key") for s in S_IN]
    seeds = results["seeds"]
    lines = [f"P = {sizes.pre_steps}, F = {sizes.fine_steps}, batch {sizes.batch}, "
             f"{sizes.seeds} seeds, {sizes.train_subjects} training subjects; AW-MPJPE mm "
             "on S9/S11, mean [min-max] over seeds", "",
             "| arm | " + " | ".join(c.replace("_", " s_in ") for c in cols) + " | wall s |",
             "|" + "---|" * (len(cols) + 2)]
    for key, name in ARMS:
        wall = np.mean([arm_seconds(r)[key] for r in seeds])
        lines.append(f"| ({key}) {name} | {cells([r[key] for r in seeds], cols)} | "
                     f"{wall:.0f} |")
    mp = results["mean_pose"]
    lines.append("| mean pose | " + " | ".join(f"{mp[c]:.1f}" for c in cols) + " | |")
    for key, views in (("c", "fresh"), ("d", "stored")):
        for target in ("noisy", "clean"):
            runs = [r[f"detail_{key}"]["zero_shot"][target] for r in seeds]
            lines.append(f"| {views}-view pre-training alone, {target} 2D | "
                         f"{cells(runs, cols)} | |")
    return "\n".join(lines)


def one_seed(corpora: dict, target: dict[str, Path], runs: Path, sizes: Sizes, seed: int
             ) -> dict:
    """All four arms of one seed, with their wall times."""
    row = scratch_arms(target["noisy"], runs, sizes, seed)
    for key, views, corpus in (("c", "fresh", corpora["world"]),
                               ("d", "stored", corpora["views4"])):
        arm = pretrained_arm(corpus, views, target, runs, sizes, seed)
        row[key] = arm.pop("scores")
        row[f"detail_{key}"] = arm
    print(json.dumps({"seed": seed, **{k: row[k] for k in "abcd"},
                      "seconds": arm_seconds(row)}, default=lambda v: round(v, 1)),
          flush=True)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a ~2 minute smoke run")
    ap.add_argument("--out", default=None, help="JSON file of every figure")
    ap.add_argument("--work", default=None, help="folder for corpora and runs (default tmp)")
    ap.add_argument("--seeds", type=int, default=0, help="seeds (default 3, quick 1)")
    ap.add_argument("--train-subjects", type=int, default=5, choices=range(1, 6),
                    help="target training subjects (a smaller target: the data-limited case)")
    args = ap.parse_args()
    sizes = replace(QUICK if args.quick else Sizes(), train_subjects=args.train_subjects)
    sizes = replace(sizes, seeds=args.seeds or sizes.seeds)
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message=".*SYNTHETIC body models")
    machine = {"machine": platform.machine(), "processor": platform.processor(),
               "python": platform.python_version(), "torch": torch.__version__,
               "torch_threads": torch.get_num_threads()}
    print(json.dumps(machine))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.work or tmp)
        synthetic.write_all(root / "models")
        world, views4 = pretraining_corpora(root)
        noisy, clean, noise = target_corpora(root, sizes)
        target = {"noisy": noisy, "clean": clean}
        print(json.dumps({"target_2d_noise": noise, "corpora_s": round(
            time.perf_counter() - t0, 1)}))
        results = {"machine": machine, "sizes": vars(sizes), "target_2d_noise": noise,
                   "mean_pose": mean_pose_scores(noisy), "seeds": []}
        for seed in range(sizes.seeds):
            results["seeds"].append(one_seed({"world": world, "views4": views4}, target,
                                             root / "runs", sizes, seed))
    results["wall_s"] = round(time.perf_counter() - t0, 1)
    print(table(results, sizes))
    print(f"wall time {results['wall_s']} s")
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
