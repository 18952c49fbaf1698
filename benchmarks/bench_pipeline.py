"""End-to-end throughput: AMASS-format files in, validated Parquet shards out.

Generates a synthetic SMPL+H archive (at least 200,000 source frames by default) and runs
the real pipeline (50 Hz, Human3.6M rig, 4 views per sequence, Parquet) with 1 and 2
joblib workers. The baseline does what common public converters do, on a subset of the
same files in this process: smplx full-mesh forward at the source rate, a dense (J, V)
regressor on the vertices, then rate conversion of the joints, then projection through a
random Human3.6M camera, saved with np.savez. Prints source frames/s of each and ratios.

    python benchmarks/bench_pipeline.py --sequences 170 --seconds 10
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.body import find_model_file, load_body_model
from mocap_pipeline.body.reference import build_smplx_module, pose_kwargs, shape_components
from mocap_pipeline.cameras import load_rig
from mocap_pipeline.config import DATA_DIR, load_config
from mocap_pipeline.regressors import load_regressor
from mocap_pipeline.resample import lerp_frames, sample_positions
from mocap_pipeline.runner import run
from mocap_pipeline.shards import validate_corpus
from mocap_pipeline.sources.amass import list_archive, read_motion
from mocap_pipeline.synthetic import write_all, write_archive


def baseline(root: Path, models: Path, relpaths: list[str], out: Path, threads: int) -> int:
    """The common converter: full mesh at the source rate, dense regressor, then resample
    and project. Returns source frames processed."""
    torch.set_num_threads(threads)
    rig = load_rig("h36m")
    rng = np.random.default_rng(0)
    modules, regs = {}, {}
    frames = 0
    out.mkdir(parents=True, exist_ok=True)
    for rel in relpaths:
        m = read_motion(root / rel, root=root)
        key = (m.model_type, m.gender)
        if key not in modules:
            model = load_body_model(find_model_file(models, *key))
            modules[key] = (model, build_smplx_module(model, torch.float32))
            regs[key] = torch.as_tensor(load_regressor("h36m17", model).vertex_weights,
                                        dtype=torch.float32)
        model, module = modules[key]
        coeffs = shape_components(model, m.betas, None, m.num_frames)
        joints = []
        with torch.no_grad():
            for s in range(0, m.num_frames, 512):
                sl = slice(s, min(m.num_frames, s + 512))
                o = module(betas=torch.as_tensor(coeffs[sl], dtype=torch.float32),
                           transl=torch.as_tensor(m.trans[sl], dtype=torch.float32),
                           return_verts=True,
                           **pose_kwargs(model, torch.as_tensor(m.poses[sl],
                                                                 dtype=torch.float32)))
                joints.append(torch.einsum("jv,tva->tja", regs[key], o.vertices).numpy())
        j = np.concatenate(joints).astype(np.float64)
        j50 = lerp_frames(j, sample_positions(m.num_frames, m.fps, 50.0))
        views = []
        for _ in range(4):
            cam = rig.cameras[rng.integers(len(rig.cameras))]
            cam_pts = cam.world_to_camera(j50)
            views.append(cam.project(cam_pts))
        np.savez(out / f"{rel.replace('/', '__')}", joints=j50, views=np.stack(views))
        frames += m.num_frames
    return frames


def densify_files(models: Path, seed: int = 0) -> int:
    """Rewrite the SMPL-H model files so every pose-blend entry is non-zero and skinning
    uses 4 bones per vertex (the extra ones the main bone's kinematic neighbours, 15 % of
    the weight), as in the real SMPL-H files; the synthetic ones are sparser. Returns the
    number of files rewritten (their SYNTHETIC notice is kept)."""
    rng = np.random.default_rng(seed)
    paths = sorted(models.glob("smplh/*/model.npz"))
    for path in paths:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        parents = arrays["kintree_table"][0].astype(np.int64)
        parents[0] = -1
        children = {k: [c for c in range(len(parents)) if parents[c] == k]
                    for k in range(len(parents))}
        arrays["posedirs"] = arrays["posedirs"] + rng.normal(0, 1e-4, arrays["posedirs"].shape)
        weights = 0.85 * arrays["weights"]
        for v, main_bone in enumerate(np.argmax(arrays["weights"], axis=1)):
            up = parents[main_bone]
            near = [up, parents[up] if up > 0 else -1, *children[main_bone][:1]]
            near = [k for k in near if k >= 0] or [int(main_bone)]
            weights[v, near] += 0.15 / len(near)
        arrays["weights"] = weights / weights.sum(axis=1, keepdims=True)
        np.savez(path, **arrays)
    return len(paths)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=170)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--baseline-sequences", type=int, default=6,
                    help="files of the archive the (slow) baseline converts")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3, help="runs per worker count (median)")
    ap.add_argument("--keep", help="keep the work folder here instead of a temporary one")
    ap.add_argument("--dense", action="store_true",
                    help="real-like SMPL-H density (dense pose blend shapes, 4 skinning "
                    "bones per vertex) for the pipeline and the baseline alike")
    args = ap.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench_pipeline_"))
    root, models = work / "amass", work / "models"
    t0 = time.perf_counter()
    write_all(models)
    if args.dense:
        print(f"dense (real-like) SMPL-H models: {densify_files(models)} files rewritten")
    if not root.exists():
        write_archive(root, args.sequences, args.seconds, seed=0)
    rels = list_archive(root)
    motions = [r for r in rels if r.endswith("_poses.npz")]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__}; archive {len(motions)} sequences written in "
          f"{time.perf_counter() - t0:.1f} s")

    cfg_text = (DATA_DIR / "demo.yaml").read_text().replace("shard_frames: 5000",
                                                            "shard_frames: 50000")
    (work / "bench.yaml").write_text(cfg_text)
    results = {}
    for w in args.workers:
        out = work / f"corpus_w{w}"
        shutil.rmtree(out, ignore_errors=True)
        cfg = load_config(work / "bench.yaml", output=str(out))
        runs, busy = [], []
        for _ in range(args.repeats):
            runs.append(run(cfg, workers=w, force=True, progress=False))
            busy.append(sum(json.loads(p.read_text())["seconds"]
                            for p in out.glob("parts/*.json")))
        # the first run is cold (fresh worker processes import torch); later runs reuse the
        # processes. Every batch of tasks loads its body models once, in both kinds of run.
        cold = runs[0]
        warm = sorted(runs[1:], key=lambda r: r.seconds)[(len(runs) - 1) // 2] if \
            len(runs) > 1 else cold
        src = cold.manifest["totals"]["source_frames"]
        results[w] = (src / cold.seconds, src / warm.seconds)
        print(f"pipeline, {w} worker(s): {src:,} source frames -> "
              f"{cold.manifest['totals']['frames']:,} frames in "
              f"{len(cold.manifest['shards'])} shards; cold run {cold.seconds:.1f} s: "
              f"{results[w][0]:,.0f} source frames/s ({results[w][0] / w:,.0f} per worker); "
              f"warm (median of {max(1, len(runs) - 1)}) {warm.seconds:.1f} s: "
              f"{results[w][1]:,.0f} source frames/s ({results[w][1] / w:,.0f} per worker)")
        print(f"  cold run: time inside tasks summed over workers {busy[0]:.1f} s of "
              f"{w * cold.seconds:.1f} worker-seconds (the rest: start-up, imports, "
              "body-model loading, waiting for the last task)")
        problems = validate_corpus(out)
        print(f"  validate: {'OK' if not problems else problems[:3]}")

    subset = motions[: args.baseline_sequences]
    t0 = time.perf_counter()
    n = baseline(root, models, subset, work / "baseline", threads=1)
    base = n / (time.perf_counter() - t0)
    print(f"baseline (smplx full mesh at source rate, dense regressor, resample, project; "
          f"1 thread, {len(subset)} files, {n:,} source frames): {base:,.0f} source frames/s")
    for w, (cold_fps, warm_fps) in results.items():
        print(f"ratio, {w} worker(s) vs baseline: cold {cold_fps / base:.1f}x, "
              f"warm {warm_fps / base:.1f}x")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
