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
from ..shards.bounds import DEFAULT_BOUNDS, PlausibilityBounds
from .padding import REPORT_WINDOWS, window_padding
from .sampling import SAMPLE_FRAMES, FrameSample, ItemSample
from .summaries import frames_by, percentiles, sequence_frames
from .tables import corpus_hours, read_manifest

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

_COLUMNS = ("clip_id", "split", "fps", "relpath", "joints_3d_world")
#: root path points kept per sequence for the top-view figure (evenly spread)
PATH_POINTS = 400
#: sequences whose root paths the top view draws at most (a uniform sample of them)
PATH_SEQUENCES = 200


@dataclass
class WorldSample:
    """What the report shows of a world corpus, per frame (N frames) and per sequence (n).

    root_height_m: (S,) float64 root joint height (world z), metres, of a uniform sample
    of S <= sample_frames frames (every frame when N <= sample_frames, in corpus order);
    root_height_extremes_m: (min, max) over all N frames.
    clip_id, split, relpath: (n,) str; frames: (n,) int64 frames per sequence; fps: (n,)
    float64 Hz; travel_m: (n,) float64 length of the root's path on the floor (x-y),
    metres; extent_m: (n,) float64 diagonal of the root path's x-y bounding box, metres;
    paths: the root x-y points (P, 2) float64 (at most PATH_POINTS each), metres, of at
    most PATH_SEQUENCES sequences drawn uniformly (all of them when there are no more),
    for the top view; sequence_frames: (n,) int64 each sequence's length by its manifest
    record.
    """

    root_height_m: np.ndarray
    root_height_extremes_m: tuple[float, float]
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
    def frame_weight(self) -> float:
        """Frames each sampled frame stands for (N / S; 1 when every frame is kept)."""
        return self.num_frames / max(len(self.root_height_m), 1)

    @property
    def seconds(self) -> np.ndarray:
        """(n,) float64 duration of each sequence, seconds: (frames - 1) / fps."""
        return (self.frames - 1) / self.fps


def _path_points(path: np.ndarray) -> np.ndarray:
    """At most PATH_POINTS x-y points (P, 2) evenly spread over a root path (T, 3)."""
    keep = np.unique(np.linspace(0, len(path) - 1, min(len(path), PATH_POINTS))
                     .round().astype(np.int64))
    return path[keep, :2].copy()


def collect_world(folder: str | Path, manifest: dict | None = None, *,
                  sample_frames: int = SAMPLE_FRAMES, seed: int = 0) -> WorldSample:
    """Stream every shard of a world corpus (ids and the root joint, one shard at a time)
    into a WorldSample.

    Parameters
    ----------
    folder : str or Path, the corpus folder
    manifest : dict or None, its parsed manifest (None: read it)
    sample_frames : int, root heights kept at most (see ``WorldSample``)
    seed : int, the samples' seed
    """
    folder = Path(folder)
    manifest = read_manifest(folder) if manifest is None else manifest
    root = manifest["joint_set"]["root"]
    heights = FrameSample(1, sample_frames, seed)
    paths = ItemSample(PATH_SEQUENCES, seed)
    clip_id, split, relpath, frames, fps = [], [], [], [], []
    travel, extent = [], []
    for shard in manifest["shards"]:
        data = read_shard_data(folder / shard["path"], only=_COLUMNS)
        c, off = data.columns, data.offsets["joints_3d_world"]
        roots = data.frames["joints_3d_world"][:, root].astype(np.float64)   # (N, 3)
        heights.add(roots[:, 2:])
        for i in range(data.num_clips):
            path = roots[off[i]:off[i + 1]]                                   # (T, 3)
            travel.append(float(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum()))
            extent.append(float(np.linalg.norm(path[:, :2].max(0) - path[:, :2].min(0))))
            paths.add(_path_points(path))
        clip_id += [str(x) for x in c["clip_id"]]
        split += [str(x) for x in c["split"]]
        relpath += [str(x) for x in c["relpath"]]
        frames += np.diff(off).tolist()
        fps += [float(x) for x in c["fps"]]
    return WorldSample(heights.values[:, 0], (float(heights.lo[0]), float(heights.hi[0])),
                       clip_id, split, relpath, np.asarray(frames, dtype=np.int64),
                       np.asarray(fps, dtype=np.float64), np.asarray(travel),
                       np.asarray(extent), paths.items, sequence_frames(manifest, relpath))


def world_statistics(folder: str | Path, sample: WorldSample | None = None, *,
                     fresh_windows: int = 2000) -> dict:
    """Summary numbers of a world corpus (JSON-friendly).

    kind "world"; sequences (= clips), frames, hours; percentiles of sequence_seconds,
    root_height_m (per frame: p0 and p100 exact, the others of the sampled frames, exact
    for a corpus of at most ``collect``'s ``sample_frames``), root_travel_m and
    root_extent_m (per sequence); frames_per_split; window_padding: per window length N
    (81, 351) the shares of window frames padded beyond the sequences' ends and beyond
    clip cuts (none: every sequence is whole); fresh_views: the views training draws
    (``loader.view_sample``, up to `fresh_windows` windows of N = 351 by each rule:
    unplaced share, root depths against the rig's own range, joints off the image; left
    out when `fresh_windows` is 0); warnings: statistics no real capture gives
    (``height_warnings``). An empty corpus gives ``{"kind": "world", "clips": 0}``.
    """
    d = collect_world(folder) if sample is None else sample
    if not d.num_clips:
        return {"kind": "world", "clips": 0}
    pct = percentiles
    zeros = np.zeros(d.num_clips, dtype=np.int64)
    height = pct(d.root_height_m, d.root_height_extremes_m)
    return {
        "kind": "world", "clips": d.num_clips, "sequences": d.num_clips,
        "frames": d.num_frames, "hours": round(corpus_hours(read_manifest(folder)), 6),
        "sequence_seconds": pct(d.seconds), "root_height_m": height,
        "root_travel_m": pct(d.travel_m), "root_extent_m": pct(d.extent_m),
        "frames_per_split": frames_by(d.split, d.frames),
        "window_padding": {str(n): window_padding(zeros, d.frames, d.sequence_frames, n)
                           for n in REPORT_WINDOWS},
        **({"fresh_views": sample_fresh_views(folder, max_windows=fresh_windows)}
           if fresh_windows > 0 else {}),
        "warnings": height_warnings(height["p50"]),
    }


def height_warnings(median_m: float,
                    bounds: PlausibilityBounds = DEFAULT_BOUNDS) -> list[str]:
    """A line when the median root height `median_m` (world z, metres) is outside the
    plausibility bounds' ``world_root_height_m`` (the floor is near z = 0)."""
    lo, hi = bounds.world_root_height_m
    if lo <= median_m <= hi:
        return []
    return [f"median root height {median_m:,.1f} m is outside {lo:g}-{hi:g} m (the floor "
            "is near z = 0): run `mocap-pipeline validate` on the corpus"]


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
    ax.hist(d.root_height_m, bins=40, range=d.root_height_extremes_m, color="#55a868",
            weights=np.full(len(d.root_height_m), d.frame_weight))
    median = float(np.median(d.root_height_m))
    ax.axvline(median, color="black", linestyle="--", label=f"median {median:.2f} m")
    ax.legend(loc="upper right")
    kept = len(d.root_height_m)
    sampled = "" if kept == d.num_frames else f"; bars: {kept:,} sampled"
    ax.set(title=f"root height ({d.num_frames:,} frames{sampled})",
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
    drawn = "" if len(d.paths) == d.num_clips else \
        f", {len(d.paths)} of {d.num_clips} sequences drawn uniformly"
    ax.set(title=f"root paths seen from above (dots: starts{drawn})", xlabel="x (m)",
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
