"""Device check: the CUDA paths of ``uplift`` against the CPU (meant for a few minutes on one GPU).

Run it wherever a GPU is present (``--device cpu --quick`` runs the same steps small, on
the CPU, as a check of the script itself):

1. **Equality**: the paper's model (N = 351, 10.4 M parameters, drop path off) on one
   batch, forward and backward, on the CPU and on the device with TF32 off: the largest
   output and gradient differences relative to their scale (float32; a GPU's other
   summation order gives about 1e-6, a wrong kernel far more). Pass: below 1e-4.
2. **A 200-step run**: ``uplift.train.train`` on a small synthetic world corpus built here
   with the real pipeline, fresh views (in_view) built on the device, a small model; the
   loss must fall and stay finite. With ``--amp`` the same with bf16 autocast.
3. **Throughput at the paper's batch**: training steps of the paper's model at batch 512
   (256 windows and their mirrors, N = 351) on random inputs, fp32 and bf16: steps/s,
   windows/s; the step at batch 64 (one rank's share of 8); fresh-view batches of 512
   on the device, windows/s.
4. **What a full pre-training costs**: 100 epochs of 6,000 steps (600,000 steps, 307 M
   windows) at the measured fp32 step time, on one device and on 8 (data-parallel, batch
   64 per rank; communication not measured here, so a lower bound).

Prints one line per figure and exits 1 when a check fails.

    python benchmarks/device_check.py                   # on a GPU machine
    python benchmarks/device_check.py --device cpu --quick
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.config import DATA_DIR, load_config
from mocap_pipeline.loader import Corpus, PoseWindows
from mocap_pipeline.runner import run
from mocap_pipeline.synthetic import write_all, write_archive
from uplift.model import ModelConfig, UpliftUpsample, num_parameters
from uplift.recipe import load_recipe
from uplift.train import train, train_step
from uplift.training import build_optimizer

PAPER_STEPS = 100 * 6000
TOLERANCE = 1e-4


def paper_model(quick: bool) -> tuple[UpliftUpsample, object]:
    """(the amass_351 model with drop path off, its recipe); tiny with `quick`."""
    cfg = load_recipe("amass_351")
    if quick:
        cfg.frames, cfg.out_stride, cfg.in_strides = 61, 5, (5, 10)
        cfg.model = ModelConfig(d_joint=8, d_temp=32, spatial_blocks=1, temporal_blocks=1,
                                heads=2)
    cfg.model.drop_path = (0.0, 0.0, 0.0)
    cfg.model.num_joints, cfg.model.tokens = 17, cfg.spec().tokens
    cfg.model.check()
    torch.manual_seed(0)
    return UpliftUpsample(cfg.model), cfg


def random_batch(cfg, rows: int, device: torch.device) -> dict[str, torch.Tensor]:
    """Inputs of `rows` windows: 2D in [-1, 1], a key-frame every s_in tokens, 3D poses."""
    g = torch.Generator().manual_seed(1)
    m, j = cfg.spec().tokens, cfg.model.num_joints
    mask = torch.zeros(rows, m, dtype=torch.bool)
    stride = cfg.in_strides[0] // cfg.out_stride or 1
    mask[:, ::stride] = True
    return {"pose_2d": (torch.rand(rows, m, j, 2, generator=g) * 2 - 1).to(device),
            "keyframe_mask": mask.to(device),
            "pose_3d": (torch.randn(rows, m, j, 3, generator=g) * 0.3).to(device)}


def relative_gap(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double().cpu() - b.double().cpu()).abs().max() /
                 b.double().abs().max().clamp_min(1e-30))


def equality(device: torch.device, quick: bool) -> bool:
    """Forward outputs and gradients of one batch, CPU against `device`, TF32 off."""
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    model, cfg = paper_model(quick)
    batch = random_batch(cfg, 4, torch.device("cpu"))
    results = []
    for dev in (torch.device("cpu"), device):
        net = UpliftUpsample(cfg.model).to(dev)
        net.load_state_dict(model.state_dict())
        net.train()
        seq, cen = net(batch["pose_2d"].to(dev), batch["keyframe_mask"].to(dev))
        (seq.square().mean() + cen.square().mean()).backward()
        results.append((seq.detach(), cen.detach(),
                        {k: p.grad for k, p in net.named_parameters()}))
    out = max(relative_gap(results[1][0], results[0][0]),
              relative_gap(results[1][1], results[0][1]))
    grad = max(relative_gap(results[1][2][k], g) for k, g in results[0][2].items()
               if g is not None and g.abs().max() > 0)
    ok = out < TOLERANCE and grad < TOLERANCE
    print(f"equality ({num_parameters(model):,} parameters, CPU vs {device}, TF32 off): "
          f"outputs {out:.2e}, gradients {grad:.2e} relative -> {'ok' if ok else 'FAIL'}")
    return ok


def world_corpus(work: Path, quick: bool) -> Path:
    """A small world corpus of synthetic sequences, built with the real pipeline."""
    write_all(work / "models")
    archive = write_archive(work / "amass", 6 if quick else 24, 12.0, seed=0)
    text = (DATA_DIR / "demo.yaml").read_text() + "store: world\n"
    (work / "world.yaml").write_text(text)
    cfg = load_config(work / "world.yaml", input=str(archive),
                      body_models=str(work / "models"), output=str(work / "corpus"))
    run(cfg, workers=1, progress=False)
    return work / "corpus"


def short_run(corpus: Path, work: Path, device: torch.device, quick: bool,
              precision: str) -> bool:
    """200 steps (20 with `quick`) of a small model, fresh views on the device."""
    cfg = load_recipe("demo_cpu")
    steps = 20 if quick else 200
    cfg.views, cfg.view_rule, cfg.device, cfg.precision = "fresh", "in_view", str(device), \
        precision
    cfg.epochs, cfg.steps_per_epoch, cfg.val_interval = 2, steps // 2, 2
    t0 = time.perf_counter()
    history = train(corpus, work / f"run_{precision}", cfg)
    seconds = time.perf_counter() - t0
    first, last = history[0]["train_loss_m"], history[-1]["train_loss_m"]
    ok = bool(np.isfinite(last) and last < first)
    print(f"{steps}-step run ({precision}, fresh in_view views on {device}, batch "
          f"{cfg.batch_size}): loss {first:.4f} -> {last:.4f}, {steps / seconds:.1f} "
          f"steps/s with validation -> {'ok' if ok else 'FAIL'}")
    return ok


def step_time(device: torch.device, quick: bool, rows: int, amp: torch.dtype | None,
              repeats: int) -> float:
    """Seconds per training step of the paper's model at `rows` rows (best of repeats)."""
    model, cfg = paper_model(quick)
    model.to(device).train()
    opt = build_optimizer(model, cfg)
    batch = random_batch(cfg, rows, device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    best = float("inf")
    for i in range(repeats + 2):   # two warm-up steps
        sync()
        t0 = time.perf_counter()
        train_step(model, opt, None, batch, cfg, root=0, amp_dtype=amp)
        sync()
        if i >= 2:
            best = min(best, time.perf_counter() - t0)
    return best


def throughput(device: torch.device, quick: bool) -> tuple[float, float]:
    """(seconds per step at batch 512, at one rank's share of 8) of the paper's model."""
    rows = 32 if quick else 512
    repeats = 2 if quick else 10
    fp32 = step_time(device, quick, rows, None, repeats)
    print(f"paper model, batch {rows}, fp32: {1 / fp32:.2f} steps/s, "
          f"{rows / fp32:,.0f} windows/s ({fp32 * 1000:.1f} ms/step)")
    bf16_ok = device.type == "cpu" or torch.cuda.is_bf16_supported()
    if bf16_ok:
        bf16 = step_time(device, quick, rows, torch.bfloat16, repeats)
        print(f"paper model, batch {rows}, bf16 autocast: {1 / bf16:.2f} steps/s "
              f"({bf16 * 1000:.1f} ms/step, {fp32 / bf16:.2f}x fp32)")
    share = step_time(device, quick, rows // 8, None, repeats)
    print(f"paper model, batch {rows // 8} (one rank's share of 8), fp32: "
          f"{share * 1000:.1f} ms/step")
    return fp32, share


def fresh_views(corpus: Path, device: torch.device, quick: bool) -> None:
    _, cfg = paper_model(quick)
    ds = PoseWindows(Corpus(corpus, "train", world=True), cfg.spec(), train=True,
                     views="fresh", view_rule="in_view", view_device=device)
    rows = min(512, len(ds))
    rng = np.random.default_rng(0)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    best = float("inf")
    for i in range(5):
        idx = rng.integers(len(ds), size=rows)
        sync()
        t0 = time.perf_counter()
        ds.batch(idx)
        sync()
        if i:
            best = min(best, time.perf_counter() - t0)
    print(f"fresh-view batches (in_view, N = {cfg.frames}, {rows} windows) on {device}: "
          f"{rows / best:,.0f} windows/s")


def cost(fp32: float, share: float, device: str, quick: bool) -> None:
    hours = PAPER_STEPS * fp32 / 3600
    hours8 = PAPER_STEPS * share / 3600
    what = "the quick model's (not the paper's) " if quick else ""
    print(f"full AMASS pre-training at {what}step times ({PAPER_STEPS:,} steps, 307 M "
          "windows): "
          f"{hours:,.1f} h on one {device}; at least {hours8:,.1f} h on 8 (batch 64 per "
          "rank, communication not measured)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda", help="cuda, cuda:N, or cpu (a dry run)")
    ap.add_argument("--quick", action="store_true", help="small sizes (the CPU dry run)")
    ap.add_argument("--amp", action="store_true", help="also a bf16 200-step run")
    args = ap.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("device_check: no CUDA device visible; nothing to check (use --device cpu "
              "--quick to try the script)", file=sys.stderr)
        return 2
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else \
        platform.processor() or platform.machine()
    print(f"device: {name}; torch {torch.__version__}; python {platform.python_version()}")
    warnings.filterwarnings("ignore", message=".*SYNTHETIC body models")
    ok = equality(device, args.quick)
    fp32, share = throughput(device, args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        corpus = world_corpus(Path(tmp), args.quick)
        fresh_views(corpus, device, args.quick)
        ok &= short_run(corpus, Path(tmp), device, args.quick, "fp32")
        if args.amp:
            ok &= short_run(corpus, Path(tmp), device, args.quick, "bf16")
    cost(fp32, share, name, args.quick)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
