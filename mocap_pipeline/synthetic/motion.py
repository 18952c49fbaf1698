"""Synthetic motions in AMASS conventions: plans (``motion_plans``) assembled into poses.

SMPL's LBS rotates the root about its own rest joint J0 and adds ``trans`` without rotating
J0, so the pelvis lands at ``J0 + trans`` in the world; with J0 about (0, -0.22, 0.03) a
standing subject has ``trans`` of about (x, y, 0.92). An upright subject has the root
orientation ``Rz(heading) @ Rx(+90 deg)``, which maps model +y to world +z. The pelvis
height comes from a planar two-segment leg model so the supporting ankle stays on the
floor; plausible, not physically exact.
"""

from __future__ import annotations

import math

import numpy as np

from ..rotations import matrix_to_axis_angle
from ..skeleton import NUM_JOINTS
from .curves import axis_rotation, euler_to_matrix, mirror, vec
from .motion_plans import (
    ANKLE_HEIGHT,
    BUILDERS,
    HIP_DROP,
    KINDS,
    L_HIP,
    L_KNEE,
    PELVIS,
    R_HIP,
    R_KNEE,
    ROOT_OFFSET_WORLD,
    SHIN,
    THIGH,
    Plan,
    heading_dir,
    left_dir,
    leg_offsets,
)


def _hand_euler(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Gentle finger curls of one (left) hand: (T, 15, 3) rad in the SMPL-H finger order
    (index, middle, pinky, ring, thumb; 3 joints each). Fingers curl about -z (palm down)."""
    n = len(t)
    base = rng.uniform(0.1, 0.35, size=5)  # per-finger resting curl
    freq = rng.uniform(0.15, 0.5, size=5)
    phase = rng.uniform(0, 2 * np.pi, size=5)
    curl = base + 0.08 * np.sin(2 * np.pi * freq * t[:, None] + phase)  # (T, 5)
    out = np.zeros((n, 15, 3))
    for finger in range(4):
        for k, gain in enumerate((0.8, 1.0, 0.7)):  # distal joints curl a little less
            out[:, 3 * finger + k, 2] = -gain * curl[:, finger]
    thumb = curl[:, 4]
    out[:, 12] = vec(0.3 * thumb, -0.4 * thumb, -0.2 * thumb)
    out[:, 13, 1] = -0.5 * thumb
    out[:, 14, 1] = -0.4 * thumb
    return out


def _extra_euler(t: np.ndarray, rng: np.random.Generator, model_type: str) -> np.ndarray:
    """Angles (T, K - 22, 3) rad of the joints after the body: hands, and jaw/eyes for SMPL-X."""
    if model_type == "smpl":
        hands = np.zeros((len(t), 2, 3))
        hands[:, 0, 2] = -0.1  # SMPL's hand joints: a slight relaxed curl
        hands[:, 1] = mirror(hands[:, 0])
        return hands
    left = _hand_euler(t, rng)
    right = mirror(_hand_euler(t, rng))
    if model_type == "smplh":
        return np.concatenate([left, right], axis=1)
    face = np.zeros((len(t), 3, 3))
    face[:, 0, 0] = 0.05 + 0.04 * np.sin(2 * np.pi * rng.uniform(0.2, 0.6) * t)  # jaw
    gaze = 0.1 * np.sin(2 * np.pi * rng.uniform(0.1, 0.3) * t + rng.uniform(0, 2 * np.pi))
    face[:, 1, 1] = face[:, 2, 1] = gaze  # both eyes look the same way
    return np.concatenate([face, left, right], axis=1)


def _pelvis_path(plan: Plan) -> np.ndarray:
    """World pelvis positions (T, 3) m with the lower ankle resting on the floor."""
    e = plan.euler
    pitch = e[:, PELVIS, 0]
    down_l, ahead_l = leg_offsets(pitch, e[:, L_HIP, 0], e[:, L_KNEE, 0])
    down_r, ahead_r = leg_offsets(pitch, e[:, R_HIP, 0], e[:, R_KNEE, 0])
    height = ANKLE_HEIGHT + np.maximum(down_l, down_r) + plan.lift
    xy = plan.base_xy
    if plan.lateral is not None:
        xy = xy + plan.lateral[:, None] * left_dir(plan.facing)
    if plan.planted:  # the pelvis moves back as the knees go forward over fixed feet
        ahead = 0.5 * (ahead_l + ahead_r)
        xy = xy - (ahead - ahead[0])[:, None] * heading_dir(plan.facing)
    return np.concatenate([xy, height[:, None]], axis=1)


def _root_matrix(plan: Plan) -> np.ndarray:
    """Root orientation (T, 3, 3): heading about world z, upright (+90 deg about x), sway."""
    heading = axis_rotation(plan.facing + np.pi / 2, 2)  # model +z faces world -y at 0
    upright = axis_rotation(np.pi / 2, 0)
    return heading @ upright @ euler_to_matrix(plan.euler[:, PELVIS])


def _hip_counter(plan: Plan) -> np.ndarray:
    """Rotations (T, 3, 3) put in front of both hips: they undo the root's yaw and roll and
    tilt the legs against the lateral pelvis shift, so a leg's planar motion (pitch, hip and
    knee flexion) is what reaches the floor."""
    root = plan.euler[:, PELVIS]
    lateral = np.zeros(len(root)) if plan.lateral is None else plan.lateral
    # a leg of length L turned by phi about z moves its ankle L sin(phi) along +x (left)
    tilt = -np.arcsin(np.clip(lateral / (HIP_DROP + THIGH + SHIN), -0.5, 0.5))
    # root = Rx(pitch) Ry(yaw) Rz(roll), so root @ counter = Rx(pitch) Rz(tilt)
    return (axis_rotation(-root[:, 2], 2) @ axis_rotation(-root[:, 1], 1)
            @ axis_rotation(tilt, 2))


def _assemble(plan: Plan, extras: np.ndarray) -> dict[str, np.ndarray]:
    """AMASS arrays from a plan: poses (T, 3K) axis-angle rad, trans (T, 3) m z-up."""
    local = euler_to_matrix(np.concatenate([plan.euler, extras], axis=1))  # (T, K, 3, 3)
    counter = _hip_counter(plan)
    local[:, L_HIP] = counter @ local[:, L_HIP]
    local[:, R_HIP] = counter @ local[:, R_HIP]
    local[:, 0] = _root_matrix(plan)
    poses = matrix_to_axis_angle(local).reshape(len(local), -1)
    trans = _pelvis_path(plan) - ROOT_OFFSET_WORLD
    return {"poses": np.ascontiguousarray(poses), "trans": np.ascontiguousarray(trans)}


def num_frames(seconds: float, fps: float) -> int:
    """Frames of a clip of `seconds` sampled at `fps` Hz, both ends included."""
    return int(math.floor(seconds * fps)) + 1


def make_motion(kind: str, fps: float, seconds: float, seed: int,
                model_type: str = "smplh") -> dict[str, np.ndarray]:
    """A plausible, deterministic motion in AMASS conventions.

    kind: one of KINDS; fps: frame rate (Hz); seconds: duration (s); seed: RNG seed.
    Returns {"poses": (T, 3K) float64 axis-angle rad, "trans": (T, 3) float64 m, z-up world},
    with K = 24 (smpl), 52 (smplh) or 55 (smplx) and T = floor(seconds * fps) + 1.
    """
    if kind not in BUILDERS:
        raise ValueError(f"unknown motion kind {kind!r}; choose one of {', '.join(KINDS)}")
    if model_type not in NUM_JOINTS:
        raise ValueError(f"unknown model_type {model_type!r}; choose smpl, smplh or smplx")
    if not (fps > 0 and seconds >= 0 and math.isfinite(fps * seconds)):
        raise ValueError(f"need fps > 0 and seconds >= 0, got fps={fps}, seconds={seconds}")
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames(seconds, fps)) / fps
    plan = BUILDERS[kind](t, rng)
    return _assemble(plan, _extra_euler(t, rng, model_type))
