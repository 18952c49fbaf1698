"""Rig files: the shipped rigs by name and the rig YAML schema (see ``load_rig``)."""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..rotations import WORLD_UP, look_at_rotation, nearest_rotation, quat_wxyz_to_matrix
from ..strict_yaml import check_keys, parse_mapping, read_mapping
from .camera import Camera
from .rig import Region, Rig, derive_region

_RIG_KEYS = ("name", "description", "world", "region", "cameras")
_REGION_KEYS = ("x_m", "y_m")
_INTRINSIC_KEYS = ("name", "width", "height", "fx", "fy", "cx", "cy", "k", "p",
                   "distortion_model")
#: Accepted ways to give a camera's pose (exactly one per camera): its keys.
_POSE_FORMS = {
    "R": ("R", "t"),
    "quat_cam_to_world_wxyz": ("quat_cam_to_world_wxyz", "centre_m", "centre_mm"),
    "look_at_m": ("look_at_m", "up", "centre_m", "centre_mm"),
}
_POSE_KEYS = ("R", "t", "quat_cam_to_world_wxyz", "look_at_m", "up", "centre_m", "centre_mm")


def builtin_rigs() -> list[str]:
    """Names of the shipped rigs ``load_rig`` knows without a path."""
    folder = resources.files("mocap_pipeline") / "data" / "rigs"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_rig(name_or_path: str | Path) -> Rig:
    """Load a camera rig.

    name_or_path: ``"h36m"`` (28 subject-camera pairs ``S1/54138969`` ...), ``"mpi_inf_3dhp"``
    (test-set cameras), or a rig YAML path. MPI-INF-3DHP ``camera.calibration`` files are
    the dataset's own format: ``mocap_pipeline.sources.mpi_inf_3dhp.training_rig`` reads
    them (a pipeline config's ``rig:`` accepts such a path directly).

    Rig YAML schema (unknown keys are errors naming the key and the file)::

        name: my_rig                     # optional, default: file stem
        description: free text           # optional
        world: free text                 # optional note on the world frame
        region: {x_m: [-1, 1], y_m: [-1.5, 1.5]}   # optional floor rectangle, metres
        cameras:
          - name: cam0
            width: 1920                  # pixels
            height: 1080
            fx: 1500.0                   # pixels
            fy: 1500.0
            cx: 960.0
            cy: 540.0
            k: [0, 0, 0]                 # optional radial k1..k3 (default zeros)
            p: [0, 0]                    # optional tangential p1, p2
            distortion_model: opencv     # optional: h36m (default) or opencv
            # pose, exactly one of:
            R: [[...], [...], [...]]     # world-to-camera rotation
            t: [x, y, z]                 #   metres, X_cam = R X_world + t
            # or: quat_cam_to_world_wxyz: [w, x, y, z] with centre_m or centre_mm
            # or: look_at_m: [x, y, z] with centre_m or centre_mm (optional up, default +z)

    The world is z-up, metres, floor z = 0. Without ``region`` one is derived
    (``derive_region``).
    """
    path = Path(name_or_path)
    if path.suffix == ".calibration" or str(name_or_path) == "mpi_inf_3dhp_train":
        raise ConfigError(f"rig {str(name_or_path)!r}: MPI-INF-3DHP calibration files are read "
                          "by mocap_pipeline.sources.mpi_inf_3dhp.training_rig(path); in a "
                          "pipeline config, give `rig: <path to camera.calibration>`")
    if path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise ConfigError(f"{path}: rig file not found")
        return rig_from_dict(read_mapping(path), source=str(path))
    resource = resources.files("mocap_pipeline") / "data" / "rigs" / f"{name_or_path}.yaml"
    if not resource.is_file():
        raise ConfigError(f"unknown rig {str(name_or_path)!r}: not a file and not one of "
                          f"{', '.join(builtin_rigs())}")
    text = resource.read_text(encoding="utf-8")
    return rig_from_dict(parse_mapping(text, str(resource)), source=str(resource))


def rig_from_dict(data: Any, source: str = "<rig>", name: str | None = None) -> Rig:
    """Build a ``Rig`` from a dict in the rig YAML schema (see ``load_rig``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: a rig file must be a mapping with a `cameras` list")
    check_keys(data, _RIG_KEYS, source)
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{source}: `cameras` must be a non-empty list")
    cameras = [_camera_from_entry(entry, i, source) for i, entry in enumerate(entries)]
    names = [c.name for c in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(f"{source}: duplicate camera names {duplicates}")
    rig_name = str(data.get("name") or name or Path(source).stem)
    if data.get("region") is None:
        return Rig(rig_name, cameras, derive_region(cameras), region_derived=True)
    return Rig(rig_name, cameras, _region_from_entry(data["region"], source))


def _region_from_entry(entry: Any, source: str) -> Region:
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{source}: region must be a mapping {{x_m: [min, max], y_m: [...]}}")
    check_keys(entry, _REGION_KEYS, f"{source}: region")
    missing = [key for key in _REGION_KEYS if key not in entry]
    if missing:
        raise ConfigError(f"{source}: region: missing {missing}")
    try:
        return Region(x_m=entry["x_m"], y_m=entry["y_m"])
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{source}: region: {error}") from None


def _camera_from_entry(entry: Any, index: int, source: str) -> Camera:
    where = f"cameras[{index}]"
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{source}: {where} must be a mapping")
    where = f"{where} ({entry.get('name', '?')})"
    check_keys(entry, _INTRINSIC_KEYS + _POSE_KEYS, f"{source}: {where}")
    missing = [key for key in ("name", "width", "height", "fx", "fy", "cx", "cy")
               if key not in entry]
    if missing:
        raise ConfigError(f"{source}: {where}: missing {missing}")
    try:
        rotation, translation = _pose_from_entry(entry, source, where)
        values = {key: entry[key] for key in _INTRINSIC_KEYS if key in entry}
        return Camera.from_dict({**values, "R": rotation, "t": translation})
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{source}: {where}: {error}") from None


def _pose_from_entry(entry: Mapping[str, Any], source: str,
                     where: str) -> tuple[np.ndarray, np.ndarray]:
    """(R world-to-camera (3, 3), t metres (3,)) from any accepted pose form."""
    given = [form for form in _POSE_FORMS if form in entry]
    if len(given) != 1:
        raise ConfigError(f"{source}: {where}: give exactly one pose: R + t, "
                          "quat_cam_to_world_wxyz + centre_m/centre_mm, or look_at_m + "
                          f"centre_m/centre_mm (found {given or 'none'})")
    form = given[0]
    stray = [key for key in _POSE_KEYS if key in entry and key not in _POSE_FORMS[form]]
    if stray:
        raise ConfigError(f"{source}: {where}: {stray} cannot be combined with {form}")
    if form == "R":
        if "t" not in entry:
            raise ConfigError(f"{source}: {where}: R given without t (metres)")
        rotation = np.asarray(entry["R"], dtype=np.float64)
        if (rotation.shape == (3, 3) and np.linalg.det(rotation) > 0
                and np.abs(rotation @ rotation.T - np.eye(3)).max() < 1e-3):
            # Hand-written rotations carry a few digits: snap them instead of failing
            # (never a reflection, det < 0, which would mirror the world).
            rotation = nearest_rotation(rotation)
        return rotation, np.asarray(entry["t"], dtype=np.float64)
    centre = _centre_from_entry(entry, source, where)
    if form == "quat_cam_to_world_wxyz":
        # The quaternion rotates camera coordinates into the world, so R (world-to-camera)
        # is its transpose; X_cam = R (X - C) gives t = -R C.
        rotation = quat_wxyz_to_matrix(entry[form]).T
    else:
        up = np.asarray(entry.get("up", WORLD_UP), dtype=np.float64)
        rotation = look_at_rotation(centre, np.asarray(entry[form], dtype=np.float64), up)
    return rotation, -rotation @ centre


def _centre_from_entry(entry: Mapping[str, Any], source: str, where: str) -> np.ndarray:
    keys = [key for key in ("centre_m", "centre_mm") if key in entry]
    if len(keys) != 1:
        raise ConfigError(f"{source}: {where}: give exactly one of centre_m, centre_mm")
    scale = 1.0 if keys[0] == "centre_m" else 1e-3
    centre = np.asarray(entry[keys[0]], dtype=np.float64).reshape(-1) * scale
    if centre.shape != (3,):
        raise ConfigError(f"{source}: {where}: {keys[0]} must hold 3 numbers")
    return centre
