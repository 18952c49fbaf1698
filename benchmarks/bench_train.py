"""Training: a learning check on the demo corpus, batch diversity of the two shuffles, and
the speed of the paper-size model on this machine.

1. Learning check: a small model (13 tokens, d_temp 64, 245 k parameters) trained on the
   demo corpus's train split must score well below the mean-pose baseline on its
   validation split (the mean root-relative training pose, and the zero pose, scored on
   the same validation centres).
2. Shuffle diversity: distinct clips and shards per batch of 256 loaded windows, one
   global permutation per pass vs the loader's ShardMixSampler (4 shards at a time), on
   the demo corpus and on an AMASS-sized index (68 shards of about 600 clips, the
   pipeline's default 500,000 frames per shard; no data is read).
3. Speed of the paper's model (N = 351, 10.4 M parameters; N = 81): training steps/s and
   windows/s (forward, backward, AdamW) at a CPU-sized batch, and loader windows/s.

The demo corpus is built with 32 views per sequence: with the tests' 2 views its train
split holds 18 clips, i.e. 18 viewing directions, too few to learn the subject's
orientation from 2D, and no model gets much below the mean pose there. Exit status 1 when
the learning check fails (best validation MPJPE not below 0.8 x the mean-pose baseline).

    python benchmarks/bench_train.py --steps 1600
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.config import load_config
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from mocap_pipeline.runner import run
from mocap_pipeline.synthetic import write_all, write_demo_archive
from uplift.data import StreamBatches, WindowStream, batch_diversity
from uplift.model import ModelConfig, UpliftUpsample, num_parameters
from uplift.recipe import TrainConfig, load_recipe
from uplift.train import baseline_scores, train, train_step
from uplift.training import build_optimizer

CORPUS_CONFIG = """
input: amass
body_models: models
output: corpus
regressor: h36m17
joint_set: h36m17
fps: 50.0
splits: amass
rig: h36m
views_per_sequence: 32
format: parquet
shard_frames: 20000
seed: 7
"""


def demo_corpus(root: Path) -> Path:
    write_all(root / "models")
    write_demo_archive(root / "amass")
    (root / "demo.yaml").write_text(CORPUS_CONFIG)
    cfg = load_config(root / "demo.yaml", output=str(root / "corpus"))
    run(cfg, workers=1, progress=False)
    return Path(cfg.output)


def learning_check(corpus: Path, out: Path, steps: int, threads: int) -> dict:
    torch.set_num_threads(threads)
    cfg = TrainConfig(frames=25, out_stride=2, in_strides=(2, 4), batch_size=32,
                      steps_per_epoch=max(1, steps // 8), epochs=8, lr=2e-3,
                      weight_decay=1e-5, lr_decay=0.85, ema=0.99, val_centre_stride=4,
                      device="cpu", model=ModelConfig(d_joint=16, d_temp=64, spatial_blocks=1,
                                                      temporal_blocks=2, heads=4,
                                                      drop_path=0.0))
    base = baseline_scores(corpus, cfg)
    t0 = time.perf_counter()
    history = train(corpus, out, cfg)
    seconds = time.perf_counter() - t0
    best = min(h["mpjpe_mm"] for h in history if "mpjpe_mm" in h)
    return {"steps": history[-1]["steps"], "seconds": round(seconds, 1),
            "val_mpjpe_mm_per_epoch": [round(h.get("mpjpe_mm", float("nan")), 1)
                                       for h in history],
            "best_val_mpjpe_mm": round(best, 1), **{k: round(v, 1) for k, v in base.items()},
            "ratio_to_mean_pose": round(best / base["mean_pose_mpjpe_mm"], 3)}


@dataclass
class _Shard:
    """The index fields of a loader shard (no frames are ever read)."""

    clip_ids: np.ndarray
    lengths: np.ndarray
    starts: np.ndarray
    frames: int


class _IndexOnlyCorpus:
    """Clip lengths of an AMASS-sized corpus, for sampling orders only (no data)."""

    cache_shards = 0

    def __init__(self, shards: int, clips: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self._lengths = [rng.integers(100, 1500, clips) for _ in range(shards)]
        self.shards = [_Shard(np.arange(clips), n, np.concatenate([[0], np.cumsum(n)[:-1]]),
                              int(n.sum())) for n in self._lengths]

    def clip_lengths(self) -> list[np.ndarray]:
        return self._lengths


def diversity(corpus_or_index, spec: WindowSpec, batches: int = 200) -> dict:
    ds = PoseWindows(corpus_or_index, spec, train=True)
    out = {"windows": len(ds)}
    for name, stream in (("global", WindowStream(ds, 256, shuffle="global")),
                         ("shard_mix_4", WindowStream(ds, 256, shuffle="shards",
                                                      shards_at_once=4))):
        out[name] = {k: round(v, 1) for k, v in batch_diversity(ds, stream, batches).items()}
    return out


def model_speed(tokens: int, batch: int, steps: int, threads: int) -> dict:
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = UpliftUpsample(ModelConfig(tokens=tokens))
    opt = build_optimizer(model, TrainConfig())  # the trainer's: the authors' AdamW
    x = torch.randn(batch, tokens, 17, 2)
    mask = torch.zeros(batch, tokens, dtype=torch.bool)
    mask[:, ::2] = True
    y = torch.randn(batch, tokens, 17, 3) * 0.2
    model.train()
    batch_data, cfg = {"pose_2d": x, "keyframe_mask": mask, "pose_3d": y}, TrainConfig()

    def step() -> None:  # the trainer's own step (forward, loss, backward, AdamW)
        train_step(model, opt, None, batch_data, cfg, root=0)

    step()  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    dt = (time.perf_counter() - t0) / steps
    return {"tokens": tokens, "parameters": num_parameters(model), "batch": batch,
            "threads": threads, "steps_per_s": round(1 / dt, 3),
            "windows_per_s": round(batch / dt, 1),
            "seconds_per_paper_step_512": round(dt * 512 / batch, 1)}


def loader_speed(corpus: Path, steps: int) -> dict:
    cfg = load_recipe("amass_351")
    c = Corpus(corpus, "train")
    ds = PoseWindows(c, cfg.spec(), train=True)
    stream = WindowStream(ds, 256)
    batches = StreamBatches(ds, stream, True, c.flip_perm)

    def one_by_one(step: int) -> None:  # the baseline: ds[i] per row, as before batching
        index, mirrored, passes = stream.windows(step)
        for i, m, p in zip(index.tolist(), mirrored.tolist(), passes.tolist(), strict=True):
            ds.set_epoch(2 * p + int(m))
            ds[i]

    batches[0]
    one_by_one(0)
    dt, base = [], []
    for k in range(1, steps + 1):  # alternately, so load from other jobs hits both
        t0 = time.perf_counter()
        batches[k]
        dt.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        one_by_one(k)
        base.append(time.perf_counter() - t0)
    return {"loaded_windows_per_s": round(256 / min(dt), 1), "batch_rows": 512,
            "seconds_per_batch": round(min(dt), 3),
            "baseline_windows_per_s": round(256 / min(base), 1),
            "ratio_to_baseline": round(min(base) / min(dt), 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1600, help="learning-check steps")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--speed-batch", type=int, default=16)
    ap.add_argument("--speed-steps", type=int, default=3)
    ap.add_argument("--work", default=None, help="folder for the demo corpus (default tmp)")
    ap.add_argument("--skip-learning", action="store_true", help="speed and diversity only")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message=".*SYNTHETIC body models")
    print(json.dumps({"machine": platform.machine(), "processor": platform.processor(),
                      "torch": torch.__version__, "threads": args.threads}))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.work or tmp)
        root.mkdir(parents=True, exist_ok=True)
        corpus = root / "corpus" if (root / "corpus" / "manifest.json").is_file() \
            else demo_corpus(root)
        spec351 = load_recipe("amass_351").spec()
        print(json.dumps({"diversity_demo_corpus": diversity(Corpus(corpus, "train"),
                                                             spec351, 20)}))
        print(json.dumps({"diversity_amass_sized": diversity(_IndexOnlyCorpus(68, 600),
                                                             spec351)}))
        print(json.dumps({"loader": loader_speed(corpus, 3)}))
        for tokens in (71, 41):
            print(json.dumps({"paper_model_speed": model_speed(
                tokens, args.speed_batch, args.speed_steps, args.threads)}))
        if args.skip_learning:
            return 0
        run_dir = root / f"learn-{time.time_ns()}"
        check = learning_check(corpus, run_dir, args.steps, args.threads)
        print(json.dumps({"learning_check": check}))
    ok = check["ratio_to_mean_pose"] < 0.8
    print(f"learning check {'passed' if ok else 'FAILED'}: best validation MPJPE "
          f"{check['best_val_mpjpe_mm']} mm vs mean training pose "
          f"{check['mean_pose_mpjpe_mm']} mm (zero pose {check['zero_pose_mpjpe_mm']} mm)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
