"""Numbers of a corpus read from its shards: where subjects stand in the views, how far
from the cameras, how large the 2D poses are, how cameras, splits and yaws are used.

``collect`` reads the shards once (only the columns it needs) into a ``CorpusSample``;
``corpus_statistics`` turns it into the JSON summary ``mocap-pipeline report`` prints. A
world corpus (no views) gets its own sample and summary (``world``): both functions
hand it over.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..convert import load_pipeline_rig
from ..errors import PipelineError
from ..kinds import WORLD, manifest_kind
from ..shards import read_shard_data
from .padding import REPORT_WINDOWS, depth_against, rig_depth_range, window_padding
from .summaries import frames_by, percentiles, sequence_frames
from .tables import read_manifest

if TYPE_CHECKING:
    from .world import WorldSample

#: clip columns and frame arrays ``collect`` reads
_COLUMNS = ("clip_id", "camera_name", "camera_width", "camera_height", "split",
            "placement_yaw_rad", "relpath", "placement_frame_start", "placement_frame_stop",
            "joints_3d_camera", "joints_2d")
#: the all-joints image histogram: bins per axis over [-0.05, 1.05] of width / height
JOINT_BINS = 55
JOINT_RANGE = (-0.05, 1.05)
#: the yaw histogram: bins over [-pi, pi)
YAW_BINS = 12


@dataclass
class CorpusSample:
    """What the report shows, per frame (N frames in all) and per clip (n clips).

    depth_m: (N,) float64 root joint depth (camera z), metres.
    root_uv: (N, 2) float64 root joint image position / (width, height), so 0..1 is in view.
    box_wh: (N, 2) float64 2D pose box (max - min over joints) / (width, height).
    joints_hist: (JOINT_BINS, JOINT_BINS) int64 count of all joints of all frames by
        image position (axis 0: u / width, axis 1: v / height, over ``JOINT_RANGE``).
    clip_id, camera, split: (n,) str; yaw_rad: (n,) placement yaw, radians in [-pi, pi);
    frames: (n,) frames per clip; shard: (n,) manifest shard path of each clip.
    relpath: (n,) input of each clip; frame_start, frame_stop: (n,) int64 its frame range
    in the resampled sequence; sequence_frames: (n,) int64 that sequence's length.
    """

    depth_m: np.ndarray
    root_uv: np.ndarray
    box_wh: np.ndarray
    joints_hist: np.ndarray
    clip_id: list[str] = field(default_factory=list)
    camera: list[str] = field(default_factory=list)
    split: list[str] = field(default_factory=list)
    yaw_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    shard: list[str] = field(default_factory=list)
    relpath: list[str] = field(default_factory=list)
    frame_start: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frame_stop: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sequence_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def num_clips(self) -> int:
        return len(self.clip_id)

    @property
    def num_frames(self) -> int:
        return int(self.frames.sum())

    @property
    def bbox_area(self) -> np.ndarray:
        """(N,) 2D pose box area / image area."""
        return self.box_wh[:, 0] * self.box_wh[:, 1]


def collect(folder: str | Path) -> CorpusSample | WorldSample:
    """Read every shard of a corpus folder (only the needed columns) into a CorpusSample
    (a world corpus: a ``world.WorldSample``)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest_kind(manifest) == WORLD:
        from .world import collect_world  # world builds on this module's helpers

        return collect_world(folder, manifest)
    root = manifest["joint_set"]["root"]
    depth, root_uv, box = [], [], []
    hist = np.zeros((JOINT_BINS, JOINT_BINS), dtype=np.int64)
    clip_id, camera, split, yaw, frames, shard_of = [], [], [], [], [], []
    relpath, span = [], []
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"], only=_COLUMNS)
        c, off = data.columns, data.offsets["joints_2d"]
        j3d, j2d = data.frames["joints_3d_camera"], data.frames["joints_2d"]
        size = np.repeat(np.stack([c["camera_width"], c["camera_height"]], 1).astype(
            np.float64), np.diff(off), axis=0)[:, None, :]          # (N_shard, 1, 2) px
        uv = j2d / size                                              # (N_shard, J, 2)
        depth.append(j3d[:, root, 2])
        root_uv.append(uv[:, root])
        box.append(uv.max(1) - uv.min(1))
        hist += np.histogram2d(uv[..., 0].ravel(), uv[..., 1].ravel(), bins=JOINT_BINS,
                               range=[JOINT_RANGE, JOINT_RANGE])[0].astype(np.int64)
        clip_id += [str(x) for x in c["clip_id"]]
        camera += [str(x) for x in c["camera_name"]]
        split += [str(x) for x in c["split"]]
        yaw += [float(x) for x in c["placement_yaw_rad"]]
        frames += np.diff(off).tolist()
        shard_of += [shard["path"]] * data.num_clips
        relpath += [str(x) for x in c["relpath"]]
        span += list(zip(c["placement_frame_start"].tolist(),
                         c["placement_frame_stop"].tolist(), strict=True))

    def cat(parts: list[np.ndarray], width: int) -> np.ndarray:
        if not parts:
            return np.zeros((0, width) if width else 0)
        return np.concatenate(parts).astype(np.float64, copy=False)

    spans = np.asarray(span, dtype=np.int64).reshape(-1, 2)
    return CorpusSample(cat(depth, 0), cat(root_uv, 2), cat(box, 2), hist, clip_id, camera,
                        split, np.asarray(yaw, dtype=np.float64),
                        np.asarray(frames, dtype=np.int64), shard_of, relpath, spans[:, 0],
                        spans[:, 1], sequence_frames(manifest, relpath))


def yaw_histogram(yaw_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(YAW_BINS,) clip counts and (YAW_BINS + 1,) bin edges (radians) over [-pi, pi)."""
    return np.histogram(yaw_rad, bins=YAW_BINS, range=(-np.pi, np.pi))


def corpus_statistics(folder: str | Path, sample: CorpusSample | WorldSample | None = None,
                      *, fresh_windows: int = 2000) -> dict:
    """Summary numbers of a corpus folder (JSON-friendly).

    root_depth_m: percentiles of the root joint's camera depth; root_u / root_v: percentiles
    of its image position as a fraction of width and height; bbox_area: percentiles of the
    2D pose box area as a fraction of the image; frames_per_camera, frames_per_split; yaw
    histogram (12 bins over [-pi, pi)); window_padding: per window length N (81, 351)
    the shares of window frames padded beyond the sequences' ends and beyond clip cuts;
    root_depth_vs_rig: shares of root depths below, inside and above the rig's own range
    (and the configured range of ``placement.method: view``). An empty corpus gives
    ``{"clips": 0}``; a world corpus ``world.world_statistics``.
    sample: an already collected CorpusSample (WorldSample) of the folder.
    fresh_windows: windows a world corpus's ``fresh_views`` are drawn for (0: none).
    """
    d = collect(folder) if sample is None else sample
    if not isinstance(d, CorpusSample):
        from .world import world_statistics

        return world_statistics(folder, d, fresh_windows=fresh_windows)
    if not d.num_clips:
        return {"clips": 0}
    pct = percentiles
    return {
        "clips": d.num_clips, "frames": d.num_frames,
        "root_depth_m": pct(d.depth_m),
        "root_u": pct(d.root_uv[:, 0]), "root_v": pct(d.root_uv[:, 1]),
        "bbox_area": pct(d.bbox_area),
        "frames_per_camera": frames_by(d.camera, d.frames),
        "frames_per_split": frames_by(d.split, d.frames),
        "yaw_histogram": yaw_histogram(d.yaw_rad)[0].tolist(),
        "window_padding": {str(n): window_padding(d.frame_start, d.frame_stop,
                                                  d.sequence_frames, n)
                           for n in REPORT_WINDOWS},
        "root_depth_vs_rig": depth_ranges(read_manifest(folder)["config"], d.depth_m),
    }


def depth_ranges(config: dict, depth_m: np.ndarray) -> dict:
    """Root depths (N,) m against the rig's own range (``rig``) and, for view placement,
    the configured one (``configured``); the rig's entry says why when it cannot load."""
    out: dict = {}
    try:
        out["rig"] = depth_against(depth_m, rig_depth_range(load_pipeline_rig(config["rig"])))
    except (PipelineError, OSError, KeyError, ValueError) as exc:
        out["rig"] = {"unavailable": f"rig {config.get('rig')!r} did not load: {exc}"}
    placement = config.get("placement", {})
    if placement.get("method") == "view":
        out["configured"] = depth_against(depth_m, (placement["min_root_depth_m"],
                                                    placement["max_root_depth_m"]))
    return out
