"""MPI-INF-3DHP ``camera.calibration`` files (Skeletool V1.0) -> cameras and the training rig.

The dataset's world is y-up, millimetres; ours is z-up, metres (``Y_UP_TO_Z_UP``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...cameras import Camera, Rig, derive_region
from ...errors import BadInput
from ...rotations import nearest_rotation

#: Rotation taking MPI-INF-3DHP's y-up world axes to ours (z-up): (x, y, z) -> (x, -z, y).
#: A proper rotation (det +1), so handedness is kept; the dataset's floor y = 0 becomes z = 0.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


#: mpii_get_camera_set('vnect') of the dataset's code, 0-based: "chest high, knee high and
#: 2 cameras angled down", the training cameras of the common convention (training_set.py)
TRAINING_CAMERAS = (0, 1, 2, 4, 5, 6, 7, 8)

_3DHP_HEADER = "Skeletool Camera Calibration File V1.0"
_3DHP_KEYS = {"sensor": 2, "size": 2, "animated": 1, "intrinsic": 16, "extrinsic": 16,
              "radial": None}


def read_3dhp_calibration(path: str | Path, *, z_up: bool = True) -> list[Camera]:
    """Cameras of an MPI-INF-3DHP ``camera.calibration`` file (Skeletool V1.0).

    Per camera: ``name``, ``sensor`` (mm, unused), ``size`` (w h px), ``animated`` (must be
    0), ``intrinsic`` (16 numbers, 4x4 row-major K), ``extrinsic`` (16 numbers, 4x4
    world-to-camera, translation in mm), ``radial`` (k1 [k2 [k3]], or 0). Any whitespace
    separates fields. The extrinsic rotation is snapped to the nearest rotation (the file
    rounds it), translation mm -> m. z_up: express the cameras in our z-up world (the
    dataset's world is y-up; see ``Y_UP_TO_Z_UP``); False keeps the dataset's axes.
    Errors (BadInput) name the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as error:
        raise BadInput(f"{path}: cannot read calibration file ({error.strerror})") from None
    blocks = _3dhp_blocks(path, lines)
    if not blocks:
        raise BadInput(f"{path}: no cameras (no `name` lines) in the calibration file")
    return [_3dhp_camera(path, block, z_up) for block in blocks]


def _3dhp_blocks(path: Path, lines: list[str]) -> list[dict[str, Any]]:
    """Group ``key values`` lines into one dict per camera; values keep their line numbers."""
    blocks: list[dict[str, Any]] = []
    header_seen = False
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if not header_seen:
            if " ".join(line.split()) != _3DHP_HEADER:
                raise BadInput(f"{path}:{number}: expected the header {_3DHP_HEADER!r}, "
                               f"got {line[:60]!r}")
            header_seen = True
            continue
        key, *fields = line.split()
        if key == "name":
            if not fields:
                raise BadInput(f"{path}:{number}: `name` without a camera name")
            blocks.append({"name": (" ".join(fields), number)})
        elif key in _3DHP_KEYS:
            if not blocks:
                raise BadInput(f"{path}:{number}: `{key}` before the first `name` line")
            if key in blocks[-1]:
                raise BadInput(f"{path}:{number}: `{key}` given twice for one camera")
            blocks[-1][key] = (_3dhp_numbers(path, number, key, fields), number)
        else:
            raise BadInput(f"{path}:{number}: unknown key {key!r} (expected name, "
                           f"{', '.join(_3DHP_KEYS)})")
    if not header_seen:
        raise BadInput(f"{path}: empty file; expected the header {_3DHP_HEADER!r}")
    return blocks


def _3dhp_numbers(path: Path, number: int, key: str, fields: list[str]) -> np.ndarray:
    try:
        values = np.array([float(f) for f in fields])
    except ValueError:
        raise BadInput(f"{path}:{number}: `{key}` holds a non-number in {fields}") from None
    expected = _3DHP_KEYS[key]
    count_ok = len(values) == expected if expected else 1 <= len(values) <= 3
    if not count_ok or not np.all(np.isfinite(values)):
        wanted = expected if expected else "1 to 3"
        raise BadInput(f"{path}:{number}: `{key}` needs {wanted} finite numbers, "
                       f"got {len(values)}")
    return values


def _3dhp_camera(path: Path, block: dict[str, Any], z_up: bool) -> Camera:
    name, line = block["name"]
    for key in ("size", "intrinsic", "extrinsic"):
        if key not in block:
            raise BadInput(f"{path}:{line}: camera {name!r} has no `{key}` line")
    if "animated" in block and block["animated"][0][0] != 0:
        raise BadInput(f"{path}:{block['animated'][1]}: camera {name!r} is animated; only "
                       "static cameras (animated 0) are supported")
    k_matrix = block["intrinsic"][0].reshape(4, 4)
    extrinsic, e_line = block["extrinsic"][0].reshape(4, 4), block["extrinsic"][1]
    if abs(np.linalg.det(extrinsic[:3, :3]) - 1) > 1e-2:
        raise BadInput(f"{path}:{e_line}: camera {name!r}: extrinsic 3x3 block is not a "
                       "rotation (det != 1)")
    rotation = nearest_rotation(extrinsic[:3, :3])
    if z_up:
        # X_cam = R X_yup + t and X_yup = M^T X_zup  =>  R_zup = R M^T.
        rotation = rotation @ Y_UP_TO_Z_UP.T
    radial = block.get("radial", (np.zeros(1), 0))[0]
    width, height = block["size"][0]
    try:
        return Camera(name=name, width=int(width), height=int(height),
                      fx=k_matrix[0, 0], fy=k_matrix[1, 1], cx=k_matrix[0, 2],
                      cy=k_matrix[1, 2], k=np.pad(radial, (0, 3 - len(radial))),
                      p=np.zeros(2), R=rotation, t=extrinsic[:3, 3] / 1000.0,
                      distortion_model="opencv")
    except ValueError as error:
        raise BadInput(f"{path}:{line}: {error}") from None


def training_rig(path: str | Path, name: str = "mpi_inf_3dhp_train",
                 cameras: tuple[int, ...] | None = TRAINING_CAMERAS) -> Rig:
    """The rig of a ``camera.calibration`` file (z-up world), with a derived floor region.

    cameras: the cameras to keep, by the file's 0-based names; the default is the training
    set's common camera list (``TRAINING_CAMERAS``; a file holding only some of them keeps
    those), None keeps every camera of the file. BadInput when none is left.
    """
    found = read_3dhp_calibration(path)
    if cameras is not None:
        wanted = {str(c) for c in cameras}
        found = [c for c in found if c.name in wanted]
        if not found:
            raise BadInput(f"{path}: none of the cameras {list(cameras)} is in the file")
    return Rig(name=name, cameras=found, region=derive_region(found), region_derived=True)
