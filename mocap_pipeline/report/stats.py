"""Numbers of a corpus read from its shards: where subjects stand in the views, how far
from the cameras, how large the 2D poses are, how cameras, splits and yaws are used.

``collect`` streams the shards once (only the columns it needs, one shard at a time) into
a ``CorpusSample`` of fixed-size summaries: exact counts, extremes and histograms with
fixed bins, and a uniform sample of at most ``sample_frames`` frames' values for the
percentiles and the free-binned histograms (a corpus of no more frames is kept whole:
every number exact). Memory: the sample, the bins, one shard at a time and a few hundred
bytes per clip (ids, cameras, frame ranges), never per frame. ``corpus_statistics`` turns
it into the JSON summary ``mocap-pipeline report`` prints. A world corpus (no views) gets
its own sample and summary (``world``): both functions hand it over.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..cameras.depth import DepthCounts
from ..convert import load_pipeline_rig
from ..errors import PipelineError
from ..kinds import WORLD, manifest_kind
from ..shards import read_shard_data
from .padding import REPORT_WINDOWS, rig_depth_range, window_padding
from .sampling import SAMPLE_FRAMES, FrameSample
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
#: the root joint's image histogram: bins per axis over JOINT_RANGE
ROOT_BINS = 44
#: the yaw histogram: bins over [-pi, pi)
YAW_BINS = 12
#: the per-frame values sampled, in the columns of ``CorpusSample.frame_values``
FRAME_VALUES = ("depth_m", "root_u", "root_v", "box_w", "box_h", "bbox_area")


@dataclass
class CorpusSample:
    """What the report shows: per frame (N frames in all) and per clip (n clips).

    frame_values: (S, 6) float64 per-frame values (``FRAME_VALUES``) of a uniform sample
        of S <= sample_frames frames (every frame when N <= sample_frames, in corpus
        order): root joint depth (camera z, metres), root image position / (width,
        height) (0..1 is in view), 2D pose box (max - min over joints) / (width, height)
        and its area / image area.
    frame_lo, frame_hi: (6,) exact minimum and maximum of each over all N frames.
    root_hist: (ROOT_BINS, ROOT_BINS) int64 count of all frames by root image position
        (axis 0: u / width, axis 1: v / height, over ``JOINT_RANGE``).
    joints_hist: (JOINT_BINS, JOINT_BINS) int64 count of all joints of all frames by
        image position (the same axes).
    depth_vs_rig: root depths of all frames against the rig's own range (``rig``) and
        the configured one (``configured``): ``depth_counters``' shares.
    clip_id, camera, split: (n,) str; yaw_rad: (n,) placement yaw, radians in [-pi, pi);
    frames: (n,) frames per clip; shard: (n,) manifest shard path of each clip.
    relpath: (n,) input of each clip; frame_start, frame_stop: (n,) int64 its frame range
    in the resampled sequence; sequence_frames: (n,) int64 that sequence's length.
    """

    frame_values: np.ndarray
    frame_lo: np.ndarray
    frame_hi: np.ndarray
    root_hist: np.ndarray
    joints_hist: np.ndarray
    depth_vs_rig: dict = field(default_factory=dict)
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
    def frame_weight(self) -> float:
        """Frames each sampled frame stands for (N / S; 1 when every frame is kept)."""
        return self.num_frames / max(len(self.frame_values), 1)

    def value(self, name: str) -> np.ndarray:
        """(S,) the sampled frames' value `name` (one of ``FRAME_VALUES``)."""
        return self.frame_values[:, FRAME_VALUES.index(name)]

    def extremes(self, name: str) -> tuple[float, float]:
        """(min, max) of value `name` over all frames."""
        k = FRAME_VALUES.index(name)
        return float(self.frame_lo[k]), float(self.frame_hi[k])

    @property
    def depth_m(self) -> np.ndarray:
        """(S,) sampled root depths, metres."""
        return self.value("depth_m")

    @property
    def root_uv(self) -> np.ndarray:
        """(S, 2) sampled root image positions / (width, height)."""
        return self.frame_values[:, 1:3]

    @property
    def box_wh(self) -> np.ndarray:
        """(S, 2) sampled 2D pose boxes / (width, height)."""
        return self.frame_values[:, 3:5]

    @property
    def bbox_area(self) -> np.ndarray:
        """(S,) sampled 2D pose box areas / image area."""
        return self.value("bbox_area")


def _frame_rows(j3d: np.ndarray, j2d: np.ndarray, size_px: np.ndarray,
                root: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame values (F, 6) (``FRAME_VALUES``) of one shard's frames, and its image
    positions (F, J, 2) / (width, height).

    Parameters
    ----------
    j3d : (F, J, 3) float, m, camera-frame joints
    j2d : (F, J, 2) float, px, image joints
    size_px : (F, 1, 2) float, px, each frame's image width and height
    root : int, the root joint
    """
    uv = j2d / size_px                                              # (F, J, 2)
    box = uv.max(1) - uv.min(1)                                     # (F, 2)
    rows = np.column_stack([j3d[:, root, 2], uv[:, root], box, box[:, 0] * box[:, 1]])
    return rows, uv


def collect(folder: str | Path, *, sample_frames: int = SAMPLE_FRAMES,
            seed: int = 0) -> CorpusSample | WorldSample:
    """Stream every shard of a corpus folder (only the needed columns, one at a time) into
    a CorpusSample (a world corpus: a ``world.WorldSample``).

    Parameters
    ----------
    folder : str or Path, the corpus folder
    sample_frames : int, frames whose values are kept at most (see ``CorpusSample``)
    seed : int, the sample's seed (the same corpus and seed: the same sample)
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest_kind(manifest) == WORLD:
        from .world import collect_world  # world builds on this module's helpers

        return collect_world(folder, manifest, sample_frames=sample_frames, seed=seed)
    root = manifest["joint_set"]["root"]
    sample = FrameSample(len(FRAME_VALUES), sample_frames, seed)
    hist = np.zeros((JOINT_BINS, JOINT_BINS), dtype=np.int64)
    root_hist = np.zeros((ROOT_BINS, ROOT_BINS), dtype=np.int64)
    counts, unavailable = depth_counters(manifest["config"])
    clip_id, camera, split, yaw, frames, shard_of = [], [], [], [], [], []
    relpath, span = [], []
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"], only=_COLUMNS)
        c, off = data.columns, data.offsets["joints_2d"]
        size = np.repeat(np.stack([c["camera_width"], c["camera_height"]], 1).astype(
            np.float64), np.diff(off), axis=0)[:, None, :]          # (N_shard, 1, 2) px
        rows, uv = _frame_rows(data.frames["joints_3d_camera"], data.frames["joints_2d"],
                               size, root)
        sample.add(rows)
        for counter in counts.values():
            counter.add(rows[:, 0])
        hist += np.histogram2d(uv[..., 0].ravel(), uv[..., 1].ravel(), bins=JOINT_BINS,
                               range=[JOINT_RANGE, JOINT_RANGE])[0].astype(np.int64)
        root_hist += np.histogram2d(rows[:, 1], rows[:, 2], bins=ROOT_BINS,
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
    spans = np.asarray(span, dtype=np.int64).reshape(-1, 2)
    depth_vs = {name: counter.shares() for name, counter in counts.items()}
    return CorpusSample(sample.values, sample.lo, sample.hi, root_hist, hist,
                        {**unavailable, **depth_vs}, clip_id, camera, split,
                        np.asarray(yaw, dtype=np.float64), np.asarray(frames, dtype=np.int64),
                        shard_of, relpath, spans[:, 0], spans[:, 1],
                        sequence_frames(manifest, relpath))


def yaw_histogram(yaw_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(YAW_BINS,) clip counts and (YAW_BINS + 1,) bin edges (radians) over [-pi, pi)."""
    return np.histogram(yaw_rad, bins=YAW_BINS, range=(-np.pi, np.pi))


def corpus_statistics(folder: str | Path, sample: CorpusSample | WorldSample | None = None,
                      *, fresh_windows: int = 2000) -> dict:
    """Summary numbers of a corpus folder (JSON-friendly).

    root_depth_m: percentiles of the root joint's camera depth; root_u / root_v: percentiles
    of its image position as a fraction of width and height; bbox_area: percentiles of the
    2D pose box area as a fraction of the image (p0 and p100 exact, the others of the
    frames ``collect`` sampled: exact for a corpus of at most its ``sample_frames``);
    frames_per_camera, frames_per_split; yaw histogram (12 bins over [-pi, pi));
    window_padding: per window length N (81, 351) the shares of window frames padded
    beyond the sequences' ends and beyond clip cuts; root_depth_vs_rig: shares of root
    depths below, inside and above the rig's own range (and the configured range of
    ``placement.method: view``); warnings: statistics no real capture gives (``warnings``).
    An empty corpus gives ``{"clips": 0}``; a world corpus ``world.world_statistics``.
    sample: an already collected CorpusSample (WorldSample) of the folder.
    fresh_windows: windows a world corpus's ``fresh_views`` are drawn for (0: none).
    """
    d = collect(folder) if sample is None else sample
    if not isinstance(d, CorpusSample):
        from .world import world_statistics

        return world_statistics(folder, d, fresh_windows=fresh_windows)
    if not d.num_clips:
        return {"clips": 0}
    depth = percentiles(d.depth_m, d.extremes("depth_m"))
    return {
        "clips": d.num_clips, "frames": d.num_frames,
        "root_depth_m": depth,
        "root_u": percentiles(d.root_uv[:, 0], d.extremes("root_u")),
        "root_v": percentiles(d.root_uv[:, 1], d.extremes("root_v")),
        "bbox_area": percentiles(d.bbox_area, d.extremes("bbox_area")),
        "frames_per_camera": frames_by(d.camera, d.frames),
        "frames_per_split": frames_by(d.split, d.frames),
        "yaw_histogram": yaw_histogram(d.yaw_rad)[0].tolist(),
        "window_padding": {str(n): window_padding(d.frame_start, d.frame_stop,
                                                  d.sequence_frames, n)
                           for n in REPORT_WINDOWS},
        "root_depth_vs_rig": d.depth_vs_rig,
        "warnings": depth_warnings(depth["p50"], d.depth_vs_rig),
    }


def depth_counters(config: dict) -> tuple[dict[str, DepthCounts], dict[str, dict]]:
    """Counters of root depths against the rig's own range (``rig``) and, for view
    placement, the configured one (``configured``); and the rig's entry saying why when
    it cannot load ({"rig": {"unavailable": ...}}, its counter then left out).

    Parameters
    ----------
    config : dict, the manifest's config (``rig``, ``placement``)
    """
    counts: dict[str, DepthCounts] = {}
    unavailable: dict[str, dict] = {}
    try:
        counts["rig"] = DepthCounts(rig_depth_range(load_pipeline_rig(config["rig"])))
    except (PipelineError, OSError, KeyError, ValueError) as exc:
        unavailable["rig"] = {"unavailable": f"rig {config.get('rig')!r} did not load: {exc}"}
    placement = config.get("placement", {})
    if placement.get("method") == "view":
        counts["configured"] = DepthCounts((placement["min_root_depth_m"],
                                            placement["max_root_depth_m"]))
    return counts, unavailable


def depth_warnings(median_m: float, depth_vs_rig: dict) -> list[str]:
    """One line per range of ``depth_vs_rig`` (``CorpusSample.depth_vs_rig``) that the median root
    depth `median_m` (metres) lies outside: no capture films its subjects mostly where
    its own rig cannot see them (an edited corpus, a unit mix-up, a broken placement)."""
    out = []
    for name, entry in depth_vs_rig.items():
        if "range_m" not in entry:
            continue
        lo, hi = entry["range_m"]
        if not lo <= median_m <= hi:
            what = "the rig's own" if name == "rig" else "the configured"
            out.append(f"median root depth {median_m:,.1f} m is outside {what} depth range "
                       f"{lo:.2f}-{hi:.2f} m: run `mocap-pipeline validate` on the corpus")
    return out
