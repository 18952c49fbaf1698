"""Plain NumPy export: one ``<split>.npz`` per split, no pickles, no dependency to read.

Arrays of ``<split>.npz`` (C clips, F frames in all, J joints):
- ``joints_2d`` (F, J, 2) float32 pixels (lens distortion applied); ``joints_3d_camera``
  (F, J, 3) float32 metres, camera frame (x right, y down, z forward);
  ``clip_offsets`` (C + 1,) int64: clip i is frames ``clip_offsets[i]:clip_offsets[i + 1]``.
- per clip (C,): ``clip_id``, ``relpath``, ``subset``, ``subject``, ``sequence``,
  ``camera_name``, ``distortion_model`` (unicode strings), ``fps`` float64 Hz,
  ``frame_range`` (C, 2) int64 [start, stop) in the resampled source sequence.
- cameras per clip (one view each): ``image_size`` (C, 2) int32 (width, height) px,
  ``intrinsics`` (C, 3, 3) float64 K in pixels, ``radial`` (C, 3) k1 k2 k3, ``tangential``
  (C, 2) p1 p2, ``R`` (C, 3, 3) and ``t`` (C, 3) metres, rig world to camera
  (``X_cam = R X_rig + t``), ``placement_yaw_rad`` (C,) and ``placement_offset_m``
  (C, 3): the source motion ``X`` stands at ``X_rig = Rz(yaw) X + offset``.
- joint set: ``joint_names`` (J,), ``joint_parents`` (J,) int64, ``flip_left``,
  ``flip_right`` int64 (mirror pairs), ``joint_set`` (0-d string).
A world corpus's ``<split>.npz`` (``write_world_npz``) holds ``joints_3d_world`` (F, J, 3)
float32 metres (the source's world frame, z up, unplaced) in place of the 2D, camera-frame
and camera arrays: whole sequences, no views.
Written with ``files.write_npz``: the same corpus gives the same bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import write_npz
from .corpus_arrays import CorpusArrays, WorldArrays


def write_split_npz(arrays: CorpusArrays, out: Path) -> list[Path]:
    """One ``<split>.npz`` per split present (in corpus order); returns their paths."""
    split = arrays.columns["split"]
    return [write_npz(out / f"{name}.npz", split_arrays(arrays, np.flatnonzero(split == name)))
            for name in arrays.splits()]


def split_arrays(arrays: CorpusArrays, clips: np.ndarray) -> dict[str, np.ndarray]:
    """The ``.npz`` arrays (module docstring) of the clips `clips` (corpus row numbers)."""
    c = {name: values[clips] for name, values in arrays.columns.items()}
    start, stop = arrays.offsets[clips], arrays.offsets[clips + 1]
    frames = np.concatenate([np.arange(a, b) for a, b in zip(start, stop, strict=True)])
    n = len(clips)
    intrinsics = np.zeros((n, 3, 3))
    intrinsics[:, 0, 0], intrinsics[:, 1, 1] = c["camera_fx"], c["camera_fy"]
    intrinsics[:, 0, 2], intrinsics[:, 1, 2] = c["camera_cx"], c["camera_cy"]
    intrinsics[:, 2, 2] = 1.0
    js = arrays.joint_set
    return {
        "joints_2d": arrays.joints_2d[frames],
        "joints_3d_camera": arrays.joints_3d_camera[frames],
        "clip_offsets": np.concatenate([[0], np.cumsum(stop - start)]).astype(np.int64),
        **{name: _text(c[name]) for name in ("clip_id", "relpath", "subset", "subject",
                                             "sequence", "camera_name")},
        "distortion_model": _text(c["camera_distortion_model"]),
        "fps": c["fps"].astype(np.float64),
        "frame_range": np.stack([c["placement_frame_start"],
                                 c["placement_frame_stop"]], 1).astype(np.int64),
        "image_size": np.stack([c["camera_width"], c["camera_height"]], 1).astype(np.int32),
        "intrinsics": intrinsics,
        "radial": c["camera_k"].astype(np.float64).reshape(n, 3),
        "tangential": c["camera_p"].astype(np.float64).reshape(n, 2),
        "R": c["camera_R"].astype(np.float64).reshape(n, 3, 3),
        "t": c["camera_t"].astype(np.float64).reshape(n, 3),
        "placement_yaw_rad": c["placement_yaw_rad"].astype(np.float64),
        "placement_offset_m": c["placement_offset_m"].astype(np.float64).reshape(n, 3),
        **_joint_set_arrays(js),
    }


def write_world_npz(arrays: WorldArrays, out: Path) -> list[Path]:
    """A world corpus's ``<split>.npz`` per split present (in corpus order); their paths."""
    split = arrays.columns["split"]
    return [write_npz(out / f"{name}.npz",
                      world_split_arrays(arrays, np.flatnonzero(split == name)))
            for name in arrays.splits()]


def world_split_arrays(arrays: WorldArrays, clips: np.ndarray) -> dict[str, np.ndarray]:
    """The ``.npz`` arrays of the sequences `clips` (corpus row numbers) of a world corpus."""
    c = {name: values[clips] for name, values in arrays.columns.items()}
    start, stop = arrays.offsets[clips], arrays.offsets[clips + 1]
    frames = np.concatenate([np.arange(a, b) for a, b in zip(start, stop, strict=True)])
    return {
        "joints_3d_world": arrays.joints_3d_world[frames],
        "clip_offsets": np.concatenate([[0], np.cumsum(stop - start)]).astype(np.int64),
        **{name: _text(c[name]) for name in ("clip_id", "relpath", "subset", "subject",
                                             "sequence")},
        "fps": c["fps"].astype(np.float64),
        **_joint_set_arrays(arrays.joint_set),
    }


def _joint_set_arrays(js: dict) -> dict[str, np.ndarray]:
    return {"joint_names": _text(js["names"]),
            "joint_parents": np.asarray(js["parents"], dtype=np.int64),
            "flip_left": np.asarray(js["flip_left"], dtype=np.int64),
            "flip_right": np.asarray(js["flip_right"], dtype=np.int64),
            "joint_set": np.array(js["name"])}


def _text(values) -> np.ndarray:
    """Unicode strings as a fixed-width ``<U`` array (readable with allow_pickle=False)."""
    return np.array([str(v) for v in values], dtype=str)


README = """\
# Plain NumPy export of {corpus}

Made by `mocap-pipeline export --format npz` (split: {split}). {notice}
Files: {files}. Each opens with `np.load(path)` (no pickles, no other package).

| array | shape, type | meaning |
|---|---|---|
| `joints_2d` | (F, J, 2) float32 | pixels, u right, v down, lens distortion applied |
| `joints_3d_camera` | (F, J, 3) float32 | metres, camera frame: x right, y down, z forward |
| `clip_offsets` | (C + 1,) int64 | clip i is frames `clip_offsets[i]:clip_offsets[i+1]` |
| `clip_id`, `relpath`, `subset`, `subject`, `sequence` | (C,) str | where each clip comes from |
| `fps` | (C,) float64 | frames per second |
| `frame_range` | (C, 2) int64 | [start, stop) in the source sequence (at `fps`) |
| `camera_name` | (C,) str | the rig camera of the view |
| `image_size` | (C, 2) int32 | width, height, pixels |
| `intrinsics` | (C, 3, 3) float64 | K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels |
| `radial`, `tangential` | (C, 3), (C, 2) float64 | k1 k2 k3; p1 p2 |
| `distortion_model` | (C,) str | `h36m` or `opencv` (below) |
| `R`, `t` | (C, 3, 3), (C, 3) float64 | rig world (z up, m) to camera: `X_cam = R X + t` |
| `placement_yaw_rad`, `placement_offset_m` | (C,), (C, 3) float64 | see below |
| `joint_names`, `joint_parents` | (J,) | joint order ({joint_set}); parent -1 is the root |
| `flip_left`, `flip_right` | (P,) int64 | mirror pairs of joints |

Placement: the source motion X (z up, metres) stands at `X_rig = Rz(yaw) X + offset` in
the rig world, Rz(yaw) = [[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]].
Projection: x = X/Z, y = Y/Z, r2 = x^2 + y^2, radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3;
`h36m` (the Human3.6M calibration's model): tan = p1 x + p2 y, x' = x (radial + tan) + p1
r2, y' = y (radial + tan) + p2 r2; `opencv`: x' = x radial + 2 p1 x y + p2 (r2 + 2 x^2),
y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y; then u = fx x' + cx, v = fy y' + cy.

```python
import numpy as np
d = np.load("{first}")
i = 0
o = d["clip_offsets"]
pose_2d, pose_3d = d["joints_2d"][o[i]:o[i + 1]], d["joints_3d_camera"][o[i]:o[i + 1]]
```
"""


WORLD_README = """\
# Plain NumPy export of the world corpus {corpus}

Made by `mocap-pipeline export --format npz` (split: {split}). {notice}
Files: {files}. Each opens with `np.load(path)` (no pickles, no other package). Every
sequence is whole and stored once, in the world frame: no views, cameras or 2D (a training
loader draws those per window).

| array | shape, type | meaning |
|---|---|---|
| `joints_3d_world` | (F, J, 3) float32 | metres, the source motion's world frame (z up), unplaced |
| `clip_offsets` | (S + 1,) int64 | sequence i is frames `clip_offsets[i]:clip_offsets[i+1]` |
| `clip_id`, `relpath`, `subset`, `subject`, `sequence` | (S,) str | where it comes from |
| `fps` | (S,) float64 | frames per second |
| `joint_names`, `joint_parents` | (J,) | joint order ({joint_set}); parent -1 is the root |
| `flip_left`, `flip_right` | (P,) int64 | mirror pairs of joints |

```python
import numpy as np
d = np.load("{first}")
o = d["clip_offsets"]
joints = d["joints_3d_world"][o[0]:o[1]]     # (T, J, 3) metres, z up
```
"""


def world_readme(arrays: WorldArrays, paths: list[Path], split: str) -> str:
    """The README.md written beside a world corpus's ``.npz`` files."""
    return WORLD_README.format(corpus=arrays.folder.name, split=split,
                               notice=arrays.manifest.get("notice", ""),
                               files=", ".join(f"`{p.name}`" for p in paths),
                               first=paths[0].name, joint_set=arrays.joint_set["name"])


def readme(arrays: CorpusArrays, paths: list[Path], split: str) -> str:
    """The README.md written beside the ``.npz`` files."""
    return README.format(corpus=arrays.folder.name, split=split,
                         notice=arrays.manifest.get("notice", ""),
                         files=", ".join(f"`{p.name}`" for p in paths), first=paths[0].name,
                         joint_set=arrays.joint_set["name"])
