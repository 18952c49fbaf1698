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
from .rotations import _EPS, axis_angle_to_quat, quat_slerp, quat_to_axis_angle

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


def slerp_axis_angle_reference(poses: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Spherical interpolation of (T, 3K) axis-angle poses at positions (T_out,) -> (T_out, 3K):
    the obvious composition of ``rotations``' functions (``slerp_axis_angle`` gives the same
    bits, faster)."""
    t = poses.shape[0]
    q = axis_angle_to_quat(poses.reshape(t, -1, 3))
    i0, i1, w = _split_positions(pos, t)
    out = quat_slerp(q[i0], q[i1], w[:, None, None])
    return quat_to_axis_angle(out).reshape(len(pos), -1)


def slerp_axis_angle(poses: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Spherical interpolation of (T, 3K) axis-angle poses at positions (T_out,) -> (T_out, 3K).

    Bit for bit ``slerp_axis_angle_reference``: the same operations on the same numbers,
    on one contiguous (frames, joints) array per quaternion component instead of (..., 4)
    rows (NumPy's sums over a row of 3 or 4 add left to right, as written here), and only
    for the source frames some output frame reads. An output frame on a source frame
    (weight 0) is that frame's quaternion, as the slerp gives it (``_on_frames``).
    """
    t = poses.shape[0]
    aa = np.asarray(poses, dtype=np.float64).reshape(t, -1, 3)
    i0, i1, w = _split_positions(pos, t)
    # finite quaternions, whatever the rotation (|q| components of |aa| < 1e150 cannot
    # overflow); otherwise (NaN, inf) every frame goes through the slerp
    bounded = bool(np.abs(aa).max(initial=0.0) < 1e150)
    between = np.flatnonzero(w != 0) if bounded else np.arange(len(w))
    used, where = np.unique(np.concatenate([i0, i1[between]]), return_inverse=True)
    q = _quat_parts(*(np.ascontiguousarray(aa[used, :, c]) for c in range(3)))
    q0, q1 = [c[where[:len(i0)]] for c in q], [c[where[len(i0):]] for c in q]
    odd = np.flatnonzero((w == 0) & ~_on_frames(q0, w)) if bounded else np.zeros(0, np.int64)
    if len(odd):  # an on-frame quaternion with a -0 component: through the slerp too
        extra = _quat_parts(*(np.ascontiguousarray(aa[i1[odd], :, c]) for c in range(3)))
        between = np.concatenate([between, odd])
        q1 = [np.concatenate([a, b]) for a, b in zip(q1, extra, strict=True)]
    out = q0
    if len(between):
        mixed = _slerp_mix([c[between] for c in q0], q1, w[between, None])
        for c, m in zip(out, mixed, strict=True):
            c[between] = m
    return np.stack(_axis_angle_parts(_normalised(out)), axis=-1).reshape(len(pos), -1)


def _on_frames(q0: list[np.ndarray], w: np.ndarray) -> np.ndarray:
    """Bool (T_out,): output frames whose slerp (before normalising) is exactly q0, their
    source frame's quaternion [w, x, y, z] (T_out, K): weight w (T_out,) 0 (then the slerp's
    a is 1 and b +0, for any finite theta: a c0 + b c1 is c0 + (+-0), which is c0) and no
    component -0 (-0 + +0 would be +0). The others go through ``_slerp_mix``."""
    on = w == 0
    for c in q0:
        on &= ~((c == 0) & np.signbit(c)).any(axis=1)
    return on


def _quat_parts(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
    """``rotations.axis_angle_to_quat`` on components: x, y, z (...) -> [w, x, y, z]."""
    angle = np.sqrt(x * x + y * y + z * z)
    half = 0.5 * angle
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return [np.cos(half), x * k, y * k, z * k]


def _slerp_mix(q0: list[np.ndarray], q1: list[np.ndarray], w: np.ndarray
               ) -> list[np.ndarray]:
    """``rotations.quat_slerp`` on components [w, x, y, z] (...), weights w broadcasting,
    before its normalisation (``_normalised``: elementwise, so normalising the frames in
    parts gives the bits of normalising them at once)."""
    dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
    flip = dot < 0
    q1 = [np.where(flip, -c, c) for c in q1]
    theta = np.arccos(np.clip(np.abs(dot), -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-9
    safe = np.where(near, 1.0, sin_t)
    a = np.where(near, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(near, w, np.sin(w * theta) / safe)
    return [a * c0 + b * c1 for c0, c1 in zip(q0, q1, strict=True)]


def _normalised(q: list[np.ndarray]) -> list[np.ndarray]:
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [c / norm for c in q]


def _axis_angle_parts(q: list[np.ndarray]) -> list[np.ndarray]:
    """``rotations.quat_to_axis_angle`` on components [w, x, y, z] -> [x, y, z]."""
    q = _normalised(q)
    flip = q[0] < 0
    w, *v = (np.where(flip, -c, c) for c in q)
    s = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(w, _EPS), angle / np.where(small, 1.0, s))
    return [c * scale for c in v]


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
