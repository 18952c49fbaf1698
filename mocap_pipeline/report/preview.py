"""Previews of clips: the 2D skeleton in the camera's image (pixels, y down, the image
border drawn) beside the 3D skeleton in the camera frame (metres), the subject's left side
in one colour and the right side in another, so a person sees at a glance that poses look
human, that the sides are right and that the subject is in view.

A world corpus's clip (a whole sequence, no view) gets a 3D-only preview: the skeleton in
the world frame (metres, z up) and the root's path seen from above.

Output by suffix: ``.png`` a still of a few sampled frames (2D above 3D), ``.gif`` an
animation (matplotlib's Pillow writer), ``.mp4`` an animation when matplotlib finds
ffmpeg. Needs matplotlib (the ``viz`` extra).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PipelineError
from ..kinds import WORLD, manifest_kind
from ..shards import read_shard_data
from .tables import read_manifest
from .viz import LEFT, MIDDLE, RIGHT, new_figure, side_colours

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

SUFFIXES = (".png", ".gif", ".mp4")
#: frames a PNG shows / an animation shows at most, unless told otherwise
STILL_FRAMES, ANIMATION_FRAMES = 4, 40
_COLUMNS = ("clip_id", "subset", "split", "fps", "camera_name", "camera_width",
            "camera_height", "joints_2d", "joints_3d_camera")
_WORLD_COLUMNS = ("clip_id", "subset", "split", "fps", "joints_3d_world")


class PreviewError(PipelineError):
    """A preview cannot be made: unknown clip id, output suffix, or no movie writer."""


@dataclass
class ClipView:
    """What a preview draws of one clip (T frames, J joints).

    joints_2d: (T, J, 2) pixels in the image (u right, v down); joints_3d: (T, J, 3)
    metres in the camera frame (x right, y down, z forward); width, height: image size,
    pixels; fps: frames per second; names, parents: (J,) joint names and parent indices
    (-1 for the root), from the manifest's joint set.
    """

    clip_id: str
    subset: str
    split: str
    camera: str
    width: int
    height: int
    fps: float
    joints_2d: np.ndarray
    joints_3d: np.ndarray
    names: list[str]
    parents: list[int]

    @property
    def num_frames(self) -> int:
        return int(self.joints_2d.shape[0])


@dataclass
class WorldClipView:
    """What a preview draws of one world clip (T frames, J joints): joints_3d (T, J, 3)
    metres in the world frame (z up); fps; names, parents as in ClipView."""

    clip_id: str
    subset: str
    split: str
    fps: float
    joints_3d: np.ndarray
    names: list[str]
    parents: list[int]

    @property
    def num_frames(self) -> int:
        return int(self.joints_3d.shape[0])


def clip_ids(folder: str | Path) -> list[str]:
    """Every clip id of a corpus, sorted (reads only the clip_id column of each shard)."""
    folder = Path(folder)
    ids: list[str] = []
    for shard in read_manifest(folder)["shards"]:
        ids += [str(x) for x in read_shard_data(folder / shard["path"],
                                                only=["clip_id"]).columns["clip_id"]]
    return sorted(ids)


def sample_clip_ids(ids: list[str], k: int) -> list[str]:
    """k clip ids spread evenly over the sorted ids (deterministic; all when fewer)."""
    ids = sorted(ids)
    if len(ids) <= k:
        return ids
    return [ids[int((i + 0.5) * len(ids) / k)] for i in range(k)]


def sample_frames(num_frames: int, k: int) -> np.ndarray:
    """(<= k,) distinct frame indices spread from the first to the last frame."""
    return np.unique(np.linspace(0, num_frames - 1, max(1, k)).round().astype(np.int64))


def load_clips(folder: str | Path, wanted: list[str]
               ) -> dict[str, ClipView | WorldClipView]:
    """The ClipViews of clip ids ``wanted`` (WorldClipViews for a world corpus); raises
    PreviewError naming a few valid ids (close matches first) when one is not in the
    corpus."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    world = manifest_kind(manifest) == WORLD
    joint_set = manifest["joint_set"]
    names, parents = list(joint_set["names"]), [int(p) for p in joint_set["parents"]]
    out: dict[str, ClipView | WorldClipView] = {}
    seen: list[str] = []
    wanted_set = set(wanted)
    for shard in manifest["shards"]:
        path = folder / shard["path"]
        ids = [str(x) for x in read_shard_data(path, only=["clip_id"]).columns["clip_id"]]
        seen += ids
        hits = [i for i, cid in enumerate(ids) if cid in wanted_set]
        if not hits:
            continue
        data = read_shard_data(path, only=_WORLD_COLUMNS if world else _COLUMNS)
        c = data.columns
        off = data.offsets["joints_3d_world" if world else "joints_2d"]
        for i in hits:
            lo, hi = int(off[i]), int(off[i + 1])
            if world:
                out[ids[i]] = WorldClipView(
                    ids[i], str(c["subset"][i]), str(c["split"][i]), float(c["fps"][i]),
                    data.frames["joints_3d_world"][lo:hi], names, parents)
                continue
            out[ids[i]] = ClipView(
                ids[i], str(c["subset"][i]), str(c["split"][i]), str(c["camera_name"][i]),
                int(c["camera_width"][i]), int(c["camera_height"][i]), float(c["fps"][i]),
                data.frames["joints_2d"][lo:hi], data.frames["joints_3d_camera"][lo:hi],
                names, parents)
    missing = [cid for cid in wanted if cid not in out]
    if missing:
        raise PreviewError(_not_found(folder, missing[0], seen))
    return out


def _not_found(folder: Path, clip_id: str, ids: list[str]) -> str:
    if not ids:
        return f"clip {clip_id!r}: {folder} is an empty corpus (no clips)"
    close = difflib.get_close_matches(clip_id, ids, n=5, cutoff=0.6)
    examples = close or sample_clip_ids(ids, 5)
    return (f"clip {clip_id!r} is not in {folder} ({len(ids)} clips); "
            f"{'close matches' if close else 'valid ids are e.g.'}:\n"
            + "\n".join(f"  {x!r}" for x in examples))


def check_output(out: str | Path) -> None:
    """Fail early on what would stop ``write_preview`` writing ``out``: a suffix other than
    SUFFIXES (PreviewError), no matplotlib (VizMissing), an MP4 without ffmpeg
    (PreviewError)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise PreviewError(f"{out}: a preview is {', '.join(SUFFIXES)}, not {suffix!r}")
    new_figure("a clip preview")
    from matplotlib import animation

    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise PreviewError(f"{out}: MP4 needs ffmpeg, which matplotlib cannot find "
                           "(install ffmpeg or set rcParams['animation.ffmpeg_path']); "
                           "write a .gif instead")


# ----------------------------------------------------------------------------- drawing


def _plotted(xyz: np.ndarray, kind: str = "3d") -> np.ndarray:
    """(..., 3) points -> the 3D axes' coordinates, metres: camera-frame points ("3d") as
    (x right, z depth, -y up); world points ("world", z up) as they are."""
    if kind == "world":
        return np.asarray(xyz)
    return np.stack([xyz[..., 0], xyz[..., 2], -xyz[..., 1]], -1)


def _half_side(points: np.ndarray, minimum: float) -> float:
    """Half the side of a square / cube that holds every frame's joints around the centre
    of that frame's box, whatever the frame (points: (T, J, C)); at least ``minimum``."""
    extent = (points.max(1) - points.min(1)).max()
    return max(minimum, float(extent) / 2 * 1.15)


class SkeletonArtists:
    """The lines of one skeleton on one Axes, drawn once and moved to frame t by
    ``show(t)``. Kinds:

    - "image": 2D in the whole image, pixels (u right, v down), the image border drawn;
    - "zoom": 2D around the pose, pixels, same scale for every frame of the clip;
    - "3d": on a 3D Axes, the camera frame plotted as x (right), z (depth) and -y (up),
      metres, equal scale, one cube size for the whole clip centred on the frame's
      pose, a grey shadow on the cube's floor;
    - "world": the same for a world clip (``WorldClipView``): x, y, z up, metres.

    Bones take their child joint's side colour (``side_colours``); joints are dots."""

    KINDS = ("image", "zoom", "3d", "world")

    def __init__(self, ax: Axes, view: ClipView | WorldClipView, kind: str = "image"
                 ) -> None:
        if kind not in self.KINDS:
            raise ValueError(f"kind {kind!r} is not one of {self.KINDS}")
        self.ax, self.view, self.kind = ax, view, kind
        colours = side_colours(view.names)
        self.bones = [(p, j) for j, p in enumerate(view.parents) if p >= 0]
        self.groups = [(c, np.array([j for j, cj in enumerate(colours) if cj == c]))
                       for c in (MIDDLE, LEFT, RIGHT) if c in colours]
        spatial = kind in ("3d", "world")
        empty: tuple[list, ...] = ([], [], []) if spatial else ([], [])
        if spatial:
            self.half = _half_side(_plotted(view.joints_3d, kind), 0.5)
            self.shadow = [ax.plot(*empty, color="#b0b0b0", linewidth=2)[0]
                           for _ in self.bones]
        else:
            self.half = _half_side(view.joints_2d, 20.0)
            self.shadow = []
        self.bone_lines = [ax.plot(*empty, color=colours[j], linewidth=2.6,
                                   solid_capstyle="round")[0] for _, j in self.bones]
        self.joint_marks = [ax.plot(*empty, linestyle="none", marker="o", markersize=4,
                                    color=c)[0] for c, _ in self.groups]
        self._axes()
        self.title = ax.set_title("", fontsize=9)

    def _axes(self) -> None:
        ax, view = self.ax, self.view
        if self.kind in ("3d", "world"):
            from matplotlib.ticker import MaxNLocator

            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=18, azim=-50)
            for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
                axis.set_major_locator(MaxNLocator(4))
            labels = (("x (m)", "y (m)", "z (m, up)") if self.kind == "world" else
                      ("x (m, right)", "z (m, depth)", "-y (m, up)"))
            ax.set_xlabel(labels[0], fontsize=8)
            ax.set_ylabel(labels[1], fontsize=8)
            ax.set_zlabel(labels[2], fontsize=8)
            ax.tick_params(labelsize=6)
            return
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0, 0), view.width, view.height, facecolor="#f4f4f4",
                               edgecolor="black", linewidth=1.5, zorder=0))
        if self.kind == "image":
            pad = 0.04 * max(view.width, view.height)
            ax.set_xlim(-pad, view.width + pad)
            ax.set_ylim(view.height + pad, -pad)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)", fontsize=8)
        ax.set_ylabel("v (px, down)", fontsize=8)
        ax.tick_params(labelsize=7)

    def show(self, t: int) -> None:
        """Move the lines (and for "zoom" and "3d" the axes) to frame t."""
        view = self.view
        if self.kind not in ("3d", "world"):
            uv = view.joints_2d[t]
            for line, (p, j) in zip(self.bone_lines, self.bones, strict=True):
                line.set_data(uv[[p, j], 0], uv[[p, j], 1])
            for mark, (_, idx) in zip(self.joint_marks, self.groups, strict=True):
                mark.set_data(uv[idx, 0], uv[idx, 1])
            if self.kind == "image":
                self.title.set_text(f"2D in the image, frame {t} ({t / view.fps:.2f} s)")
                return
            centre = (uv.min(0) + uv.max(0)) / 2
            self.ax.set_xlim(centre[0] - self.half, centre[0] + self.half)
            self.ax.set_ylim(centre[1] + self.half, centre[1] - self.half)    # v down
            self.title.set_text(f"2D zoomed to the pose, frame {t}")
            return
        plotted = _plotted(view.joints_3d[t], self.kind)                   # (J, 3)
        centre, half = (plotted.min(0) + plotted.max(0)) / 2, self.half
        floor = centre[2] - half
        for line, shadow, (p, j) in zip(self.bone_lines, self.shadow, self.bones,
                                        strict=True):
            line.set_data_3d(*plotted[[p, j]].T)
            shadow.set_data_3d(plotted[[p, j], 0], plotted[[p, j], 1], [floor, floor])
        for mark, (_, idx) in zip(self.joint_marks, self.groups, strict=True):
            mark.set_data_3d(*plotted[idx].T)
        self.ax.set_xlim(centre[0] - half, centre[0] + half)
        self.ax.set_ylim(centre[1] - half, centre[1] + half)
        self.ax.set_zlim(centre[2] - half, centre[2] + half)
        self.title.set_text(f"3D, {'world' if self.kind == 'world' else 'camera'} frame (m), "
                            f"frame {t}")


def side_legend(fig: Figure) -> None:
    """The figure's legend of the side colours (``side_colours``)."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=LEFT, linewidth=3, label="subject's left (left_*)"),
               Line2D([], [], color=RIGHT, linewidth=3, label="subject's right (right_*)"),
               Line2D([], [], color=MIDDLE, linewidth=3, label="middle")]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False)


def _title(view: ClipView | WorldClipView) -> str:
    if isinstance(view, WorldClipView):
        return (f"{view.clip_id}\n{view.subset}, split {view.split}, world frame (no view), "
                f"{view.num_frames} frames at {view.fps:g} Hz")
    return (f"{view.clip_id}\n{view.subset}, split {view.split}, camera {view.camera} "
            f"({view.width} x {view.height} px), {view.num_frames} frames at {view.fps:g} Hz")


class RootPath:
    """The root's path of a world clip seen from above (x-y, metres, equal scale) on one
    Axes, with the sampled frames `marked` as numbered dots and ``show(t)`` moving a
    marker to frame t."""

    def __init__(self, ax: Axes, view: WorldClipView, root: int,
                 marked: np.ndarray | None = None) -> None:
        self.path = view.joints_3d[:, root, :2].astype(np.float64)          # (T, 2)
        ax.plot(*self.path.T, color="#4c72b0", linewidth=1.5)
        ax.plot(*self.path[0], "o", color="#4c72b0", markersize=5, label="start")
        for t in [] if marked is None else marked.tolist():
            ax.plot(*self.path[t], "o", color="black", markersize=4)
            ax.annotate(str(t), self.path[t], textcoords="offset points", xytext=(4, 4),
                        fontsize=7)
        self.marker = ax.plot([], [], "o", color="#e8301c", markersize=7)[0]
        ax.set_aspect("equal", adjustable="datalim")
        ax.set(title="root path from above (frames marked)", xlabel="x (m)", ylabel="y (m)")
        ax.legend(loc="best", fontsize=7)

    def show(self, t: int) -> None:
        self.marker.set_data([self.path[t, 0]], [self.path[t, 1]])


def _root_index(view: WorldClipView) -> int:
    """The root joint's index (the joint without a parent)."""
    return view.parents.index(-1) if -1 in view.parents else 0


def world_still_figure(view: WorldClipView, frames: int = STILL_FRAMES) -> Figure:
    """A Figure of ``frames`` sampled frames of a world clip: the 3D skeletons in the
    world frame (top row) and the root's path from above with those frames marked."""
    picked = sample_frames(view.num_frames, frames)
    n = len(picked)
    fig = new_figure("a clip preview", figsize=(3.7 * n, 8.2))
    fig.subplots_adjust(left=0.06, right=0.96, top=0.88, bottom=0.08, wspace=0.35,
                        hspace=0.3)
    for k, t in enumerate(picked.tolist()):
        SkeletonArtists(fig.add_subplot(2, n, k + 1, projection="3d"), view,
                        "world").show(t)
    RootPath(fig.add_subplot(2, 1, 2), view, _root_index(view), picked)
    fig.suptitle(_title(view), fontsize=10)
    side_legend(fig)
    return fig


def still_figure(view: ClipView | WorldClipView, frames: int = STILL_FRAMES) -> Figure:
    """A Figure of ``frames`` sampled frames, one column each: the 2D skeleton in the
    whole image, the 2D skeleton zoomed to the pose, the 3D skeleton (a world clip:
    ``world_still_figure``)."""
    if isinstance(view, WorldClipView):
        return world_still_figure(view, frames)
    picked = sample_frames(view.num_frames, frames)
    n = len(picked)
    fig = new_figure("a clip preview", figsize=(3.7 * n, 11.4))
    fig.subplots_adjust(left=0.06, right=0.96, top=0.91, bottom=0.06, wspace=0.35,
                        hspace=0.25)
    for k, t in enumerate(picked.tolist()):
        SkeletonArtists(fig.add_subplot(3, n, k + 1), view, "image").show(t)
        SkeletonArtists(fig.add_subplot(3, n, n + k + 1), view, "zoom").show(t)
        SkeletonArtists(fig.add_subplot(3, n, 2 * n + k + 1, projection="3d"), view,
                        "3d").show(t)
    fig.suptitle(_title(view), fontsize=10)
    side_legend(fig)
    return fig


def write_preview(view: ClipView | WorldClipView, out: str | Path, frames: int | None = None,
                  dpi: int = 90) -> Path:
    """Write a preview of one clip; the format follows out's suffix (``SUFFIXES``).

    frames: how many frames to sample (PNG default STILL_FRAMES, animations default
    ANIMATION_FRAMES, played back at the clip's real speed). Raises PreviewError for an
    unknown suffix or an MP4 without ffmpeg, VizMissing without matplotlib."""
    out = Path(out)
    check_output(out)
    suffix = out.suffix.lower()
    if suffix == ".png":
        fig = still_figure(view, frames or STILL_FRAMES)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi)
        return out
    return _write_animation(view, out, frames or ANIMATION_FRAMES, dpi)


def _write_animation(view: ClipView | WorldClipView, out: Path, frames: int, dpi: int
                     ) -> Path:
    fig = new_figure("a clip preview", figsize=(14, 5.4))
    from matplotlib import animation

    picked = sample_frames(view.num_frames, frames)
    span_s = max(view.num_frames - 1, 1) / view.fps
    fps = max(1.0, (len(picked) - 1) / span_s)      # real speed
    writer: animation.AbstractMovieWriter = (
        animation.FFMpegWriter(fps=fps) if out.suffix.lower() == ".mp4"
        else animation.PillowWriter(fps=fps))
    fig.subplots_adjust(left=0.05, right=0.97, top=0.84, bottom=0.12, wspace=0.25)
    skeletons: list[SkeletonArtists | RootPath]
    if isinstance(view, WorldClipView):
        skeletons = [SkeletonArtists(fig.add_subplot(1, 2, 1, projection="3d"), view,
                                     "world"),
                     RootPath(fig.add_subplot(1, 2, 2), view, _root_index(view))]
    else:
        skeletons = [SkeletonArtists(fig.add_subplot(1, 3, 1), view, "image"),
                     SkeletonArtists(fig.add_subplot(1, 3, 2), view, "zoom"),
                     SkeletonArtists(fig.add_subplot(1, 3, 3, projection="3d"), view,
                                     "3d")]
    fig.suptitle(_title(view), fontsize=10)
    side_legend(fig)
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out), dpi):
        for t in picked.tolist():
            for skeleton in skeletons:
                skeleton.show(t)
            writer.grab_frame()
    return out
