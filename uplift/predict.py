"""3D poses from 2D keypoints with a trained model, at every frame of every sequence.

Inputs:

- a 2D keypoint file in VideoPose3D's layout (``data_2d_h36m_cpn_ft_h36m_dbb.npz``,
  ``data_2d_custom_*.npz``): ``positions_2d`` = {subject: {action: [per-camera (T, J, 2)
  pixels]}} and ``metadata`` (``layout_name``, ``num_joints``, ``keypoints_symmetry``,
  for custom files ``video_metadata`` = {subject: {"w", "h"}}). The image size comes
  from ``--width`` / ``--height``, else ``video_metadata``, else the Human3.6M camera of
  that subject and camera number. The file is read with a restricted unpickler.
- a corpus folder (``manifest.json``): every clip of a split.

Each sequence is processed as in the test protocol (``uplift.evaluate``): windows centred
at every multiple of s_out, key-frames every `s_in` frames from the first frame (only
they are read), flip-averaged centre outputs, linear interpolation in between.

Output (``.npz``): ``positions_3d`` = {subject: {action: [per-camera (T, J, 3)]}}
root-relative camera-frame metres, as pickled dicts (open with ``allow_pickle=True``),
and ``metadata`` (``s_in``, joint names, source, ``filled_frames``).

Hostile or damaged keypoint files: a member larger than ``--max-array-mb`` decompressed
(read from the zip directory and the ``.npy`` header, before inflating; also an array the
pickle references many times) or a sequence of more than ``--max-frames`` frames is
refused, as are 0 frames, no sequences and every other structure than the one above (one
line naming the file and the key). Missing detections (NaN or infinite 2D) are filled by
default (``--missing fill``): each joint linearly in time between its nearest finite
frames (held at the ends), said in one ``uplift: warning:`` line naming the frames and
listed in ``metadata["filled_frames"]`` ({sequence: [frames]}); ``--missing error``
refuses them instead. A joint never seen in a sequence cannot be filled and is refused.
A 3D output that is NaN or infinite (2D far outside any image) is refused and nothing
is written.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap_pipeline.cameras import load_rig, normalize_pixels
from mocap_pipeline.errors import BadInput, ConfigError
from mocap_pipeline.files import write_atomic
from mocap_pipeline.loader import WindowSpec
from mocap_pipeline.shards import synthetic_notice
from mocap_pipeline.sources.amass import ReadLimits
from mocap_pipeline.sources.h36m import (
    check_frames,
    finite_frames,
    frame_spans,
    read_npz_object,
    real_array,
    subject_actions,
)

from .adaptive import AdaptiveSetting, adaptive_predictions, schedule_summary
from .evaluate import (
    EvalSequence,
    JointInfo,
    Post,
    corpus_sequences,
    full_rate_predictions,
    interpolate_frames,
)
from .model import UpliftUpsample
from .prediction_preview import chosen_sequence, preview_prediction


@functools.cache
def _h36m_sizes() -> dict[str, list[tuple[float, float]]]:
    """{subject: [(width, height) per camera, in the calibration's order]} of Human3.6M."""
    sizes: dict[str, list[tuple[float, float]]] = {}
    for c in load_rig("h36m").cameras:
        sizes.setdefault(c.name.split("/")[0], []).append((float(c.width), float(c.height)))
    return sizes


def export_cameras(path: Path, limits: ReadLimits = ReadLimits()) -> tuple[Path | None, dict]:
    """(the file, its ``cameras`` dict) of ``mocap-pipeline export --format videopose3d``
    beside the 2D file `path` (``data_2d_<name>_<det>.npz`` -> ``cameras_<name>.npz``, the
    longest such name), else (None, {})."""
    stem = path.stem.removeprefix("data_2d_")
    found = sorted((c for c in path.parent.glob("cameras_*.npz")
                    if stem.startswith(c.stem.removeprefix("cameras_") + "_")),
                   key=lambda c: len(c.stem))
    if not found:
        return None, {}
    cameras = read_npz_object(found[-1], "cameras", limits=limits)
    if not isinstance(cameras, dict):
        raise ConfigError(f"{found[-1]}: cameras is not a dict of subjects (an export of "
                          "mocap-pipeline holds cameras[subject][action][view]); move it "
                          "away or give --width and --height")
    return found[-1], cameras


def _size(width: Any, height: Any, where: str) -> tuple[float, float]:
    """(width, height) pixels, two finite numbers above 0, or a ConfigError naming
    `where`."""
    try:
        w, h = float(width), float(height)
    except (TypeError, ValueError):
        w = h = math.nan
    if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
        raise ConfigError(f"{where}: image size {width!r} x {height!r} is not two finite "
                          "numbers of pixels above 0; give --width and --height")
    return w, h


def _image_size(subject: str, action: str, camera: int, meta: dict, cameras: tuple,
                width: float | None, height: float | None, where: str
                ) -> tuple[float, float]:
    """(width, height) pixels of a view: --width / --height, else the export's cameras
    file (`cameras`: its path and dict), else the 2D file's ``video_metadata``, else the
    Human3.6M camera."""
    if width is not None or height is not None:
        return _size(width, height, "--width / --height")
    file, cams = cameras
    actions = cams.get(subject)
    views = actions.get(action) if isinstance(actions, dict) else None
    views = views if isinstance(views, list | tuple) else []
    if camera < len(views) and isinstance(views[camera], dict) and \
            {"res_w", "res_h"} <= set(views[camera]):
        return _size(views[camera]["res_w"], views[camera]["res_h"],
                     f"{file}: cameras {subject}/{action} camera {camera} res_w, res_h")
    video = meta.get("video_metadata", {})
    if not isinstance(video, dict):
        raise ConfigError(f"{where}: key metadata: video_metadata is a "
                          f"{type(video).__name__}, not a dict {{subject: {{w, h}}}}")
    if isinstance(video.get(subject), dict) and {"w", "h"} <= set(video[subject]):
        return _size(video[subject]["w"], video[subject]["h"],
                     f"{where}: metadata video_metadata {subject} w, h")
    h36m = _h36m_sizes().get(subject, [])
    if camera < len(h36m):
        return h36m[camera]
    raise ConfigError(f"{where}: image size of {subject} camera {camera} unknown: give "
                      "--width and --height (pixels)")


@dataclass
class KeypointFile:
    """The sequences of a 2D keypoint file, {subject: {action: [per-camera
    EvalSequence]}}, and the frames of each whose 2D was missing (NaN or infinite) and
    filled (``fill_missing``): {sequence name: (K,) int frame indices}."""

    sequences: dict[str, dict[str, list[EvalSequence]]]
    filled: dict[str, np.ndarray] = field(default_factory=dict)


#: what predict does with NaN / infinite 2D in a keypoint file (``--missing``)
MISSING = ("fill", "error")


def fill_missing(view: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(`view` with every NaN / infinite joint position filled in, the (K,) frames that had
    one). A joint's missing frames are interpolated linearly in time between its nearest
    finite frames and held at the ends (``interpolate_frames``, the formula that fills
    the frames between key-frames); a joint without one finite frame is a BadInput naming
    `where`: nothing to fill it from.

    Parameters
    ----------
    view : array (T, J, 2), pixels
    where : the file and sequence, for the message
    """
    bad = ~np.isfinite(view).all(axis=-1)                              # (T, J)
    if not bad.any():
        return view, np.zeros(0, dtype=np.int64)
    empty = np.flatnonzero(bad.all(axis=0))
    if len(empty):
        raise BadInput(f"{where}: joint {int(empty[0])} is NaN or infinite in all "
                       f"{len(view)} frames: nothing to fill it from; drop the sequence or "
                       "fix its detections")
    out = view.copy()
    for j in np.flatnonzero(bad.any(axis=0)):
        known = np.flatnonzero(~bad[:, j])
        out[bad[:, j], j] = interpolate_frames(known, view[known, j], len(view))[bad[:, j]]
    return out, np.flatnonzero(bad.any(axis=1))


def _metadata(path: Path, num_joints: int, limits: ReadLimits) -> dict:
    """The 2D file's ``metadata`` ({} without one), checked: a dict whose layout and
    joint count fit the model."""
    meta = read_npz_object(path, "metadata", limits=limits, default={})
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: key metadata is a {type(meta).__name__}, not a dict "
                          "(layout_name, num_joints, ...)")
    layout, joints = meta.get("layout_name"), meta.get("num_joints", num_joints)
    if not isinstance(joints, int | np.integer) or isinstance(joints, bool):
        raise ConfigError(f"{path}: key metadata: num_joints is {joints!r}, not an integer")
    if layout not in (None, "h36m", "custom") or int(joints) != num_joints:
        raise ConfigError(f"{path}: 2D joints in layout {layout!r} with "
                          f"{meta.get('num_joints')} joints; the model takes {num_joints} "
                          "joints in its training order (h36m17 for ours)")
    return meta


def _views(value: Any, where: str) -> list:
    """The per-camera arrays of one action of ``positions_2d`` (a list of them)."""
    if isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 1:
        value = list(value)
    if not isinstance(value, list | tuple | np.ndarray) or isinstance(value, np.ndarray) \
            and value.ndim != 4:
        raise ConfigError(f"{where} is a {type(value).__name__}; expected a list of "
                          "per-camera (T, J, 2) pixel arrays")
    if not len(value):
        raise ConfigError(f"{where} is an empty list; expected one (T, J, 2) array per "
                          "camera")
    return list(value)


def _pixels(view: Any, where: str, num_joints: int, limits: ReadLimits) -> np.ndarray:
    """One camera's (T, J, 2) float64 pixels (a third channel, a detector's score,
    dropped); ConfigError / BadInput naming `where` for another shape, 0 or too many
    frames."""
    if isinstance(view, np.ndarray) and view.ndim:
        check_frames(view, where, limits)  # before a float64 copy of it
    view = real_array(view, where, f"(T, {num_joints}, 2) pixels")
    if view.ndim != 3 or view.shape[1] != num_joints or view.shape[2] < 2:
        raise ConfigError(f"{where} has shape {view.shape}; expected (T, {num_joints}, 2)")
    return check_frames(view[..., :2], where, limits)


def keypoint_file_sequences(path: str | Path, num_joints: int, width: float | None = None,
                            height: float | None = None, *, missing: str = "fill",
                            limits: ReadLimits = ReadLimits()) -> KeypointFile:
    """The sequences of a VideoPose3D 2D keypoint file, 2D normalised
    (``X / w * 2 - [1, h / w]``), no 3D (zeros). Another structure, a sequence of 0 or
    more than ``limits.max_frames`` frames, or a member larger than
    ``limits.max_array_bytes`` is a one-line error naming the file and the key.

    Parameters
    ----------
    path : str or Path, the ``.npz`` (``positions_2d``, optional ``metadata``)
    num_joints : int, joints J the model takes (the file must hold (T, J, 2) arrays)
    width, height : image size in pixels for every sequence, or None: each view's size
        from the export's ``cameras_<name>.npz`` beside the file, else the file's
        ``video_metadata``, else the Human3.6M camera of that subject and camera number
    missing : NaN / infinite 2D: "fill" (``fill_missing``; the frames are returned in
        ``KeypointFile.filled``) or "error" (a BadInput naming the sequence and frames)
    limits : ReadLimits, what the file may hold (checked before decompressing)
    """
    path = Path(path)
    if missing not in MISSING:
        raise ConfigError(f"missing: one of {', '.join(MISSING)}, got {missing!r}")
    data = read_npz_object(path, "positions_2d", limits=limits)
    meta = _metadata(path, num_joints, limits)
    cameras = export_cameras(path, limits) if width is None and height is None else \
        (None, {})
    out = KeypointFile({})
    for subject, action, value in subject_actions(data, path, "positions_2d"):
        seqs = []
        for ci, view in enumerate(_views(value, f"{path}: positions_2d {subject}/{action}")):
            where = f"{path}: positions_2d {subject}/{action} camera {ci}"
            view = _pixels(view, where, num_joints, limits)
            name = f"{subject}/{action}#{ci}"
            if missing == "error":
                finite_frames(view, where, "fill them, or run with --missing fill")
            else:
                view, filled = fill_missing(view, where)
                if len(filled):
                    out.filled[name] = filled
            w, h = _image_size(subject, action, ci, meta, cameras, width, height, str(path))
            p2d = normalize_pixels(view, w, h).astype(np.float32)
            seqs.append(EvalSequence(p2d, np.zeros(p2d.shape[:2] + (3,), np.float32),
                                     name=name, subject=subject, sequence=action,
                                     image_size_px=(w, h)))
        out.sequences.setdefault(subject, {})[action] = seqs
    return out


def root_relative(poses: np.ndarray, root: int) -> np.ndarray:
    """(T, J, 3) float32 poses with the root joint subtracted from every joint: the model
    is trained to put its root at zero (the authors' loss) but never exactly does, and
    the output is labelled root-relative.

    Parameters
    ----------
    poses : array (T, J, 3), m, camera frame
    root : int, index of the root joint
    """
    poses = np.asarray(poses, dtype=np.float64)
    return (poses - poses[:, root:root + 1]).astype(np.float32)


def predict_file(model: UpliftUpsample, source: str | Path, output: str | Path,
                 spec: WindowSpec, s_in: int, joints: JointInfo, split: str = "test",
                 flip_average: bool = True, width: float | None = None,
                 height: float | None = None, batch_size: int = 512,
                 device: str | torch.device = "cpu", *, preview: str | Path | None = None,
                 preview_sequence: str | None = None, missing: str = "fill",
                 limits: ReadLimits = ReadLimits(),
                 warn: Callable[[str], None] | None = None,
                 adaptive: AdaptiveSetting | None = None, post: Post | None = None,
                 refinement: str | None = None) -> dict[str, Any]:
    """Predict every sequence of a keypoint file or corpus folder `source`; write
    `output` (.npz); returns a summary (sequences, frames, ``filled_frames`` and
    ``filled_sequences``: the 2D frames filled in (``missing`` "fill"), and ``preview``:
    the path of the `preview` of sequence `preview_sequence` when asked,
    ``uplift.prediction_preview``). The frames filled are listed in the output's
    ``metadata["filled_frames"]`` ({sequence name: [frame, ...]}); a NaN / infinite 3D
    output is a BadInput naming the sequence and frames, and nothing is written.

    Parameters
    ----------
    missing, limits : as for ``keypoint_file_sequences`` (a keypoint file)
    warn : called with one line (``filled_warning``) when 2D was filled in
    adaptive : with it the key-frames follow the adaptive input stride
        (``uplift.adaptive``; `s_in` unused): the metadata's ``adaptive`` holds the
        setting, the share of 2D poses read and each sequence's stride timeline
    post : a hook on the centre predictions (``uplift.refine.job_refinement``), described
        by `refinement` in the file's metadata
    """
    source = Path(source)
    if source.is_dir():
        seqs, _ = corpus_sequences(source, split)
        keypoints = KeypointFile({})
        for s in seqs:
            keypoints.sequences.setdefault(s.subject, {}).setdefault(s.sequence, []).append(s)
    else:
        keypoints = keypoint_file_sequences(source, model.cfg.num_joints, width, height,
                                            missing=missing, limits=limits)
    grouped = keypoints.sequences
    flat = [s for acts in grouped.values() for views in acts.values() for s in views]
    if not flat:
        why = f"split {split!r} holds no clips" if source.is_dir() else "the file holds none"
        raise BadInput(f"{source}: no sequences to predict ({why})")
    shown = None if preview is None else chosen_sequence(flat, preview, preview_sequence,
                                                         str(source))
    extra: dict[str, Any] = {}
    if adaptive is None:
        preds = full_rate_predictions(model, flat, spec, s_in, joints.flip_perm, flip_average,
                                      None, batch_size, device, post=post)
    else:
        got = adaptive_predictions(model, flat, spec, adaptive, joints,
                                   flip_average=flip_average, batch_size=batch_size,
                                   device=device, post=post)
        preds, s_in = got.predictions, adaptive.long_stride
        extra["adaptive"] = {**adaptive.to_dict(), "share_read_pct": 100 * got.share_read,
                             "sequences": schedule_summary([s.name for s in flat],
                                                           got.schedules)}
    _check_outputs(flat, preds, source)
    it = iter(root_relative(p, joints.root) for p in preds)
    positions = {subject: {action: [next(it) for _ in views]
                           for action, views in acts.items()}
                 for subject, acts in grouped.items()}
    meta = {"s_in": int(s_in), "out_stride": spec.out_stride, "frames": spec.frames,
            "joint_names": list(joints.names), "units": "metres, root-relative, camera frame",
            "source": str(source), "clip_ids": [s.name for s in flat],
            "filled_frames": {k: v.tolist() for k, v in keypoints.filled.items()}, **extra}
    if refinement:
        meta["refinement"] = refinement
    notice = synthetic_notice(source) if source.is_dir() else None
    if notice:
        meta["notice"] = notice
    output = Path(output)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, positions_3d=np.array(positions, dtype=object),
                                metadata=np.array(meta, dtype=object))

    write_atomic(output, write)
    if keypoints.filled and warn is not None:
        warn(filled_warning(source, output, keypoints.filled))
    summary = {"sequences": len(flat), "frames": int(sum(len(s) for s in flat)),
               "filled_frames": int(sum(len(v) for v in keypoints.filled.values())),
               "filled_sequences": len(keypoints.filled), "output": str(output)}
    if adaptive is not None:
        summary["adaptive"] = adaptive.label
        summary["share_read_pct"] = round(extra["adaptive"]["share_read_pct"], 2)
    if shown is not None:
        summary["preview_sequence"] = flat[shown].name
        summary["preview"] = str(preview_prediction(flat[shown], preds[shown], preview,
                                                    names=joints.names, source=source,
                                                    s_in=s_in))
    return summary


def _check_outputs(seqs: list[EvalSequence], preds: list[np.ndarray], source: Path) -> None:
    """BadInput naming the first sequence and its frames when a prediction is NaN or
    infinite (finite weights and 2D, but 2D far outside any image)."""
    bad = [(s, np.flatnonzero(~np.isfinite(p).reshape(len(p), -1).all(axis=1)))
           for s, p in zip(seqs, preds, strict=True)]
    bad = [(s, frames) for s, frames in bad if len(frames)]
    if bad:
        s, frames = bad[0]
        raise BadInput(f"{source}: the model's 3D is NaN or infinite in {len(bad)} "
                       f"sequence(s), e.g. {s.name} frames {frame_spans(frames)}: its 2D is "
                       "far outside the image (check the pixel units and --width / "
                       "--height); nothing written")


def filled_warning(source: str | Path, output: str | Path, filled: dict[str, np.ndarray]
                   ) -> str:
    """The one line predict says when it filled missing 2D (``KeypointFile.filled``)."""
    shown = "; ".join(f"{name} frames {frame_spans(f)}" for name, f in
                      list(filled.items())[:3]) + ("; ..." if len(filled) > 3 else "")
    total = sum(len(f) for f in filled.values())
    return (f"{source}: 2D NaN or infinite in {total} frames of {len(filled)} sequence(s) "
            f"({shown}), filled by linear interpolation in time per joint, so their 3D is "
            f"a guess: the frames are in {output}'s metadata['filled_frames'] (--missing "
            "error refuses such input)")
