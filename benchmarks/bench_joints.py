"""Fast exact joints vs smplx's full forward pass on the same SMPL-H sequence.

Both paths run in this process with the same torch thread count and dtype on the same
frames: the baseline builds the full mesh with smplx (module built once, not timed) and
applies the regressor to the vertices; the fast path is JointRegressor. Prints frames/s
of each, the ratio, and the largest difference between their joints.

    python benchmarks/bench_joints.py --frames 4096 --threads 1
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time

import numpy as np
import torch

from mocap_pipeline.body import load_body_model
from mocap_pipeline.body.joints import JointRegressor
from mocap_pipeline.body.reference import build_smplx_module, pose_kwargs, shape_components
from mocap_pipeline.regressors import load_regressor
from mocap_pipeline.synthetic import make_motion, write_body_model, write_dmpl


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def densify(model):
    """The model with every pose-blend entry non-zero and 4 skinning bones per vertex, the
    extra ones kinematic neighbours of the vertex's main bone (parent, grandparent, a
    child), keeping 85 % of the weight on the original bones: like real SMPL-H."""
    import dataclasses

    rng = np.random.default_rng(0)
    parents = model.parents
    children = {k: [c for c in range(len(parents)) if parents[c] == k] for k in
                range(len(parents))}
    posedirs = model.posedirs + rng.normal(0, 1e-4, model.posedirs.shape)
    weights = 0.85 * model.weights
    for v, main in enumerate(np.argmax(model.weights, axis=1)):
        near = [parents[main], parents[parents[main]] if parents[main] > 0 else -1,
                *children[main][:1]]
        near = [k for k in near if k >= 0] or [int(main)]
        weights[v, near] += 0.15 / len(near)
    weights /= weights.sum(axis=1, keepdims=True)
    return dataclasses.replace(model, posedirs=posedirs, weights=weights)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4096)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--regressor", default="h36m17")
    ap.add_argument("--dmpls", action="store_true", help="attach DMPLs and use them")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dense", action="store_true",
                    help="make pose blend shapes dense and skinning use 4 bones per vertex, "
                         "as in the real SMPL-H files (the synthetic model is sparser)")
    ap.add_argument("--baseline-frames", type=int, default=0,
                    help="frames for the (slow) baseline; 0 = all")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)

    with tempfile.TemporaryDirectory() as tmp:
        path = write_body_model(tmp, "smplh", "male")
        dmpl = write_dmpl(tmp, "male") if args.dmpls else None
        model = load_body_model(path, dmpl_path=dmpl)
    if args.dense:
        model = densify(model)
    reg = load_regressor(args.regressor, model)
    vw = reg.vertex_weights
    fps = 50.0
    mo = make_motion("walk", fps=fps, seconds=(args.frames - 1) / fps, seed=1, model_type="smplh")
    poses, trans = mo["poses"][: args.frames], mo["trans"][: args.frames]
    betas = np.random.default_rng(0).normal(0, 1, 16)
    dmpls = np.random.default_rng(1).normal(0, 0.5, (len(poses), 8)) if args.dmpls else None
    n = len(poses)
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"threads {torch.get_num_threads()}, dtype {args.dtype}, device {args.device}")
    print(f"sequence: {n} frames SMPL-H (synthetic model), regressor {reg.name}: "
          f"{vw.shape[0]} joints, {int((vw != 0).sum())} non-zero vertex weights "
          f"({(vw != 0).sum() / vw.shape[0]:.1f} per joint), "
          f"DMPLs {'on' if dmpls is not None else 'off'}, "
          f"{'dense (real-like)' if args.dense else 'synthetic'} blend shapes and skinning")

    fast = JointRegressor(model, reg, dtype=dtype, device=args.device)
    print(f"fast plan: {len(fast.plan.pair_joint)} (joint, bone) pairs, "
          f"{len(fast.plan.bones)} bones, {len(fast.plan.feat_cols)} pose features")
    fast.evaluate(poses[:64], betas, trans[:64], None if dmpls is None else dmpls[:64])
    out_fast = None

    def run_fast():
        nonlocal out_fast
        out_fast = fast.evaluate(poses, betas, trans, dmpls)
        if args.device != "cpu":
            torch.cuda.synchronize()

    t_fast = best_time(run_fast, max(10, args.repeats))  # fast: cheap to repeat, less noise

    nb = args.baseline_frames or n
    module = build_smplx_module(model, dtype).to(args.device)
    coeffs = shape_components(model, betas, dmpls[:nb] if dmpls is not None else None, nb)
    reg_t = torch.as_tensor(vw, dtype=dtype, device=args.device)
    out_base = []

    def run_baseline(batch: int = 512):
        out_base.clear()
        with torch.no_grad():
            for s in range(0, nb, batch):
                sl = slice(s, min(nb, s + batch))
                pose = torch.as_tensor(poses[sl], dtype=dtype, device=args.device)
                o = module(betas=torch.as_tensor(coeffs[sl], dtype=dtype, device=args.device),
                           transl=torch.as_tensor(trans[sl], dtype=dtype, device=args.device),
                           return_verts=True, **pose_kwargs(model, pose))
                out_base.append(torch.einsum("jv,tva->tja", reg_t, o.vertices).cpu().numpy())
        if args.device != "cpu":
            torch.cuda.synchronize()

    t_base = best_time(run_baseline, max(1, args.repeats - 1))
    base = np.concatenate(out_base)
    diff = np.abs(base - out_fast[:nb]).max()
    fps_fast, fps_base = n / t_fast, nb / t_base
    print(f"smplx full forward + regressor: {fps_base:12,.0f} frames/s ({nb} frames, "
          f"{t_base:.3f} s)")
    print(f"fast exact joints:              {fps_fast:12,.0f} frames/s ({n} frames, "
          f"{t_fast:.3f} s)")
    print(f"ratio: {fps_fast / fps_base:.1f}x   max |difference| {diff:.2e} m")


if __name__ == "__main__":
    main()
