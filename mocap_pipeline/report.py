"""Statistics and plots of a corpus: where subjects stand in the views, how the cameras
and splits are used, how much of each image the 2D poses cover.

``corpus_statistics`` needs only this package; ``plot_report`` needs matplotlib (the
``viz`` extra).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from .shards import read_shard_data

_PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def _collect(folder: Path) -> dict[str, list]:
    manifest = json.loads((folder / "manifest.json").read_text())
    root = manifest["joint_set"]["root"]
    out: dict[str, list] = {"depth_m": [], "uv_norm": [], "bbox_area": [], "yaw_rad": [],
                            "camera": [], "split": [], "frames": []}
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"])
        c, off = data.columns, data.offsets["joints_3d_camera"]
        j3d, j2d = data.frames["joints_3d_camera"], data.frames["joints_2d"]
        for i in range(data.num_clips):
            lo, hi = int(off[i]), int(off[i + 1])
            w, h = float(c["camera_width"][i]), float(c["camera_height"][i])
            uv = j2d[lo:hi]
            out["depth_m"].append(j3d[lo:hi, root, 2])
            out["uv_norm"].append(uv[:, root] / [w, h])
            size = (uv.max(1) - uv.min(1)) / [w, h]          # (T, 2) box size / image size
            out["bbox_area"].append(size[:, 0] * size[:, 1])
            out["yaw_rad"].append(float(c["placement_yaw_rad"][i]))
            out["camera"].append(str(c["camera_name"][i]))
            out["split"].append(str(c["split"][i]))
            out["frames"].append(hi - lo)
    return out


def corpus_statistics(folder: str | Path) -> dict:
    """Summary numbers of a corpus folder (JSON-friendly).

    root_depth_m: percentiles of the root joint's camera depth; root_uv: percentiles of its
    image position as a fraction of width and height; bbox_area: percentiles of the 2D
    pose box area as a fraction of the image; frames_per_camera, frames_per_split; yaw
    histogram (12 bins over [-pi, pi))."""
    d = _collect(Path(folder))
    if not d["frames"]:
        return {"clips": 0}
    depth = np.concatenate(d["depth_m"])
    uv = np.concatenate(d["uv_norm"])
    area = np.concatenate(d["bbox_area"])
    per_camera, per_split = Counter(), Counter()
    for cam, split, n in zip(d["camera"], d["split"], d["frames"], strict=True):
        per_camera[cam] += n
        per_split[split] += n
    hist, _ = np.histogram(d["yaw_rad"], bins=12, range=(-np.pi, np.pi))

    def pct(x: np.ndarray) -> dict[str, float]:
        return {f"p{p}": round(float(np.percentile(x, p)), 4) for p in _PERCENTILES}

    return {
        "clips": len(d["frames"]), "frames": int(sum(d["frames"])),
        "root_depth_m": pct(depth),
        "root_u": pct(uv[:, 0]), "root_v": pct(uv[:, 1]),
        "bbox_area": pct(area),
        "frames_per_camera": dict(sorted(per_camera.items())),
        "frames_per_split": dict(sorted(per_split.items())),
        "yaw_histogram": hist.tolist(),
    }


def plot_report(folder: str | Path, out_png: str | Path) -> Path:
    """A 2 x 2 figure: root image positions, root depths, pose box areas, camera usage."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("plots need matplotlib: pip install 'mocap-pipeline[viz]'") from None
    d = _collect(Path(folder))
    uv = np.concatenate(d["uv_norm"])
    fig, ax = plt.subplots(2, 2, figsize=(10, 8))
    ax[0, 0].hist2d(uv[:, 0], uv[:, 1], bins=40, range=[[0, 1], [0, 1]])
    ax[0, 0].invert_yaxis()
    ax[0, 0].set(title="root joint in the image", xlabel="u / width", ylabel="v / height")
    ax[0, 1].hist(np.concatenate(d["depth_m"]), bins=40)
    ax[0, 1].set(title="root depth", xlabel="metres")
    ax[1, 0].hist(np.concatenate(d["bbox_area"]), bins=40)
    ax[1, 0].set(title="2D pose box", xlabel="fraction of the image area")
    cams = Counter()
    for cam, n in zip(d["camera"], d["frames"], strict=True):
        cams[cam] += n
    names = sorted(cams)
    ax[1, 1].barh(range(len(names)), [cams[n] for n in names])
    ax[1, 1].set_yticks(range(len(names)), names, fontsize=6)
    ax[1, 1].set(title="frames per camera")
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png
