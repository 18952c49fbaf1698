"""Long windows on long motion: how much placement cuts, on the long synthetic archive.

Writes the synthetic body models and the long-locomotion archive (8 sequences of 20 to
60 s: straight walks and runs, circles, walks with turns and standing phases), converts it
with the Human3.6M rig once per placement method (``region``: today's rule, the root kept
in the rig's floor region plus ``root_slack_m``; ``view``: every joint in the image and
the root depth in a configured range) and prints, for each, what ``mocap-pipeline report``
prints (the share of N = 81 and N = 351 window frames that are edge padding beyond the
sequences' ends and beyond clip cuts, root depths against the rig's range and the
configured one) plus the joints outside the image, clips, frames and the time it took.

    python benchmarks/bench_placement.py [--methods region view] [--min-depth 3 --max-depth 10]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from mocap_pipeline.config import load_config
from mocap_pipeline.report import collect, corpus_statistics
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard_data, validate_corpus
from mocap_pipeline.synthetic import write_all, write_long_archive

CONFIG = """
input: amass
body_models: models
output: corpus-{method}
regressor: h36m17
joint_set: h36m17
fps: 50.0
splits: amass
rig: h36m
views_per_sequence: 4
placement: {placement}
format: parquet
shard_frames: 100000
seed: 0
"""


def joints_outside(folder: Path, margin_px: float) -> tuple[int, int]:
    """(joints outside the image or closer than margin_px to its border, all joints)."""
    manifest = json.loads((folder / "manifest.json").read_text())
    outside = total = 0
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"],
                               only=("camera_width", "camera_height", "joints_2d"))
        size = np.repeat(np.stack([data.columns["camera_width"],
                                   data.columns["camera_height"]], 1),
                         np.diff(data.offsets["joints_2d"]), axis=0)[:, None, :]
        uv = data.frames["joints_2d"]
        bad = np.any((uv < margin_px) | (uv > size - margin_px), axis=-1)
        outside += int(bad.sum())
        total += bad.size
    return outside, total


def convert(work: Path, method: str, args: argparse.Namespace) -> dict:
    """Run the pipeline with one placement method; the report's figures and a few more."""
    placement = {"method": method}
    if method == "view":
        placement.update(min_root_depth_m=args.min_depth, max_root_depth_m=args.max_depth)
    path = work / f"{method}.yaml"
    path.write_text(CONFIG.format(method=method, placement=json.dumps(placement)))
    cfg = load_config(path)
    start = time.perf_counter()
    result = run(cfg, workers=1, progress=False)
    seconds = time.perf_counter() - start
    folder = Path(cfg.output)
    problems = validate_corpus(folder)
    stats = corpus_statistics(folder, collect(folder))
    outside, joints = joints_outside(folder, 0.0)
    return {"method": method, "seconds": round(seconds, 1), "clips": stats["clips"],
            "frames": stats["frames"], "skipped_inputs": result.skipped,
            "validate_problems": len(problems), "joints_outside_image": outside,
            "joints": joints, "window_padding": stats["window_padding"],
            "root_depth_vs_rig": stats["root_depth_vs_rig"],
            "root_depth_m": stats["root_depth_m"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=["region", "view"],
                        choices=["region", "view"])
    parser.add_argument("--min-depth", type=float, default=3.0, help="view: metres")
    parser.add_argument("--max-depth", type=float, default=10.0, help="view: metres")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        write_all(work / "models")
        write_long_archive(work / "amass")
        rows = [convert(work, method, args) for method in args.methods]
    for row in rows:
        print(json.dumps(row))
    print("\nmethod   N=351 cut padding  N=351 sequence ends  N=81 cut  joints outside  "
          "clips  seconds")
    for row in rows:
        pad, short = row["window_padding"]["351"], row["window_padding"]["81"]
        print(f"{row['method']:8} {pad['clip_cuts']:17.1%}  {pad['sequence_ends']:19.1%}  "
              f"{short['clip_cuts']:8.1%}  {row['joints_outside_image']:14d}  "
              f"{row['clips']:5d}  {row['seconds']:7.1f}")
    if len(rows) == 2:
        old, new = (r["window_padding"]["351"]["clip_cuts"] for r in rows)
        print(f"N = 351 cut padding, view / region: {new / old:.3f}" if old else "")


if __name__ == "__main__":
    main()
