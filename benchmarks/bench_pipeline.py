"""Conversion throughput: AMASS-format files in, validated Parquet shards out.

Generates a synthetic SMPL+H archive (at least 200,000 source frames by default) and
measures it with the shipped real-data config ``pipelines/amass_h36m.yaml`` (50 Hz,
Human3.6M rig, 4 views per sequence, Parquet; its placement rule is ``view``):

1. Stages, per core (one process, torch and BLAS on one thread, as every pipeline worker
   runs them), file by file: the I/O floor (the file's sha256, reading it, and the
   Parquet write of its clips: nothing converted), the conversion with the ``region``
   rule and with the shipped ``view`` rule (hash, read, resample, joints, placement,
   projection, Parquet write), and each conversion's ratio to the floor. Each file goes
   through the three stages in turn, ``--repeats`` times, and counts with its best time
   per stage, so the ratios hold on a busy machine. The floor writes the clips that the
   ``view`` rule makes of the file; every stage writes one shard per file.
2. End to end: the real pipeline (``run``: plan, shards, manifest, validation) with 1
   and 2 joblib workers and the shipped config (``--rule`` picks the placement rule).
3. The baseline does what common public converters do, on a subset of the same files in
   this process: smplx full-mesh forward at the source rate, a dense (J, V) regressor on
   the vertices, then rate conversion of the joints, then projection through a random
   Human3.6M camera, saved with np.savez.

Prints source frames/s of each and the ratios; ``--json FILE`` writes them too.

    python benchmarks/bench_pipeline.py --dense --sequences 170 --seconds 10
    python benchmarks/bench_pipeline.py --dense --stages-only   # part 1 alone
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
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
from mocap_pipeline.config import PipelineConfig, load_config
from mocap_pipeline.convert import converter_for
from mocap_pipeline.corpus_folder import write_shard_file
from mocap_pipeline.files import sha256_file
from mocap_pipeline.kinds import ArchiveConverter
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


#: the shipped real-data config whose settings every part of the benchmark runs
SHIPPED_CONFIG = Path(__file__).resolve().parent.parent / "pipelines" / "amass_h36m.yaml"
RULES = ("region", "view")
STAGES = ("floor", *RULES)


def shipped_config(root: Path, models: Path, output: Path, rule: str,
                   shard_frames: int | None = None) -> PipelineConfig:
    """``pipelines/amass_h36m.yaml`` on the synthetic archive and models (the shipped
    approximate ``h36m17`` regressor: the synthetic models have no fitted one), with the
    placement rule `rule`."""
    cfg = load_config(SHIPPED_CONFIG, input=str(root), body_models=str(models),
                      output=str(output), regressor="h36m17", shard_frames=shard_frames)
    cfg.placement = dataclasses.replace(cfg.placement, method=rule)
    return cfg


class one_thread:
    """torch and BLAS on one thread for the block, as the runner runs every task."""

    def __enter__(self) -> None:
        from threadpoolctl import threadpool_limits

        self.torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        self.blas = threadpool_limits(1)

    def __exit__(self, *exc) -> None:
        self.blas.unregister()
        torch.set_num_threads(self.torch_threads)


def floor_seconds(converter: ArchiveConverter, root: Path, rel: str, clips: list,
                  shard: Path) -> float:
    """The I/O floor of one file: its sha256, reading it (``converter.read``: the npz
    decoded and checked) and writing `clips` as a Parquet shard."""
    t0 = time.perf_counter()
    sha256_file(root / rel)
    converter.read(root, rel)
    write_shard_file(shard, clips, "parquet", converter.joint_set, {"task": rel})
    return time.perf_counter() - t0


def conversion_seconds(converter: ArchiveConverter, root: Path, rel: str,
                       shard: Path) -> float:
    """One file converted as a task converts it (hash, read, resample, joints, placement,
    projection) and its clips written as a Parquet shard."""
    t0 = time.perf_counter()
    clips, _ = converter.convert(root, rel)
    if clips:
        write_shard_file(shard, clips, "parquet", converter.joint_set, {"task": rel})
    return time.perf_counter() - t0


def stage_rates(root: Path, models: Path, rels: list[str], scratch: Path,
                repeats: int) -> dict:
    """Source frames/s per core of the floor and of the conversion with each rule, from
    each file's best of `repeats` times per stage; the body models are loaded (and every
    cache a process keeps filled) by an untimed first pass."""
    scratch.mkdir(parents=True, exist_ok=True)
    converters = {rule: converter_for(shipped_config(root, models, scratch, rule))
                  for rule in RULES}
    best_s = {stage: [math.inf] * len(rels) for stage in STAGES}
    with one_thread():
        view_clips, source_frames, out_frames = {}, 0, dict.fromkeys(RULES, 0)
        for rel in rels:  # the untimed pass
            for rule, converter in converters.items():
                clips, record = converter.convert(root, rel)
                out_frames[rule] += record.frames
                if rule == "view":
                    view_clips[rel] = clips
            source_frames += record.source_frames
        for _ in range(repeats):
            for k, rel in enumerate(rels):
                timed = {"floor": floor_seconds(converters["view"], root, rel,
                                                view_clips[rel], scratch / "floor.parquet")}
                for rule, converter in converters.items():
                    timed[rule] = conversion_seconds(converter, root, rel,
                                                     scratch / f"{rule}.parquet")
                for stage, seconds in timed.items():
                    best_s[stage][k] = min(best_s[stage][k], seconds)
    rates = {stage: source_frames / sum(times) for stage, times in best_s.items()}
    return {"files": len(rels), "source_frames": source_frames, "output_frames": out_frames,
            "source_frames_per_s": rates,
            "ratio_to_floor": {rule: rates[rule] / rates["floor"] for rule in RULES}}


def print_stages(stages: dict, repeats: int) -> None:
    rates, ratio = stages["source_frames_per_s"], stages["ratio_to_floor"]
    print(f"stages, per core (1 process, 1 thread; {stages['files']} files, "
          f"{stages['source_frames']:,} source frames, best of {repeats} per file):")
    print(f"  I/O floor (sha256 + read + Parquet write): {rates['floor']:,.0f} source "
          "frames/s")
    for rule in RULES:
        shipped = " (shipped)" if rule == "view" else ""
        print(f"  conversion, {rule}{shipped}: {rates[rule]:,.0f} source frames/s, "
              f"{ratio[rule]:.2f} of the floor; {stages['output_frames'][rule]:,} frames "
              "out")


def end_to_end(work: Path, root: Path, models: Path, workers: list[int], repeats: int,
               rule: str) -> dict:
    """The whole pipeline with each worker count: (cold, warm) source frames/s."""
    results = {}
    for w in workers:
        out = work / f"corpus_w{w}"
        shutil.rmtree(out, ignore_errors=True)
        cfg = shipped_config(root, models, out, rule, shard_frames=50_000)
        runs, busy = [], []
        for _ in range(repeats):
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
        print(f"pipeline ({rule} rule), {w} worker(s): {src:,} source frames -> "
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
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=170)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--baseline-sequences", type=int, default=6,
                    help="files of the archive the (slow) baseline converts")
    ap.add_argument("--stage-sequences", type=int, default=0,
                    help="files of the archive the stage timing uses (0: all)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs per worker count (median), passes per file in the stages "
                    "(best)")
    ap.add_argument("--rule", choices=RULES, default="view",
                    help="placement rule of the end-to-end runs (the shipped: view)")
    ap.add_argument("--stages-only", action="store_true",
                    help="time the stages only (no end-to-end runs, no baseline)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--keep", help="keep the work folder here instead of a temporary one")
    ap.add_argument("--dense", action="store_true",
                    help="real-like SMPL-H density (dense pose blend shapes, 4 skinning "
                    "bones per vertex) for the pipeline and the baseline alike")
    args = ap.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench_pipeline_"))
    # dense models in a folder of their own, made dense once (a kept folder is reused)
    root, models = work / "amass", work / ("models_dense" if args.dense else "models")
    t0 = time.perf_counter()
    write_all(models)
    done = models / "DENSIFIED"
    if args.dense and not done.exists():
        print(f"dense (real-like) SMPL-H models: {densify_files(models)} files rewritten")
        done.write_text("densify_files ran on these models\n")
    if not root.exists():
        write_archive(root, args.sequences, args.seconds, seed=0)
    rels = list_archive(root)
    motions = [r for r in rels if r.endswith("_poses.npz")]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__}; archive {len(motions)} sequences written in "
          f"{time.perf_counter() - t0:.1f} s; config {SHIPPED_CONFIG.name}")

    figures = {"cores": os.cpu_count(), "torch": torch.__version__, "dense": args.dense}
    staged = motions[: args.stage_sequences or None]
    figures["stages"] = stage_rates(root, models, staged, work / "stages", args.repeats)
    print_stages(figures["stages"], args.repeats)
    if not args.stages_only:
        figures["end_to_end"] = end_to_end(work, root, models, args.workers, args.repeats,
                                           args.rule)
        subset = motions[: args.baseline_sequences]
        t0 = time.perf_counter()
        n = baseline(root, models, subset, work / "baseline", threads=1)
        base = figures["baseline"] = n / (time.perf_counter() - t0)
        print(f"baseline (smplx full mesh at source rate, dense regressor, resample, "
              f"project; 1 thread, {len(subset)} files, {n:,} source frames): "
              f"{base:,.0f} source frames/s")
        for w, (cold_fps, warm_fps) in figures["end_to_end"].items():
            print(f"ratio, {w} worker(s) vs baseline: cold {cold_fps / base:.1f}x, "
                  f"warm {warm_fps / base:.1f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
