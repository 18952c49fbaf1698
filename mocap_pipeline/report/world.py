"""Numbers and figures of a world corpus (``store: world``): whole sequences in the world
frame, no views. What makes sense there: how long the sequences are, how high the root
goes (z up), how far it travels and how far apart its path spreads (what a view drawn at
training time must hold), frames per split, and the edge padding of training windows
(whole sequences: only their own ends pad). No image, depth, camera or yaw figures.

``collect_world`` reads the shards once (root joint and ids) into a ``WorldSample``;
``world_statistics`` is the JSON summary ``mocap-pipeline report`` prints for it; the
``panel_*`` functions draw it (matplotlib, the ``viz`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..loader.view_sample import sample_fresh_views
from ..shards import read_shard_data
from .padding import REPORT_WINDOWS, window_padding
from .summaries import frames_by, percentiles, sequence_frames
from .tables import corpus_hours, read_manifest

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

_COLUMNS = ("clip_id", "split", "fps", "relpath", "joints_3d_world")
#: root path points kept per sequence for the top-view figure (evenly spread)
PATH_POINTS = 400


@dataclass
class WorldSample:
    """What the report shows of a world corpus, per frame (N frames) and per sequence (n).

    root_height_m: (N,) float64 root joint height (world z), metres.
    clip_id, split, relpath: (n,) str; frames: (n,) int64 frames per sequence; fps: (n,)
    float64 Hz; travel_m: (n,) float64 length of the root's path on the floor (x-y),
    metres; extent_m: (n,) float64 diagonal of the root path's x-y bounding box, metres;
    paths: n (P, 2) float64 root x-y points (at most PATH_POINTS each), metres, for the
    top view; sequence_frames: (n,) int64 each sequence's length by its manifest record.
    """

    root_height_m: np.ndarray
    clip_id: list[str]
    split: list[str]
    relpath: list[str]
    frames: np.ndarray
    fps: np.ndarray
    travel_m: np.ndarray
    extent_m: np.ndarray
    paths: list[np.ndarray]
    sequence_frames: np.ndarray

    @property
    def num_clips(self) -> int:
        return len(self.clip_id)

    @property
    def num_frames(self) -> int:
        return int(self.frames.sum())

    @property
    def seconds(self) -> np.ndarray:
        """(n,) float64 duration of each sequence, seconds: (frames - 1) / fps."""
        return (self.frames - 1) / self.fps


def collect_world(folder: str | Path, manifest: dict | None = None) -> WorldSample:
    """Read every shard of a world corpus (ids and the root joint) into a WorldSample."""
    folder = Path(folder)
    manifest = read_manifest(folder) if manifest is None else manifest
    root = manifest["joint_set"]["root"]
    height, clip_id, split, relpath, frames, fps = [], [], [], [], [], []
    travel, extent, paths = [], [], []
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"], only=_COLUMNS)
        c, off = data.columns, data.offsets["joints_3d_world"]
        joints = data.frames["joints_3d_world"]
        for i in range(data.num_clips):
            path = joints[off[i]:off[i + 1], root].astype(np.float64)        # (T, 3)
            height.append(path[:, 2])
            travel.append(float(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum()))
            extent.append(float(np.linalg.norm(path[:, :2].max(0) - path[:, :2].min(0))))
            keep = np.unique(np.linspace(0, len(path) - 1, min(len(path), PATH_POINTS))
                             .round().astype(np.int64))
            paths.append(path[keep, :2])
        clip_id += [str(x) for x in c["clip_id"]]
        split += [str(x) for x in c["split"]]
        relpath += [str(x) for x in c["relpath"]]
        frames += np.diff(off).tolist()
        fps += [float(x) for x in c["fps"]]
    return WorldSample(np.concatenate(height) if height else np.zeros(0), clip_id, split,
                       relpath, np.asarray(frames, dtype=np.int64),
                       np.asarray(fps, dtype=np.float64), np.asarray(travel),
                       np.asarray(extent), paths, sequence_frames(manifest, relpath))


def world_statistics(folder: str | Path, sample: WorldSample | None = None, *,
                     fresh_windows: int = 2000) -> dict:
    """Summary numbers of a world corpus (JSON-friendly).

    kind "world"; sequences (= clips), frames, hours; percentiles of sequence_seconds,
    root_height_m (per frame), root_travel_m and root_extent_m (per sequence);
    frames_per_split; window_padding: per window length N (81, 351) the shares of window
    frames padded beyond the sequences' ends and beyond clip cuts (none: every sequence
    is whole); fresh_views: the views training draws (``loader.view_sample``, up to
    `fresh_windows` windows of N = 351 by each rule: unplaced share, root depths against
    the rig's own range, joints off the image; left out when `fresh_windows` is 0). An
    empty corpus gives ``{"kind": "world", "clips": 0}``.
    """
    d = collect_world(folder) if sample is None else sample
    if not d.num_clips:
        return {"kind": "world", "clips": 0}
    pct = percentiles
    zeros = np.zeros(d.num_clips, dtype=np.int64)
    return {
        "kind": "world", "clips": d.num_clips, "sequences": d.num_clips,
        "frames": d.num_frames, "hours": round(corpus_hours(read_manifest(folder)), 6),
        "sequence_seconds": pct(d.seconds), "root_height_m": pct(d.root_height_m),
        "root_travel_m": pct(d.travel_m), "root_extent_m": pct(d.extent_m),
        "frames_per_split": frames_by(d.split, d.frames),
        "window_padding": {str(n): window_padding(zeros, d.frames, d.sequence_frames, n)
                           for n in REPORT_WINDOWS},
        **({"fresh_views": sample_fresh_views(folder, max_windows=fresh_windows)}
           if fresh_windows > 0 else {}),
    }


# ----------------------------------------------------------------------------- figures


def panel_lengths(ax: Axes, d: WorldSample) -> None:
    """Histogram of the sequences' durations (seconds), the report's window lengths
    marked (N = 81 and 351 frames at the corpus rate)."""
    ax.hist(d.seconds, bins=30, color="#4c72b0")
    rate = float(np.median(d.fps))
    for n, style in zip(REPORT_WINDOWS, ("--", ":"), strict=True):
        span_s = (n - 1) / rate
        ax.axvline(span_s, color="black", linestyle=style,
                   label=f"window N = {n} ({span_s:.1f} s)")
    ax.legend(loc="upper right")
    ax.set(title=f"sequence length ({d.num_clips} sequences)", xlabel="duration (s)",
           ylabel="sequences")


def panel_height(ax: Axes, d: WorldSample) -> None:
    """Histogram of the root joint's height (world z, metres), one count per frame."""
    ax.hist(d.root_height_m, bins=40, color="#55a868")
    median = float(np.median(d.root_height_m))
    ax.axvline(median, color="black", linestyle="--", label=f"median {median:.2f} m")
    ax.legend(loc="upper right")
    ax.set(title=f"root height ({len(d.root_height_m):,} frames)",
           xlabel="root joint height z, world (m)", ylabel="frames")


def panel_extent(ax: Axes, d: WorldSample) -> None:
    """Per sequence: the root path's x-y extent (box diagonal) against its length on the
    floor, metres: what one static view would have to hold."""
    ax.scatter(d.travel_m, d.extent_m, s=18, color="#8172b2")
    ax.set(title="root path per sequence", xlabel="root travel on the floor (m)",
           ylabel="root path extent, x-y box diagonal (m)")


def panel_paths(ax: Axes, d: WorldSample) -> None:
    """Top view of every sequence's root path (x-y, metres, equal scale), start dots."""
    for path in d.paths:
        line = ax.plot(path[:, 0], path[:, 1], linewidth=1)[0]
        ax.plot(path[0, 0], path[0, 1], "o", markersize=3, color=line.get_color())
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(title="root paths seen from above (dots: starts)", xlabel="x (m)",
           ylabel="y (m)")


def world_figures(d: WorldSample) -> dict[str, Figure]:
    """The page's figures of a world corpus: {"lengths", "paths", "splits"} -> Figure."""
    from .viz import new_figure, panel_splits

    out = {}
    fig = new_figure("the report page", figsize=(13, 4.5), layout="constrained")
    panel_lengths(fig.add_subplot(1, 2, 1), d)
    panel_height(fig.add_subplot(1, 2, 2), d)
    out["lengths"] = fig
    fig = new_figure("the report page", figsize=(13, 5.5), layout="constrained")
    panel_paths(fig.add_subplot(1, 2, 1), d)
    panel_extent(fig.add_subplot(1, 2, 2), d)
    out["paths"] = fig
    fig = new_figure("the report page", figsize=(6.5, 4.5), layout="constrained")
    panel_splits(fig.add_subplot(1, 1, 1), d)
    out["splits"] = fig
    return out


def world_overview(d: WorldSample, title: str = "") -> Figure:
    """The 2 x 2 overview of a world corpus (``report --plot``)."""
    from .viz import new_figure

    fig = new_figure("report --plot", figsize=(14, 10), layout="constrained")
    panel_lengths(fig.add_subplot(2, 2, 1), d)
    panel_height(fig.add_subplot(2, 2, 2), d)
    panel_paths(fig.add_subplot(2, 2, 3), d)
    panel_extent(fig.add_subplot(2, 2, 4), d)
    what = f"world corpus, {d.num_clips:,} sequences, {d.num_frames:,} frames"
    fig.suptitle(f"{title}: {what}" if title else what)
    return fig
