"""``uplift predict --preview FILE``: one sequence's 2D input and its 3D prediction side by
side (and the ground truth where the input is a corpus), drawn with the corpus previews'
skeletons (``mocap_pipeline.report.preview.SkeletonArtists``): the 2D in the image
(pixels), the 3D in the camera frame (metres).

Output by suffix (``mocap_pipeline.report.preview.SUFFIXES``): ``.gif`` (Pillow) or
``.mp4`` (ffmpeg) an animation of up to ``ANIMATION_FRAMES`` frames at the sequence's real
speed; ``.png`` a still of ``STILL_FRAMES`` frames. The model reads only the key-frames
(global frame index a multiple of s_in): the 2D of the other frames is drawn faded and
titled "not read".
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from mocap_pipeline.cameras import denormalize_pixels
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.regressors import load_joint_set
from mocap_pipeline.regressors.shipped import shipped_joint_sets
from mocap_pipeline.report.preview import (
    ANIMATION_FRAMES,
    STILL_FRAMES,
    ClipView,
    SkeletonArtists,
    check_output,
    sample_frames,
    side_legend,
)
from mocap_pipeline.report.tables import read_manifest
from mocap_pipeline.report.viz import new_figure

from .evaluate import EvalSequence
from .metrics import mpjpe_per_pose

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: alpha of the 2D skeleton at frames the model does not read
FADED = 0.3


def pick_sequence(seqs: Sequence[EvalSequence], name: str | None, where: str) -> int:
    """Index of the sequence called `name` (its ``name``: a corpus clip id, or
    ``subject/action#camera`` of a keypoint file; ``subject/action`` means camera 0), the
    first when None; a ConfigError naming close matches otherwise.

    Parameters
    ----------
    seqs : the predicted sequences; name : str or None; where : the input, for the message
    """
    if not seqs:
        raise ConfigError(f"{where}: no sequences to preview")
    if name is None:
        return 0
    names = [s.name for s in seqs]
    for wanted in (name, f"{name}#0"):
        if wanted in names:
            return names.index(wanted)
    close = difflib.get_close_matches(name, names, n=5, cutoff=0.5) or names[:5]
    raise ConfigError(f"{where}: --preview-sequence {name!r} is not one of its {len(names)} "
                      "sequences; e.g. " + ", ".join(repr(n) for n in close))


def joint_parents(names: Sequence[str], source: str | Path) -> list[int]:
    """(J,) parent index of each joint (-1: the root): the corpus's joint set when `source`
    is a corpus folder, else the shipped joint set with these names in this order; a
    ConfigError when none has them."""
    source = Path(source)
    if source.is_dir():
        js = read_manifest(source)["joint_set"]
        if list(js["names"]) == list(names):
            return [int(p) for p in js["parents"]]
    for candidate in shipped_joint_sets():
        js = load_joint_set(candidate)
        if list(js.names) == list(names):
            return [int(p) for p in js.parents]
    raise ConfigError(f"{source}: the preview draws bones of a known joint set; no shipped "
                      f"joint set has the checkpoint's joints {list(names)}")


def keyframes(seq: EvalSequence, s_in: int) -> np.ndarray:
    """(T,) bool: the frames the model reads (global index a multiple of s_in)."""
    return (np.arange(len(seq)) + seq.frame_start) % int(s_in) == 0


def clip_views(seq: EvalSequence, pred_m: np.ndarray, names: Sequence[str],
               parents: Sequence[int], *, ground_truth: bool) -> list[ClipView]:
    """[the prediction, the ground truth (with `ground_truth`)] as ClipViews: the 2D in
    pixels (``image_size_px``), the 3D (T, J, 3) camera-frame metres.

    Parameters
    ----------
    seq : the sequence (``pose_2d`` normalised, ``image_size_px`` known)
    pred_m : float array (T, J, 3), metres, the prediction of every frame
    names, parents : the joint set
    ground_truth : add a view of ``seq.pose_3d``
    """
    if seq.image_size_px is None:
        raise ConfigError(f"{seq.name}: image size unknown: no 2D preview")
    width, height = seq.image_size_px
    pixels = denormalize_pixels(np.asarray(seq.pose_2d, np.float64), width, height)

    def view(joints_3d: np.ndarray, what: str) -> ClipView:
        return ClipView(seq.name, seq.subset or seq.subject, what, "", int(round(width)),
                        int(round(height)), float(seq.fps), pixels,
                        np.asarray(joints_3d, np.float64), list(names), list(parents))

    views = [view(pred_m, "prediction")]
    if ground_truth:
        views.append(view(seq.pose_3d, "ground truth"))
    return views


class PredictionPanels:
    """The panels of one frame: the 2D input in the image, the 3D prediction and (when
    given) the ground truth, at subplot `positions` of a `grid` (rows, cols);
    ``show(t)`` moves them to frame t.

    Parameters
    ----------
    fig : the Figure; views : ``clip_views``; key : (T,) bool, ``keyframes``
    grid : (rows, cols) of the figure's subplots; positions : 1 + len(views) subplot numbers
    """

    def __init__(self, fig: Figure, views: list[ClipView], key: np.ndarray,
                 grid: tuple[int, int], positions: Sequence[int]) -> None:
        self.key = key
        self.image = SkeletonArtists(fig.add_subplot(*grid, positions[0]), views[0], "image")
        self.spaces = [SkeletonArtists(fig.add_subplot(*grid, p, projection="3d"), v, "3d")
                       for p, v in zip(positions[1:], views, strict=True)]
        self.errors_mm = None
        if len(views) > 1:  # the MPJPE of each frame, in the ground truth's title
            p, g = (torch.as_tensor(v.joints_3d) for v in views)
            root = views[0].parents.index(-1)
            self.errors_mm = 1000 * mpjpe_per_pose(p, g, root).numpy()

    def show(self, t: int) -> None:
        self.image.show(t)
        seen = bool(self.key[t])
        for line in self.image.bone_lines + self.image.joint_marks:
            line.set_alpha(1.0 if seen else FADED)
        self.image.title.set_text(f"2D input, frame {t} (" + (
            "key-frame)" if seen else "not read)"))
        for k, space in enumerate(self.spaces):
            space.show(t)
            what = "3D prediction" if k == 0 else "ground truth"
            extra = f", MPJPE {self.errors_mm[t]:.0f} mm" if k == 1 else ""
            space.title.set_text(f"{what} (camera frame, m), frame {t}{extra}")


def _title(seq: EvalSequence, s_in: int) -> str:
    return (f"{seq.name}: 2D input (key-frames every s_in = {s_in} frames) and the "
            f"model's 3D, root-relative\n{len(seq)} frames at {seq.fps:g} Hz")


def write_prediction_preview(seq: EvalSequence, pred_m: np.ndarray, out: str | Path, *,
                             names: Sequence[str], parents: Sequence[int], s_in: int,
                             ground_truth: bool = False, frames: int | None = None,
                             dpi: int = 80) -> Path:
    """Write the preview of one predicted sequence (see the module docstring); returns
    its path. Raises PreviewError (suffix, no ffmpeg) or VizMissing (no matplotlib).

    Parameters
    ----------
    seq : EvalSequence, the input (``pose_2d`` normalised, ``image_size_px``)
    pred_m : float array (T, J, 3), metres, its prediction at every frame
    out : path ending .gif, .mp4 or .png
    names, parents : the joint set (``joint_parents``)
    s_in : int, the key-frame stride the prediction used
    ground_truth : draw ``seq.pose_3d`` as a third panel (corpus inputs)
    frames : frames shown (default ANIMATION_FRAMES, a PNG STILL_FRAMES)
    dpi : resolution of the frames
    """
    out = Path(out)
    check_output(out)
    views = clip_views(seq, pred_m, names, parents, ground_truth=ground_truth)
    key = keyframes(seq, s_in)
    panels_per_frame = 1 + len(views)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".png":
        picked = sample_frames(len(seq), frames or STILL_FRAMES)
        fig = new_figure("a prediction preview",
                         figsize=(3.8 * len(picked), 3.8 * panels_per_frame + 1))
        grid = (panels_per_frame, len(picked))
        for c, t in enumerate(picked.tolist()):  # one column per frame
            PredictionPanels(fig, views, key, grid,
                             [r * len(picked) + c + 1 for r in range(panels_per_frame)]).show(t)
        fig.suptitle(_title(seq, s_in), fontsize=10)
        side_legend(fig)
        fig.savefig(out, dpi=dpi)
        return out
    from matplotlib import animation

    picked = sample_frames(len(seq), frames or ANIMATION_FRAMES)
    fps = max(1.0, (len(picked) - 1) / (max(len(seq) - 1, 1) / seq.fps))  # real speed
    writer: animation.AbstractMovieWriter = (
        animation.FFMpegWriter(fps=fps) if out.suffix.lower() == ".mp4"
        else animation.PillowWriter(fps=fps))
    fig = new_figure("a prediction preview", figsize=(4.6 * panels_per_frame, 5.0))
    fig.subplots_adjust(left=0.05, right=0.97, top=0.82, bottom=0.14, wspace=0.25)
    panels = PredictionPanels(fig, views, key, (1, panels_per_frame),
                              range(1, panels_per_frame + 1))
    fig.suptitle(_title(seq, s_in), fontsize=10)
    side_legend(fig)
    with writer.saving(fig, str(out), dpi):
        for t in picked.tolist():
            panels.show(t)
            writer.grab_frame()
    return out


def chosen_sequence(seqs: Sequence[EvalSequence], out: str | Path, name: str | None,
                    where: str) -> int:
    """Check a preview request before predicting: `out`'s suffix (and ffmpeg, matplotlib)
    and the sequence `name` (``pick_sequence``); returns the sequence's index."""
    check_output(out)
    return pick_sequence(seqs, name, where)


def preview_prediction(seq: EvalSequence, pred_m: np.ndarray, out: str | Path, *,
                       names: Sequence[str], source: str | Path, s_in: int) -> Path:
    """``write_prediction_preview`` of a predicted sequence of `source` (a corpus folder:
    with the ground truth and the corpus's joint set; a keypoint file: the shipped joint
    set of `names`)."""
    return write_prediction_preview(seq, pred_m, out, names=names,
                                    parents=joint_parents(names, source), s_in=s_in,
                                    ground_truth=Path(source).is_dir())
