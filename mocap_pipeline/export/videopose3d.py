"""The VideoPose3D layout (``data_3d_<name>.npz``, ``data_2d_<name>_<det>.npz``), plus the
per-view cameras those files need and do not hold (``cameras_<name>.npz``).

- ``positions_3d[subject][action]``: (T, J, 3) float32, metres, the take's source world
  (z-up; see ``takes``), as VideoPose3D's prepared Human3.6M file holds world joints; with
  ``h36m32`` (T, 32, 3) in that file's 32-joint order, which VideoPose3D's
  ``Human36mDataset`` and the uplifting authors' Human3.6M loader require (they select the
  17 joints by those rows; both also use fixed Human3.6M cameras per subject, right only
  for a corpus made from Human3.6M itself).
- ``positions_2d[subject][action]``: a list, one (T, J, 2) float32 pixel array per camera
  (view), with lens distortion; ``metadata``: ``layout_name`` (``h36m`` for the h36m17
  joint order), ``num_joints``, ``keypoints_symmetry`` ([left joints], [right joints]),
  plus ``joint_names``, ``joint_parents``, ``fps`` and ``video_metadata`` ({subject:
  {"w", "h"}} pixels, VideoPose3D's ``CustomDataset``: the size of the subject's first
  view).
- ``cameras[subject][action]``: a list, per view, of dicts: ``R`` (3, 3), ``t`` (3,)
  metres, source world to camera (``X_cam = R X + t``); VideoPose3D's ``orientation``
  (w, x, y, z quaternion, camera to world) and ``translation`` (camera centre, metres), so
  that its ``world_to_camera(X, R=orientation, t=translation)`` gives the same camera
  frame; ``res_w``, ``res_h``, ``fx``, ``fy``, ``cx``, ``cy`` (pixels), ``k`` (3),
  ``p`` (2), ``distortion_model``; ``intrinsic`` (9,): VideoPose3D's normalised vector
  (f / w * 2, c / w * 2 - [1, h / w], k, p); ``name``, ``clip_id``, ``split``.
  ``splits``: {split: [subjects]}.
The three hold pickled objects (``np.load(path, allow_pickle=True)[key].item()``), as the
layout demands; ``sources.h36m`` reads them back with its restricted unpickler.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..cameras import normalize_pixels
from ..errors import ConfigError
from ..files import npz_bytes, write_bytes
from ..rotations import matrix_to_quat
from ..sources.h36m import KEPT_JOINTS
from .corpus_arrays import CorpusArrays
from .takes import Take, group_takes, source_extrinsics, take_world

#: the VideoPose3D name of the joint order our ``h36m17`` set has
LAYOUT_NAMES = {"h36m17": "h36m"}


def write_videopose3d(arrays: CorpusArrays, out: Path, name: str,
                      h36m32: bool = False) -> list[Path]:
    """Write the three files into `out` (atomically each); returns their paths.

    h36m32: 3D in Human3.6M's 32-joint layout (``to_h36m32``), as VideoPose3D's
    ``Human36mDataset`` and the uplifting authors' loader index it.
    """
    if h36m32 and arrays.joint_set["name"] != "h36m17":
        raise ConfigError(f"{arrays.folder}: --h36m32 needs the h36m17 joint set, the corpus "
                          f"has {arrays.joint_set['name']!r}; export without --h36m32")
    takes = group_takes(arrays)
    positions_3d: dict[str, dict[str, np.ndarray]] = {}
    positions_2d: dict[str, dict[str, list[np.ndarray]]] = {}
    cameras: dict[str, dict[str, list[dict[str, Any]]]] = {}
    splits: dict[str, list[str]] = {}
    for take in takes:
        world = take_world(arrays, take)
        positions_3d.setdefault(take.subject, {})[take.action] = \
            to_h36m32(world) if h36m32 else world
        positions_2d.setdefault(take.subject, {})[take.action] = [
            arrays.clip_frames("joints_2d", int(v)).copy() for v in take.views]
        cameras.setdefault(take.subject, {})[take.action] = _take_cameras(arrays, take)
        members = splits.setdefault(take.split, [])
        if take.subject not in members:
            members.append(take.subject)
    det = "det" if arrays.detected_2d else "gt"
    files = {
        out / f"data_3d_{name}.npz": {"positions_3d": positions_3d},
        out / f"data_2d_{name}_{det}.npz": {
            "positions_2d": positions_2d,
            "metadata": metadata(arrays) | {"video_metadata": video_metadata(cameras)}},
        out / f"cameras_{name}.npz": {"cameras": cameras, "splits": splits},
    }
    for path, content in files.items():
        write_bytes(path, object_npz(content))
    return list(files)


def to_h36m32(joints: np.ndarray) -> np.ndarray:
    """(T, 17, 3) h36m17 joints -> (T, 32, 3) float32 in the Human3.6M release's 32-joint
    order: the 17 at rows ``KEPT_JOINTS``, NaN in the 15 rows every reader drops at once
    (feet, toes, hands and duplicates: not measured here)."""
    full = np.full((len(joints), 32, 3), np.nan, dtype=np.float32)
    full[:, KEPT_JOINTS] = joints
    return full


def metadata(arrays: CorpusArrays) -> dict[str, Any]:
    """The 2D file's ``metadata``: what VideoPose3D-style readers use, and our names."""
    js = arrays.joint_set
    fps = sorted({float(f) for f in arrays.columns["fps"]})
    return {"layout_name": LAYOUT_NAMES.get(js["name"], js["name"]),
            "num_joints": len(js["names"]),
            "keypoints_symmetry": [list(js["flip_left"]), list(js["flip_right"])],
            "joint_names": list(js["names"]), "joint_parents": list(js["parents"]),
            "fps": fps[0] if len(fps) == 1 else fps}


def video_metadata(cameras: dict[str, dict[str, list[dict[str, Any]]]]
                   ) -> dict[str, dict[str, int]]:
    """``{subject: {"w": width, "h": height}}`` pixels, what VideoPose3D's
    ``CustomDataset`` reads (one image size per subject: that of the subject's first view;
    the size of every view is in ``cameras_<name>.npz``, which ``uplift predict`` reads).

    Parameters
    ----------
    cameras : the ``cameras`` dict of the export (``camera_entry`` per view)
    """
    out = {}
    for subject, actions in cameras.items():
        first = next(view for views in actions.values() for view in views)
        out[subject] = {"w": int(first["res_w"]), "h": int(first["res_h"])}
    return out


def _take_cameras(arrays: CorpusArrays, take: Take) -> list[dict[str, Any]]:
    return [camera_entry(arrays, int(v)) for v in take.views]


def camera_entry(arrays: CorpusArrays, clip: int) -> dict[str, Any]:
    """One view's camera (see the module docstring): plain floats, ints, str, arrays."""
    c = arrays.columns
    rotation, translation = source_extrinsics(arrays, clip)
    w, h = int(c["camera_width"][clip]), int(c["camera_height"][clip])
    f = np.array([c["camera_fx"][clip], c["camera_fy"][clip]], dtype=np.float64)
    centre = np.array([c["camera_cx"][clip], c["camera_cy"][clip]], dtype=np.float64)
    k = np.asarray(c["camera_k"][clip], dtype=np.float64)
    p = np.asarray(c["camera_p"][clip], dtype=np.float64)
    normalised = np.concatenate([f / w * 2, normalize_pixels(centre, w, h), k, p])
    return {
        "name": str(c["camera_name"][clip]), "clip_id": str(c["clip_id"][clip]),
        "split": str(c["split"][clip]), "res_w": w, "res_h": h,
        "fx": float(f[0]), "fy": float(f[1]), "cx": float(centre[0]), "cy": float(centre[1]),
        "k": k, "p": p, "distortion_model": str(c["camera_distortion_model"][clip]),
        "R": rotation, "t": translation,
        "orientation": matrix_to_quat(rotation.T).astype(np.float32),
        "translation": (-rotation.T @ translation).astype(np.float32),
        "intrinsic": normalised.astype(np.float32),
    }


def object_npz(content: dict[str, Any]) -> bytes:
    """The compressed ``.npz`` of each value as a 0-d object array (a pickled dict), as
    ``np.savez_compressed`` writes it but with fixed member dates: the same export gives
    the same bytes."""
    def boxed(value: Any) -> np.ndarray:
        box = np.empty((), dtype=object)
        box[()] = value
        return box

    return npz_bytes({k: boxed(v) for k, v in content.items()}, compress=True,
                     allow_pickle=True)


README = """\
# VideoPose3D layout export of {corpus}

Made by `mocap-pipeline export --format videopose3d` (split: {split}). {notice}

- `data_3d_{name}.npz`: `positions_3d[subject][action]` (T, {joints3d}, 3) float32, metres,
  world frame of the take (z up), joints {order3d}.
- `data_2d_{name}_{det}.npz`: `positions_2d[subject][action][camera]` (T, {joints}, 2)
  float32, pixels (u right, v down, lens distortion applied); `metadata` (`layout_name`,
  `num_joints`, `keypoints_symmetry` = [left joints, right joints], `joint_names`,
  `joint_parents`, `fps`, `video_metadata` = {{subject: {{"w", "h"}}}} pixels: the size of
  the subject's first view). `{det}`: {det_text}.
- `cameras_{name}.npz`: `cameras[subject][action][camera]`, a dict per camera: `R` (3, 3)
  and `t` (3,) metres with `X_cam = R @ X_world + t` (camera frame x right, y down, z
  forward); `orientation` (w, x, y, z, camera to world) and `translation` (camera centre,
  metres) as VideoPose3D's `world_to_camera(X, R=orientation, t=translation)` takes them;
  `res_w`, `res_h`, `fx`, `fy`, `cx`, `cy` (pixels), `k` (3), `p` (2),
  `distortion_model` (`h36m`: tan = p1 x + p2 y, x' = x (radial + tan) + p1 r2, as the
  Human3.6M calibration; `opencv`: Brown-Conrady), `intrinsic` (VideoPose3D's normalised
  9-vector), `name`, `clip_id`, `split`. `splits`: {{split: [subjects]}}.

Every view of a corpus clip is one camera of its action: the cameras differ per action
(virtual cameras sampled per view), so read them from `cameras_{name}.npz`, not from a
table of fixed cameras per subject. Subjects: {subjects}. Actions: the sequence, with
` <start>-<stop>` (frames) appended when the sequence was cut into several clips.

Which VideoPose3D code reads what:

- `common/custom_dataset.py` `CustomDataset(path)` opens the 2D file (it reads
  `metadata["video_metadata"]` and gives every subject one dummy Human3.6M camera of that
  size). Its `run.py -d custom` path then wants `positions_2d[video]["custom"]` = [one
  (T, J, 2) array]: to run VideoPose3D's inference on a view, re-key a copy of the file
  that way (one `video` per subject, action and view).
- `common/h36m_dataset.py` `Human36mDataset(path)` opens the 3D file exported with
  `--h36m32` (it selects 17 of 32 joints by row). It attaches Human3.6M's fixed cameras to
  subjects `S1` .. `S11` and projects every action through them; our views come from
  virtual cameras that differ per action. To train on this export, give each action its
  own cameras from `cameras_{name}.npz` (`orientation`, `translation`, `res_w`, `res_h`,
  `intrinsic`: the keys VideoPose3D's camera dicts use) in place of the per-subject
  table, and pair `positions_2d[subject][action][i]` with `cameras[subject][action][i]`.
- `uplift predict --input data_2d_{name}_{det}.npz` (this project) reads the image size of
  every view from `cameras_{name}.npz` beside it.

```python
import numpy as np
pos3d = np.load("data_3d_{name}.npz", allow_pickle=True)["positions_3d"].item()
pos2d = np.load("data_2d_{name}_{det}.npz", allow_pickle=True)["positions_2d"].item()
cams = np.load("cameras_{name}.npz", allow_pickle=True)["cameras"].item()
subject = next(iter(pos3d)); action = next(iter(pos3d[subject]))
cam = cams[subject][action][0]
x_cam = pos3d[subject][action] @ cam["R"].T + cam["t"]      # (T, J, 3) camera frame, m
```
"""


def readme(arrays: CorpusArrays, name: str, split: str, h36m32: bool = False) -> str:
    """The README.md written beside the files."""
    det = "det" if arrays.detected_2d else "gt"
    subsets = len(set(arrays.columns["subset"].tolist()))
    joints = len(arrays.joint_set["names"])
    return README.format(
        corpus=arrays.folder.name, split=split, name=name, det=det,
        joints=joints, joints3d=32 if h36m32 else joints,
        order3d=("in Human3.6M's 32-joint order (`metadata[\"joint_names\"]` at rows "
                 f"{KEPT_JOINTS}, NaN in the others)" if h36m32 else
                 "in the order `metadata[\"joint_names\"]`"),
        notice=arrays.manifest.get("notice", ""),
        det_text=("the corpus's 2D joints are detections" if det == "det" else
                  "the corpus's 2D joints are projections of its 3D joints (or annotations)"),
        subjects=("`<subset>/<subject>` (the corpus holds several subsets)" if subsets > 1
                  else "the corpus's subject names"))
