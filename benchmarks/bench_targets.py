"""How long the Human3.6M conversion takes at the real files' size.

Writes prepared files in VideoPose3D's layout (``data_3d_h36m.npz`` with 32-joint poses of
S1, S5, S6, S7, S8, S9, S11 x 30 actions, ``data_2d_h36m_cpn_ft_h36m_dbb.npz`` with 17-joint
2D for the 4 cameras of each subject), runs ``mocap-pipeline h36m`` on them (corpus,
validate included), and prints the time beside a baseline on the same files in the same
process: reading them with ``np.load(..., allow_pickle=True)``, the least any converter does.

    python benchmarks/bench_targets.py [--frames 3500] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from mocap_pipeline.cameras import load_rig
from mocap_pipeline.cli import main as cli
from mocap_pipeline.sources.h36m import KEPT_JOINTS

SUBJECTS = ("S1", "S5", "S6", "S7", "S8", "S9", "S11")
ACTIONS = 30


def write_prepared(root: Path, frames: int, seed: int = 0) -> int:
    """The two prepared files under `root`; returns the number of 3D poses written."""
    rng = np.random.default_rng(seed)
    rig = load_rig("h36m")
    pos, det, total = {}, {}, 0
    for s in SUBJECTS:
        cams = [c for c in rig.cameras if c.name.startswith(s + "/")]
        pos[s], det[s] = {}, {}
        for a in range(ACTIONS):
            n = int(frames * rng.uniform(0.6, 1.4))
            t = np.arange(n)[:, None, None] / 50.0
            body = rng.normal(0, 0.12, (32, 3)) + [0.0, 0.35, 0.0]
            body[:, 2] = np.linspace(0.1, 1.7, 32)  # feet to head, z up, metres
            walk = 0.4 * np.sin(2 * np.pi * 0.1 * t) * [1.0, 0.5, 0.0]
            p = (body[None] + walk).astype(np.float32)
            name = f"Action{a:02d}"
            pos[s][name] = p
            det[s][name] = [c.project_world(p[:, KEPT_JOINTS].astype(np.float64))
                            .astype(np.float32) for c in cams]
            total += n
    meta = {"layout_name": "h36m", "num_joints": 17,
            "keypoints_symmetry": [[4, 5, 6, 11, 12, 13], [1, 2, 3, 14, 15, 16]]}
    np.savez(root / "data_3d_h36m.npz", positions_3d=np.array(pos, dtype=object))
    np.savez(root / "data_2d_h36m_cpn_ft_h36m_dbb.npz", positions_2d=np.array(det, dtype=object),
             metadata=np.array(meta, dtype=object))
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=3500, help="mean frames per action")
    ap.add_argument("--work", default=None, help="folder for the files (default tmp)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    root = Path(args.work or tempfile.mkdtemp(prefix="bench_targets_"))
    root.mkdir(parents=True, exist_ok=True)
    poses = write_prepared(root, args.frames)
    files = [root / "data_3d_h36m.npz", root / "data_2d_h36m_cpn_ft_h36m_dbb.npz"]
    t0 = time.perf_counter()
    for f in files:  # the baseline: only reading the pickled dicts
        with np.load(f, allow_pickle=True) as z:
            [z[k].item() for k in z.files]
    read_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    code = cli(["h36m", "--data-3d", str(files[0]), "--data-2d", str(files[1]),
                "--output", str(root / "corpus")])
    convert_s = time.perf_counter() - t0
    print(json.dumps({"machine": platform.machine(), "poses_3d": poses,
                      "views_2d": 4 * poses, "exit": code,
                      "h36m_command_s": round(convert_s, 1),
                      "baseline_np_load_s": round(read_s, 1),
                      "ratio_to_baseline": round(convert_s / read_s, 1)}))
    return code


if __name__ == "__main__":
    raise SystemExit(main())
