"""The view of a world corpus's window that no attempt of the view rule placed.

A world corpus stores no views, so such a window cannot keep a stored one (as a
``keep_world`` view corpus's window does). It gets a camera of the rig drawn uniformly
(seeded by (seed, epoch, sample), its own random stream) and is moved, unturned, along
that camera's optical axis until every joint of every grid frame is in the image with
``margin_px`` to spare and beyond ``near_m``: the centre of the root's path (x-y box
centre, mean height) goes to the point ``distance`` metres along the axis, the distance
doubling from the rule's far root depth until it fits (a small figure far away: such
windows are rare on ordinary motion, and counted). The result is a placement (yaw 0, an
offset in metres), projected as every fresh view is (``FreshViews.project``).
"""

from __future__ import annotations

import numpy as np

from ..cameras import Camera
from .windows import sample_words, uniform

#: the random stream of the fallback camera (the view draws use 16 and up, see views.py)
FALLBACK_STREAM = 15
#: distances tried: far root depth times 1, 2, 4, ... 2**(DOUBLINGS - 1)
DOUBLINGS = 12


def fallback_cameras(num_cameras: int, seed: int, epoch: int, index: np.ndarray
                     ) -> np.ndarray:
    """(B,) int64 camera indices drawn uniformly for samples ``index`` (B,) of `epoch`."""
    u = uniform(sample_words(seed, epoch, index, np.array([FALLBACK_STREAM])))[:, 0]
    return np.minimum((u * num_cameras).astype(np.int64), num_cameras - 1)


def along_axis(camera: Camera, world_m: np.ndarray, root: int, first_m: float,
               margin_px: float, near_m: float) -> np.ndarray:
    """(n, 3) float64 offsets (metres) that put windows ``world_m`` (n, M, J, 3) float64,
    z-up, on `camera`'s optical axis as far as needed to be in view (module docstring).

    Parameters
    ----------
    camera : Camera, the drawn camera
    world_m : (n, M, J, 3) float64, metres, the windows' world joints
    root : int, the root joint's index in J
    first_m : float, metres, the first distance tried (doubled until the window fits)
    margin_px : float, pixels every joint keeps from the image border
    near_m : float, metres, the nearest depth a joint may have
    """
    root_path = world_m[:, :, root]                                        # (n, M, 3)
    centre = np.concatenate([(root_path[..., :2].min(1) + root_path[..., :2].max(1)) / 2,
                             root_path[..., 2:].mean(1)], 1)               # (n, 3)
    offset = np.empty((len(world_m), 3))
    pending = np.arange(len(world_m))
    for k in range(DOUBLINGS):
        target = camera.centre_m + first_m * 2.0 ** k * camera.axis_world   # (3,)
        offset[pending] = target - centre[pending]
        placed = world_m[pending] + offset[pending][:, None, None]
        fits = camera.visible(camera.world_to_camera(placed), margin_px,
                              near_m).all(axis=(1, 2))
        pending = pending[~fits]
        if not len(pending):
            break
    return offset  # windows still pending keep the farthest distance
