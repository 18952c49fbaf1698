"""Human3.6M in the widely used prepared files, as clips for fine-tuning and evaluation.

- ``data_3d_h36m.npz``: ``positions_3d`` = {subject: {action: (T, 32, 3) world metres}};
  the 17 kept joints are rows [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
  (the h36m17 order).
- 2D detections such as ``data_2d_h36m_cpn_ft_h36m_dbb.npz``: ``positions_2d`` =
  {subject: {action: [4 x (T', 17, 2) pixels]}} in the camera order of the calibration,
  T' >= T (trimmed to T), and ``metadata``.
Both hold pickled dicts; they are read through a restricted unpickler that admits numpy
arrays and plain containers only. Subjects S1, S5, S6, S7, S8 are ``train``, S9 and S11
``test``. Each (subject, action, camera) becomes one clip in that camera's frame (the real
camera, no virtual placement); 2D comes from the detections or, without them, from the
projection of the 3D joints.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..body.pickles import load_restricted
from ..cameras import Rig, load_rig
from ..errors import BadInput
from ..records import Clip

KEPT_JOINTS = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
TRAIN_SUBJECTS = ("S1", "S5", "S6", "S7", "S8")
TEST_SUBJECTS = ("S9", "S11")
FPS = 50.0


def read_npz_object(path: str | Path, key: str) -> Any:
    """``np.load(path, allow_pickle=True)[key].item()`` without running arbitrary pickles:
    the ``.npy`` member's object payload goes through the restricted unpickler."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fh:
            major, _ = np.lib.format.read_magic(fh)
            header = np.lib.format.read_array_header_1_0 if major == 1 else \
                np.lib.format.read_array_header_2_0
            _, _, dtype = header(fh)
            if not dtype.hasobject:
                return np.lib.format.read_array(zf.open(f"{key}.npy"), allow_pickle=False)
            value = load_restricted(fh)
    except KeyError:
        raise BadInput(f"{path}: no key '{key}'") from None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise BadInput(f"{path}: not a readable .npz ({exc})") from None
    except Exception as exc:  # an UnpicklingError names the forbidden object
        raise BadInput(f"{path}: key '{key}': {exc}") from None
    if isinstance(value, np.ndarray) and value.dtype == object and value.shape == ():
        value = value.item()
    return value


def load_positions_3d(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """{subject: {action: (T, 17, 3) world metres}} from ``data_3d_h36m.npz``."""
    data = read_npz_object(path, "positions_3d")
    if not isinstance(data, dict):
        raise BadInput(f"{path}: 'positions_3d' is not a dict of subjects")
    out: dict[str, dict[str, np.ndarray]] = {}
    for subject, actions in data.items():
        out[str(subject)] = {}
        for action, pos in actions.items():
            pos = np.asarray(pos, dtype=np.float64)
            if pos.ndim != 3 or pos.shape[1] not in (17, 32) or pos.shape[2] != 3:
                raise BadInput(f"{path}: {subject}/{action} has shape {pos.shape}; expected "
                               "(T, 32, 3) or (T, 17, 3)")
            out[str(subject)][str(action)] = pos[:, KEPT_JOINTS] if pos.shape[1] == 32 else pos
    return out


def load_positions_2d(path: str | Path) -> dict[str, dict[str, list[np.ndarray]]]:
    """{subject: {action: [4 per-camera (T', 17, 2) pixels]}} from a 2D detection file in
    the Human3.6M joint layout (``metadata.layout_name`` must say so when present)."""
    data = read_npz_object(path, "positions_2d")
    if not isinstance(data, dict):
        raise BadInput(f"{path}: 'positions_2d' is not a dict of subjects")
    try:
        meta = read_npz_object(path, "metadata")
    except BadInput:
        meta = None
    layout = (meta or {}).get("layout_name") if isinstance(meta, dict) else None
    if layout is not None and layout != "h36m":
        raise BadInput(f"{path}: 2D joints are in the {layout!r} layout; the h36m17 order is "
                       "needed (convert the detections first)")
    out: dict[str, dict[str, list[np.ndarray]]] = {}
    for s, acts in data.items():
        out[str(s)] = {}
        for a, views in acts.items():
            views = [np.asarray(v, dtype=np.float64) for v in views]
            if len(views) != 4 or any(v.ndim != 3 or v.shape[1:] != (17, 2) for v in views):
                shapes = [v.shape for v in views]
                raise BadInput(f"{path}: {s}/{a} holds {shapes}; expected 4 cameras of "
                               "(T, 17, 2) pixels")
            out[str(s)][str(a)] = views
    return out


def subject_cameras(rig: Rig, subject: str) -> list:
    """The cameras of `subject` in `rig` (named ``<subject>/<camera>``), in its order;
    BadInput when it has none."""
    cams = [c for c in rig.cameras if c.name.split("/")[0] == subject]
    if not cams:
        raise BadInput(f"rig {rig.name!r} has no cameras for subject {subject}")
    return cams


def h36m_clips(positions_3d: dict, positions_2d: dict | None = None, rig: Rig | None = None,
               source: str = "data_3d_h36m.npz") -> list[Clip]:
    """One clip per (subject, action, camera), sorted; 3D in the camera frame (metres)."""
    rig = rig or load_rig("h36m")
    clips = []
    for subject in sorted(positions_3d):
        cams = subject_cameras(rig, subject)
        for action in sorted(positions_3d[subject]):
            clips += h36m_sequence_clips(positions_3d, positions_2d, subject, action, cams,
                                         source)
    return clips


def h36m_sequence_clips(positions_3d: dict, positions_2d: dict | None, subject: str,
                        action: str, cams: list, source: str = "data_3d_h36m.npz"
                        ) -> list[Clip]:
    """The clips of one (subject, action), one per camera; BadInput when the 2D detections
    lack it or are shorter than its 3D.

    Parameters
    ----------
    positions_3d : {subject: {action: (T, 32, 3) float}}, world metres (``load_positions_3d``)
    positions_2d : {subject: {action: [C x (T', 17, 2) float]}}, pixels, or None (projected)
    subject, action : str, the sequence
    cams : list of Camera, the subject's C cameras in the calibration's order
        (``subject_cameras``)
    source : str, the 3D file's name (in each clip's ``relpath``)
    """
    split = "test" if subject in TEST_SUBJECTS else "train"
    world = positions_3d[subject][action]
    views = None if positions_2d is None else positions_2d.get(subject, {}).get(action)
    if positions_2d is not None and views is None:
        raise BadInput(f"2D detections lack {subject}/{action}")
    clips = []
    for ci, cam in enumerate(cams):
        j3d = cam.world_to_camera(world)
        j2d = cam.project(j3d) if views is None else views[ci][: len(world)]
        if len(j2d) < len(world):
            raise BadInput(f"2D detections of {subject}/{action} camera {cam.name} "
                           f"have {len(j2d)} frames, the 3D {len(world)}")
        clips.append(Clip(
            clip_id=f"{subject}/{action}#{cam.name.split('/')[-1]}",
            relpath=f"{source}#{subject}/{action}", subset="Human3.6M",
            subject=subject, sequence=action, split=split, gender="",
            model_type="", fps=FPS, joint_set="h36m17", camera=cam.to_dict(),
            placement={"camera_name": cam.name, "yaw_rad": 0.0,
                       "offset_m": [0.0, 0.0, 0.0], "frame_start": 0,
                       "frame_stop": len(world), "attempts": 0},
            joints_3d_camera=j3d.astype(np.float32),
            joints_2d=np.asarray(j2d, dtype=np.float32)))
    return clips


def array_digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()
