"""Cameras: the lens model, one camera, batches of cameras, rigs and rig files, and the
normalised 2D and mirror images models see (``image``).

World z-up in metres; camera frame x right, y down, z forward; pixels u right, v down
(see ``camera.py``). ``load_rig`` reads the shipped rigs and rig YAML files.
"""

from .batch import project_batch, project_torch, stack_cameras, world_to_camera_batch
from .camera import Camera
from .image import denormalize_pixels, mirror_points, normalize_pixels
from .lens import DISTORTION_MODELS
from .rig import Region, Rig, derive_region
from .rig_file import builtin_rigs, load_rig, rig_from_dict

__all__ = [
    "DISTORTION_MODELS", "Camera", "Region", "Rig", "builtin_rigs", "denormalize_pixels",
    "derive_region", "load_rig", "mirror_points", "normalize_pixels", "project_batch",
    "project_torch", "rig_from_dict", "stack_cameras", "world_to_camera_batch",
]
