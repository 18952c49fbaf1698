"""Project placed sequences through their cameras: camera-frame 3D and pixel 2D joints.

Frames: world z-up metres; camera frame x right, y down, z forward, metres; pixels u right,
v down. Deterministic: the same joints and placement give the same bytes.
"""

from __future__ import annotations

import numpy as np

from .placement import Placement, apply_placement


def project_view(joints_world_m: np.ndarray,
                 placement: Placement) -> tuple[np.ndarray, np.ndarray]:
    """One view of one clip, through the placement's camera.

    joints_world_m: (T, J, 3) the whole sequence, world metres (z-up).
    Returns joints_3d_camera_m (n, J, 3) and joints_2d_px (n, J, 2) (with lens distortion)
    for the clip's n = frame_stop - frame_start frames.
    """
    camera = placement.camera
    joints_camera = camera.world_to_camera(apply_placement(joints_world_m, placement))
    return joints_camera, camera.project(joints_camera)
