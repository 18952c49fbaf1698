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
and ``metadata`` (``s_in``, joint names, source).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap_pipeline.cameras import load_rig, normalize_pixels
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import write_atomic
from mocap_pipeline.loader import WindowSpec
from mocap_pipeline.shards import synthetic_notice
from mocap_pipeline.sources.h36m import read_npz_object

from .adaptive import AdaptiveSetting, adaptive_predictions, schedule_summary
from .evaluate import EvalSequence, JointInfo, Post, corpus_sequences, full_rate_predictions
from .model import UpliftUpsample
from .prediction_preview import chosen_sequence, preview_prediction


@functools.cache
def _h36m_sizes() -> dict[str, list[tuple[float, float]]]:
    """{subject: [(width, height) per camera, in the calibration's order]} of Human3.6M."""
    sizes: dict[str, list[tuple[float, float]]] = {}
    for c in load_rig("h36m").cameras:
        sizes.setdefault(c.name.split("/")[0], []).append((float(c.width), float(c.height)))
    return sizes


def export_cameras(path: Path) -> tuple[Path | None, dict]:
    """(the file, its ``cameras`` dict) of ``mocap-pipeline export --format videopose3d``
    beside the 2D file `path` (``data_2d_<name>_<det>.npz`` -> ``cameras_<name>.npz``, the
    longest such name), else (None, {})."""
    stem = path.stem.removeprefix("data_2d_")
    found = sorted((c for c in path.parent.glob("cameras_*.npz")
                    if stem.startswith(c.stem.removeprefix("cameras_") + "_")),
                   key=lambda c: len(c.stem))
    if not found:
        return None, {}
    cameras = read_npz_object(found[-1], "cameras")
    if not isinstance(cameras, dict):
        raise ConfigError(f"{found[-1]}: cameras is not a dict of subjects (an export of "
                          "mocap-pipeline holds cameras[subject][action][view]); move it "
                          "away or give --width and --height")
    return found[-1], cameras


def _image_size(subject: str, action: str, camera: int, meta: dict, cameras: dict,
                width: float | None, height: float | None, where: str
                ) -> tuple[float, float]:
    """(width, height) pixels of a view: --width / --height, else the export's cameras
    file, else the 2D file's ``video_metadata``, else the Human3.6M camera."""
    if width and height:
        return float(width), float(height)
    views = (cameras.get(subject) or {}).get(action) or []
    if camera < len(views) and isinstance(views[camera], dict) and \
            {"res_w", "res_h"} <= set(views[camera]):
        return float(views[camera]["res_w"]), float(views[camera]["res_h"])
    video = (meta.get("video_metadata") or {}).get(subject) if isinstance(meta, dict) else None
    if isinstance(video, dict) and "w" in video and "h" in video:
        return float(video["w"]), float(video["h"])
    cams = _h36m_sizes().get(subject, [])
    if camera < len(cams):
        return cams[camera]
    raise ConfigError(f"{where}: image size of {subject} camera {camera} unknown: give "
                      "--width and --height (pixels)")


def keypoint_file_sequences(path: str | Path, num_joints: int, width: float | None = None,
                            height: float | None = None
                            ) -> dict[str, dict[str, list[EvalSequence]]]:
    """{subject: {action: [per-camera EvalSequence]}} of a VideoPose3D 2D keypoint file,
    2D normalised (``X / w * 2 - [1, h / w]``), no 3D (zeros).

    Parameters
    ----------
    path : str or Path, the ``.npz`` (``positions_2d``, optional ``metadata``)
    num_joints : int, joints J the model takes (the file must hold (T, J, 2) arrays)
    width, height : image size in pixels for every sequence, or None: each view's size
        from the export's ``cameras_<name>.npz`` beside the file, else the file's
        ``video_metadata``, else the Human3.6M camera of that subject and camera number
    """
    path = Path(path)
    data = read_npz_object(path, "positions_2d")
    _, cameras = export_cameras(path) if not (width and height) else (None, {})
    try:
        meta = read_npz_object(path, "metadata")
    except Exception:  # optional
        meta = {}
    meta = meta if isinstance(meta, dict) else {}
    layout = meta.get("layout_name")
    if layout not in (None, "h36m", "custom") or int(meta.get("num_joints", num_joints)) \
            != num_joints:
        raise ConfigError(f"{path}: 2D joints in layout {layout!r} with "
                          f"{meta.get('num_joints')} joints; the model takes {num_joints} "
                          "joints in its training order (h36m17 for ours)")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: positions_2d is not a dict of subjects")
    out: dict[str, dict[str, list[EvalSequence]]] = {}
    for subject, actions in data.items():
        for action, views in actions.items():
            seqs = []
            for ci, view in enumerate(views):
                try:
                    view = np.asarray(view, dtype=np.float64)[..., :2]
                except (TypeError, ValueError):  # not numbers, or ragged lists
                    raise ConfigError(f"{path}: positions_2d {subject}/{action} camera {ci} "
                                      "is not an array of numbers; expected (T, "
                                      f"{num_joints}, 2) pixels") from None
                if view.ndim != 3 or view.shape[1] != num_joints:
                    raise ConfigError(f"{path}: {subject}/{action} camera {ci} has shape "
                                      f"{view.shape}; expected (T, {num_joints}, 2)")
                w, h = _image_size(str(subject), str(action), ci, meta, cameras, width,
                                   height, str(path))
                p2d = normalize_pixels(view, w, h).astype(np.float32)
                seqs.append(EvalSequence(p2d, np.zeros(p2d.shape[:2] + (3,), np.float32),
                                         name=f"{subject}/{action}#{ci}",
                                         subject=str(subject), sequence=str(action),
                                         image_size_px=(w, h)))
            out.setdefault(str(subject), {})[str(action)] = seqs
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
                 preview_sequence: str | None = None,
                 adaptive: AdaptiveSetting | None = None, post: Post | None = None,
                 refinement: str | None = None) -> dict[str, Any]:
    """Predict every sequence of a keypoint file or corpus folder `source`; write
    `output` (.npz); returns a summary (sequences, frames, and ``preview``: the path of
    the `preview` of sequence `preview_sequence` when asked, ``uplift.prediction_preview``).
    With `adaptive` the key-frames follow the adaptive input stride (``uplift.adaptive``;
    `s_in` unused): the metadata's ``adaptive`` holds the setting, the share of 2D poses
    read and each sequence's stride timeline. post: a hook on the centre predictions
    (``uplift.refine.job_refinement``), described by `refinement` in the file's metadata."""
    source = Path(source)
    if source.is_dir():
        seqs, _ = corpus_sequences(source, split)
        grouped: dict[str, dict[str, list[EvalSequence]]] = {}
        for s in seqs:
            grouped.setdefault(s.subject, {}).setdefault(s.sequence, []).append(s)
    else:
        grouped = keypoint_file_sequences(source, model.cfg.num_joints, width, height)
    flat = [s for acts in grouped.values() for views in acts.values() for s in views]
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
    it = iter(root_relative(p, joints.root) for p in preds)
    positions = {subject: {action: [next(it) for _ in views]
                           for action, views in acts.items()}
                 for subject, acts in grouped.items()}
    meta = {"s_in": int(s_in), "out_stride": spec.out_stride, "frames": spec.frames,
            "joint_names": list(joints.names), "units": "metres, root-relative, camera frame",
            "source": str(source), "clip_ids": [s.name for s in flat], **extra}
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
    summary = {"sequences": len(flat), "frames": int(sum(len(s) for s in flat)),
               "output": str(output)}
    if adaptive is not None:
        summary["adaptive"] = adaptive.label
        summary["share_read_pct"] = round(extra["adaptive"]["share_read_pct"], 2)
    if shown is not None:
        summary["preview_sequence"] = flat[shown].name
        summary["preview"] = str(preview_prediction(flat[shown], preds[shown], preview,
                                                    names=joints.names, source=source,
                                                    s_in=s_in))
    return summary
