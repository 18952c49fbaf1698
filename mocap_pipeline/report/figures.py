"""Figures of a corpus (matplotlib, the ``viz`` extra): one function per panel, drawn into
a given Axes from a ``CorpusSample``, so the overview PNG (``plot_report``) and the HTML
page's figures (``write_figures``) show the same panels.

Every panel names its units and counts: image positions as fractions of the image width
and height (0..1 is in view, v grows downwards as in the image), depths in metres,
histograms in frames or clips, with colour bars for the 2D histograms.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .stats import JOINT_RANGE, ROOT_BINS, CorpusSample, collect, yaw_histogram
from .summaries import frames_by
from .viz import new_figure, panel_splits

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .world import WorldSample

#: at most this many cameras get their own bar; the rest are summed into one
MAX_CAMERA_BARS = 40
_DPI = 100


def _image_axes(ax: Axes) -> None:
    """Fractions of the image, y down, the image border drawn."""
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), 1, 1, fill=False, edgecolor="black", linewidth=1.2,
                           linestyle="--", label="image border"))
    lo, hi = JOINT_RANGE
    ax.set_xlim(lo, hi)
    ax.set_ylim(hi, lo)
    ax.set_aspect("equal")
    ax.set_xlabel("u / image width")
    ax.set_ylabel("v / image height (down)")


def panel_root_image(fig: Figure, ax: Axes, d: CorpusSample) -> None:
    """2D histogram of the root joint's image position (frames per bin, colour bar)."""
    lo, hi = JOINT_RANGE
    edges = np.linspace(lo, hi, ROOT_BINS + 1)
    counts = np.ma.masked_less(d.root_hist.T, 1)            # rows: v, columns: u; 0: blank
    mesh = ax.pcolormesh(edges, edges, counts, cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="frames per bin", shrink=0.85)
    _image_axes(ax)
    ax.set_title(f"root joint in the image ({d.num_frames:,} frames)")


def panel_joints_image(fig: Figure, ax: Axes, d: CorpusSample) -> None:
    """Where all joints of all frames fall in the image (log colour scale)."""
    from matplotlib.colors import LogNorm

    hist = np.ma.masked_equal(d.joints_hist.T, 0)          # rows: v, columns: u
    lo, hi = JOINT_RANGE
    image = ax.imshow(hist, extent=(lo, hi, hi, lo), origin="upper", cmap="magma_r",
                      norm=LogNorm(vmin=1, vmax=max(2, int(d.joints_hist.max()))),
                      interpolation="nearest")
    fig.colorbar(image, ax=ax, label="joints per bin (log scale)", shrink=0.85)
    _image_axes(ax)
    ax.set_title(f"all joints in the image ({int(d.joints_hist.sum()):,} joints)")


def _sampled_note(d: CorpusSample) -> str:
    """``; bars: S sampled`` when the histograms are of S sampled frames, else nothing."""
    kept = len(d.frame_values)
    return "" if kept == d.num_frames else f"; bars: {kept:,} sampled"


def panel_depth(ax: Axes, d: CorpusSample) -> None:
    """Histogram of the root joint's depth in metres, median marked (of the sampled
    frames, each counting for ``frame_weight`` frames)."""
    ax.hist(d.depth_m, bins=40, range=d.extremes("depth_m"), color="#4c72b0",
            weights=np.full(len(d.depth_m), d.frame_weight))
    median = float(np.median(d.depth_m))
    ax.axvline(median, color="black", linestyle="--", label=f"median {median:.2f} m")
    ax.legend(loc="upper right")
    ax.set(title=f"root depth ({d.num_frames:,} frames{_sampled_note(d)})",
           xlabel="root joint depth z, camera frame (m)", ylabel="frames")


def panel_box(ax: Axes, d: CorpusSample) -> None:
    """Histogram of the 2D pose box height as a fraction of the image height (of the
    sampled frames, each counting for ``frame_weight`` frames)."""
    height = d.box_wh[:, 1]
    ax.hist(height, bins=40, range=(0.0, max(1.0, d.extremes("box_h")[1])), color="#55a868",
            weights=np.full(len(height), d.frame_weight))
    median = float(np.median(height))
    ax.axvline(median, color="black", linestyle="--", label=f"median {median:.2f}")
    ax.legend(loc="upper right")
    ax.set(title=f"2D pose height ({d.num_frames:,} frames{_sampled_note(d)})",
           xlabel="2D pose box height / image height", ylabel="frames")


def panel_cameras(ax: Axes, d: CorpusSample) -> None:
    """Frames per camera as horizontal bars with their counts; cameras past
    MAX_CAMERA_BARS (least used) are summed into one bar."""
    counts = sorted(frames_by(d.camera, d.frames).items(), key=lambda kv: (-kv[1], kv[0]))
    if len(counts) > MAX_CAMERA_BARS:
        rest = counts[MAX_CAMERA_BARS - 1:]
        counts = counts[:MAX_CAMERA_BARS - 1] + [
            (f"{len(rest)} other cameras", sum(n for _, n in rest))]
    names = [name for name, _ in counts][::-1]
    values = [n for _, n in counts][::-1]
    bars = ax.barh(range(len(names)), values, color="#8172b2")
    ax.bar_label(bars, labels=[f"{v:,}" for v in values], padding=2, fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_xlim(0, max(values) * 1.15)
    ax.set(title=f"frames per camera ({len(set(d.camera))} cameras)", xlabel="frames",
           ylabel="camera (rig name)")


def panel_yaw(ax: Axes, d: CorpusSample) -> None:
    """Polar histogram of the placement yaw (turn about world +z, counter-clockwise seen
    from above), clips per bin, counts written on the bars. ``ax`` must be polar."""
    counts, edges = yaw_histogram(d.yaw_rad)
    width = edges[1] - edges[0]
    bars = ax.bar(edges[:-1], counts, width=width, align="edge", color="#dd8452",
                  edgecolor="white")
    top = max(1, int(counts.max()))
    for bar, n in zip(bars, counts.tolist(), strict=True):
        ax.text(bar.get_x() + width / 2, n + 0.08 * top, str(n), ha="center",
                va="center", fontsize=8)
    ax.set_ylim(0, top * 1.25)
    ax.set_yticklabels([])                     # the counts are written on the bars
    ax.set_thetagrids(range(0, 360, 45), [f"{a}°" if a <= 180 else f"{a - 360}°"
                                          for a in range(0, 360, 45)])
    ax.set_title(f"placement yaw ({d.num_clips} clips, "
                 f"clips per {math.degrees(width):.0f}° bin)", pad=14)


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return path


def overview_figure(d: CorpusSample, title: str = "") -> Figure:
    """The 2 x 3 overview: root joint and all joints in the image, placement yaw, root
    depth, 2D pose height, frames per camera. d must hold at least one clip."""
    fig = new_figure("report --plot", figsize=(17, 10), layout="constrained")
    grid = fig.add_gridspec(2, 3)
    panel_root_image(fig, fig.add_subplot(grid[0, 0]), d)
    panel_joints_image(fig, fig.add_subplot(grid[0, 1]), d)
    panel_yaw(fig.add_subplot(grid[0, 2], projection="polar"), d)
    panel_depth(fig.add_subplot(grid[1, 0]), d)
    panel_box(fig.add_subplot(grid[1, 1]), d)
    panel_cameras(fig.add_subplot(grid[1, 2]), d)
    fig.suptitle(f"{title}: {d.num_clips:,} clips, {d.num_frames:,} frames" if title
                 else f"{d.num_clips:,} clips, {d.num_frames:,} frames")
    return fig


def plot_report(folder: str | Path, out_png: str | Path,
                sample: CorpusSample | None = None) -> Path:
    """Write the overview figure (``overview_figure``) of a corpus as a PNG; returns
    out_png. sample: an already collected CorpusSample of the folder. Raises VizMissing
    without matplotlib and ValueError for an empty corpus (nothing to plot)."""
    d = collect(folder) if sample is None else sample
    if not d.num_clips:
        raise ValueError(f"{folder}: empty corpus (no clips), nothing to plot")
    if not isinstance(d, CorpusSample):  # a world corpus: its own panels
        from .world import world_overview

        return _save(world_overview(d, Path(folder).name), Path(out_png))
    return _save(overview_figure(d, Path(folder).name), Path(out_png))


def page_figures(d: CorpusSample) -> dict[str, Figure]:
    """The HTML page's figures: {"image", "depth_size", "cameras", "yaw_splits"} ->
    Figure. d must hold at least one clip."""
    out = {}
    fig = new_figure("the report page", figsize=(13, 5.2), layout="constrained")
    panel_root_image(fig, fig.add_subplot(1, 2, 1), d)
    panel_joints_image(fig, fig.add_subplot(1, 2, 2), d)
    out["image"] = fig

    fig = new_figure("the report page", figsize=(13, 4.5), layout="constrained")
    panel_depth(fig.add_subplot(1, 2, 1), d)
    panel_box(fig.add_subplot(1, 2, 2), d)
    out["depth_size"] = fig

    cameras = min(len(set(d.camera)), MAX_CAMERA_BARS)
    fig = new_figure("the report page", figsize=(9, 1.2 + 0.22 * cameras),
                     layout="constrained")
    panel_cameras(fig.add_subplot(1, 1, 1), d)
    out["cameras"] = fig

    fig = new_figure("the report page", figsize=(13, 5.2), layout="constrained")
    panel_yaw(fig.add_subplot(1, 2, 1, projection="polar"), d)
    panel_splits(fig.add_subplot(1, 2, 2), d)
    out["yaw_splits"] = fig
    return out


def write_figures(sample: CorpusSample | WorldSample, folder: str | Path) -> dict[str, Path]:
    """The page's figures (``page_figures``; a world corpus's ``world.world_figures``) as
    ``folder/<key>.png``: key -> path."""
    if isinstance(sample, CorpusSample):
        figures = page_figures(sample)
    else:
        from .world import world_figures

        figures = world_figures(sample)
    return {key: _save(fig, Path(folder) / f"{key}.png") for key, fig in figures.items()}
