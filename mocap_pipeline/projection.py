"""Project placed sequences through rig cameras: camera-frame 3D and pixel 2D joints.

Frames: world z-up metres; camera frame x right, y down, z forward, metres; pixels u right,
v down. Deterministic: the same joints, camera and placement give the same bytes.
"""

from __future__ import annotations

import numpy as np

from .cameras import Camera, Rig
from .placement import Placement, PlacementResult, apply_placement


def project_view(joints_world_m: np.ndarray, camera: Camera,
                 placement: Placement) -> tuple[np.ndarray, np.ndarray]:
    """One view of one clip.

    joints_world_m: (T, J, 3) the whole sequence, world metres (z-up).
    Returns joints_3d_camera_m (n, J, 3) and joints_2d_px (n, J, 2) (with lens distortion)
    for the clip's n = frame_stop - frame_start frames.
    """
    if camera.name != placement.camera_name:
        raise ValueError(f"placement is for camera {placement.camera_name!r}, "
                         f"got camera {camera.name!r}")
    joints_camera = camera.world_to_camera(apply_placement(joints_world_m, placement))
    return joints_camera, camera.project(joints_camera)


def project_result(joints_world_m: np.ndarray, rig: Rig, result: PlacementResult
                   ) -> list[tuple[Placement, np.ndarray, np.ndarray]]:
    """``project_view`` for every placement of a result: (placement, 3D camera, 2D px)."""
    return [(p, *project_view(joints_world_m, rig.camera(p.camera_name), p))
            for p in result.placements]


def project_raw(joints_world_m: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The baseline without placement: world joints (..., 3) straight through the camera.

    This is what projecting raw AMASS coordinates through a dataset camera does (subjects
    are not moved into view). Returns camera-frame metres (..., 3) and pixels (..., 2).
    """
    joints_camera = camera.world_to_camera(joints_world_m)
    return joints_camera, camera.project(joints_camera)


def offscreen_fraction(joints_3d_camera_m: np.ndarray, camera: Camera,
                       margin_px: float = 0.0, near_m: float = 1e-3) -> float:
    """Fraction of joints (..., 3) (camera frame, metres) not visible in the image."""
    visible = camera.visible(joints_3d_camera_m, margin_px, near_m)
    return float(1.0 - visible.mean()) if visible.size else 0.0
