"""Model cost as the paper reports it (its complexity tables): parameters, FLOPs of one
forward pass, forward passes and 2D poses per second of 50 Hz video, and forward passes
and poses per second measured on this machine, for each key-frame stride s_in.

The paper's two models (N = 81, s_out 2, s_in 4 / 10 / 20; N = 351, s_out 5, s_in 5 /
10 / 20; 10.4 M parameters each), or a trained checkpoint's model and strides, on the
CPU and, when torch sees one, on the GPU. What each figure is: ``uplift.cost``. In short:
FLOPs are torch's counts of products (2 per multiply-add); "all tokens" is the pass as
this model runs it (the spatial stage on every token, as the authors' code), "key-frame
spatial" counts the spatial stage for the key-frames alone, which is the paper's count;
PPS = passes/s x s_out (the model's poses; the paper's "w/o CPN", without 2D estimation
and without flip averaging, which halves it). The measured speed does not depend on s_in
here, since every token runs.

    python benchmarks/bench_model.py                    # the paper's models: CPU (+ GPU)
    python benchmarks/bench_model.py --checkpoint runs/ft --device cpu
    python benchmarks/bench_model.py --quick            # a tiny model, 0.2 s per row
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from dataclasses import asdict
from pathlib import Path

import torch

from mocap_pipeline.loader import WindowSpec
from uplift.cost import CostRow, cost_rows
from uplift.model import ModelConfig, UpliftUpsample

#: the paper's models: (N, s_out, s_in of its table, tokens)
PAPER = ((81, 2, (4, 10, 20), 41), (351, 5, (5, 10, 20), 71))
#: the paper's figures (complexity tables, NVIDIA 1080Ti): (N, s_in) -> (FLOPs M, PPS)
PAPER_FIGURES = {(81, 4): (564, 326), (81, 10): (543, 334), (81, 20): (535, 337),
                 (351, 5): (1062, 704), (351, 10): (999, 759), (351, 20): (966, 827)}


def models(args: argparse.Namespace) -> list[tuple[UpliftUpsample, WindowSpec, tuple]]:
    """(model, windows, strides) to measure: the paper's, a checkpoint's, or a tiny one."""
    if args.checkpoint:
        from uplift.checkpoint import checkpoint_config, load_checkpoint, weights_file

        path = weights_file(args.checkpoint)
        cfg = checkpoint_config(path)
        if cfg is None:
            raise SystemExit(f"{path}: no training config (frames, strides) stored")
        return [(load_checkpoint(path), cfg.spec(), tuple(cfg.in_strides))]
    if args.quick:
        tiny = ModelConfig(tokens=13, d_joint=8, d_temp=32, spatial_blocks=1,
                           temporal_blocks=1, heads=2)
        return [(UpliftUpsample(tiny), WindowSpec(25, 2, (2, 4)), (2, 4))]
    return [(UpliftUpsample(ModelConfig(tokens=m)), WindowSpec(n, s_out, strides), strides)
            for n, s_out, strides, m in PAPER]


def devices(name: str) -> list[str]:
    if name == "auto":
        return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    return [name]


def mega(v: float | None) -> str:
    return "–" if v is None else f"{v / 1e6:,.1f} M"


def num(v: float | None, digits: int = 0) -> str:
    return "–" if v is None else f"{v:,.{digits}f}"


def table(rows: list[CostRow]) -> list[str]:
    """The Markdown table of `rows`, the paper's figures beside where it has them."""
    lines = ["| N | s_out | s_in | parameters | FLOPs / pass, all tokens | FLOPs / pass, "
             "key-frame spatial (paper's count) | key-frames / window | passes / s of "
             "video | 2D poses / s of video | device, batch | passes / s | PPS | x real "
             "time | paper: FLOPs, PPS (1080Ti) |", "|---" * 14 + "|"]
    for r in rows:
        paper = PAPER_FIGURES.get((r.frames, r.s_in))
        lines.append(
            f"| {r.frames} | {r.out_stride} | {r.s_in} | {r.parameters:,} | {mega(r.flops)} | "
            f"{mega(r.flops_keyframes)} | {r.mean_keyframes:g} | {num(r.passes_per_video_s, 1)}"
            f" | {num(r.poses_2d_per_video_s, 1)} | {r.device}, {r.batch} | "
            f"{num(r.passes_per_s)} | {num(r.poses_per_s)} | {num(r.realtime, 1)} | "
            + (f"{paper[0]} M, {paper[1]} |" if paper else "– |"))
    return lines


def machine(device: str) -> str:
    if device.startswith("cuda"):
        return f"{torch.cuda.get_device_name(0)}, torch {torch.__version__}"
    return (f"CPU {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"{torch.get_num_threads()} torch threads, torch {torch.__version__}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--checkpoint", help="a trained model (weights file or run folder) "
                    "instead of the paper's two")
    ap.add_argument("--device", default="auto", help="auto (the CPU, and the GPU when "
                    "present), cpu, cuda")
    ap.add_argument("--batch-cpu", type=int, default=64, help="windows per call on the CPU")
    ap.add_argument("--batch-gpu", type=int, default=512, help="windows per call on a GPU")
    ap.add_argument("--seconds", type=float, default=3.0, help="measuring time per row")
    ap.add_argument("--fps", type=float, default=50.0, help="the video's frame rate, Hz")
    ap.add_argument("--threads", type=int, default=None, help="torch threads on the CPU")
    ap.add_argument("--quick", action="store_true", help="a tiny model, 0.2 s per row")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    seconds = 0.2 if args.quick else args.seconds
    every = []
    for device in devices(args.device):
        batch = args.batch_gpu if device.startswith("cuda") else args.batch_cpu
        print(f"## {device}: {machine(device)}\n")
        rows = [r for model, spec, strides in models(args)
                for r in cost_rows(model, spec, strides, fps=args.fps, device=device,
                                   batch=batch, seconds=seconds)]
        print("\n".join(table(rows)) + "\n")
        every += rows
    if args.json:
        Path(args.json).write_text(json.dumps(
            [asdict(r) | {"poses_per_s": r.poses_per_s, "realtime": r.realtime}
             for r in every], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
