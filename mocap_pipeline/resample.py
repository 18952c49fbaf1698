"""Frame-rate conversion of Motion records on the real time axis ``t = i / fps``.

Joint rotations are interpolated spherically (axis-angle -> quaternion slerp -> axis-angle);
translation, DMPLs and expression linearly. Output frame j sits at ``t = j / fps_out`` for
``j = 0 .. floor(duration * fps_out)``, so the length is ``floor((T - 1) / fps_in * fps_out) + 1``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .errors import BadInput
from .records import Motion
from .rotations import axis_angle_to_quat, quat_slerp, quat_to_axis_angle

DEFAULT_FPS = 50.0
#: rates within this relative tolerance count as equal (AMASS stores 120.00004577636719)
RATE_RTOL = 1e-5


def nominal_rate(fps: float) -> float:
    """The integer rate a stored rate stands for when within RATE_RTOL of it (AMASS keeps
    120 Hz as the float32 value 120.00004577636719); other rates (59.94) unchanged."""
    nearest = round(fps)
    return float(nearest) if nearest > 0 and abs(fps - nearest) <= RATE_RTOL * fps else fps


def output_length(num_frames: int, fps_in: float, fps_out: float) -> int:
    """Frames after conversion: floor((T - 1) / fps_in * fps_out) + 1, rates snapped to
    their nominal values (nominal_rate)."""
    fps_in, fps_out = nominal_rate(fps_in), nominal_rate(fps_out)
    # tiny epsilon: 4.0 s * 50 Hz must give 200, not 199.99999999 -> 199
    return int(np.floor((num_frames - 1) / fps_in * fps_out + 1e-9)) + 1


def sample_positions(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """(T_out,) fractional source-frame indices of the output frames."""
    fps_in, fps_out = nominal_rate(fps_in), nominal_rate(fps_out)
    j = np.arange(output_length(num_frames, fps_in, fps_out), dtype=np.float64)
    return np.minimum(j * (fps_in / fps_out), num_frames - 1)


def _split_positions(pos: np.ndarray, num_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    i0 = np.minimum(np.floor(pos).astype(np.int64), max(num_frames - 2, 0))
    w = pos - i0
    return i0, np.minimum(i0 + 1, num_frames - 1), w


def lerp_frames(x: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, ...) at fractional frame positions (T_out,)."""
    i0, i1, w = _split_positions(pos, x.shape[0])
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i0] + w * x[i1]


def slerp_axis_angle(poses: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Spherical interpolation of (T, 3K) axis-angle poses at positions (T_out,) -> (T_out, 3K)."""
    t = poses.shape[0]
    q = axis_angle_to_quat(poses.reshape(t, -1, 3))
    i0, i1, w = _split_positions(pos, t)
    out = quat_slerp(q[i0], q[i1], w[:, None, None])
    return quat_to_axis_angle(out).reshape(len(pos), -1)


def resample(motion: Motion, fps: float = DEFAULT_FPS, allow_upsample: bool = False,
             only_joints: np.ndarray | None = None) -> Motion:
    """Convert `motion` to `fps` frames per second.

    Rates below the target are refused (BadInput) unless `allow_upsample`; equal rates
    (within RATE_RTOL) return the motion with only its rate relabelled.
    only_joints: kinematic joint indices to interpolate; every other joint is set to the
    rest pose (zero rotation). For callers that use only those joints (the fast joint
    regressor needs about 20 of SMPL-H's 52), it skips the work on the rest.
    """
    if fps <= 0:
        raise ValueError(f"target fps must be positive, got {fps}")
    if abs(motion.fps - fps) <= RATE_RTOL * fps:
        return motion.replace(fps=float(fps))
    if motion.fps < fps and not allow_upsample:
        raise BadInput(f"{motion.relpath}: source rate {motion.fps:g} Hz is below the target "
                       f"{fps:g} Hz; set `allow_upsample: true` to interpolate up")
    pos = sample_positions(motion.num_frames, motion.fps, fps)
    opt = {k: None if getattr(motion, k) is None else lerp_frames(getattr(motion, k), pos)
           for k in ("dmpls", "expression")}
    if only_joints is None:
        poses = slerp_axis_angle(motion.poses, pos)
    else:
        cols = (3 * np.asarray(only_joints)[:, None] + np.arange(3)).reshape(-1)
        poses = np.zeros((len(pos), motion.poses.shape[1]))
        poses[:, cols] = slerp_axis_angle(motion.poses[:, cols], pos)
    return motion.replace(poses=poses,
                          trans=lerp_frames(motion.trans, pos), fps=float(fps), **opt)


def apply_fps_override(motion: Motion, overrides: Mapping[str, float] | None) -> Motion:
    """Replace the stored rate by the per-subset (or per-relpath-prefix) override, if any.

    Keys match the subset name (``TotalCapture``), a folder (``CMU/01``, whole path
    components only) or one file's relpath; the longest matching key wins.
    """
    if not overrides:
        return motion
    hits = [k for k in overrides if k == motion.subset
            or motion.relpath.startswith(k.rstrip("/") + "/") or motion.relpath == k]
    if not hits:
        return motion
    return motion.replace(fps=float(overrides[max(hits, key=len)]))
