"""Deterministic synthetic AMASS archives with plausible motions (AMASS itself is licensed).

The files use the real AMASS layouts (see ``amass.py``) so the real reading code runs in tests
and in the demo. Every byte is a function of the seed: the zip entries carry a fixed date and
the arrays come from seeded generators, so a second run rewrites identical files.

Conventions, shared with the SMPL family:
- Model frame: y up, the body faces +z, its left side is +x; rest pose is a T-pose. Local joint
  rotations are axis-angle in the parent's frame.
- AMASS world frame: z up, floor near z = 0, metres. An upright subject has the root
  orientation ``Rz(heading) @ Rx(+90 deg)``, which maps model +y to world +z.
- SMPL's LBS rotates the root about its own rest joint J0 and adds ``trans`` without rotating
  J0, so the pelvis lands at ``J0 + trans`` in the world; with J0 about (0, -0.22, 0.03) a
  standing subject has ``trans`` of about (x, y, 0.92).

Motions are built from smooth joint-angle curves (sinusoids, smoothstep ramps and keyframes)
with small seeded variation. The pelvis height comes from a planar two-segment leg model so
the supporting ankle stays on the floor; plausible, not physically exact.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..rotations import axis_angle_to_matrix, matrix_to_axis_angle

#: joints per body model (root + body + face/hands)
NUM_JOINTS = {"smpl": 24, "smplh": 52, "smplx": 55}
KINDS = ("walk", "turn", "arm_swing", "squat", "jump", "stand", "run", "walk_long")
GRAVITY = 9.81  # m/s^2

# SMPL kinematic joint ids (0..21 are shared by SMPL, SMPL+H and SMPL-X)
(PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3, L_FOOT,
 R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST,
 R_WRIST) = range(22)
NUM_BODY = 22

# Rough rest skeleton (metres, model frame) used only to place the pelvis over the feet.
ROOT_OFFSET_WORLD = np.array([0.0, -0.22, 0.028])  # J0, added to trans unrotated (see above)
HIP_DROP = 0.09  # pelvis joint -> hip joint, straight down
THIGH = 0.38  # hip -> knee
SHIN = 0.40  # knee -> ankle
ANKLE_HEIGHT = 0.08  # ankle joint above the floor when the foot is flat
STANDING_ARM = 1.2  # rad about z that lowers a T-pose arm to the side

# Zip metadata fixed so the bytes do not depend on the clock or the platform.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_UNIX = 3


# ------------------------------------------------------------------ rotation helpers


def _axis_rotation(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotation matrices about one coordinate axis. angle (...,) rad -> (..., 3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the rotation turns
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def _euler_to_matrix(euler: np.ndarray) -> np.ndarray:
    """Intrinsic x-y-z Euler angles (..., 3) rad -> R = Rx @ Ry @ Rz (..., 3, 3).

    Rz acts first on a child offset, so e.g. a shoulder first lowers the arm (z) and then
    swings it forward (x) about the parent's axis.
    """
    rx = _axis_rotation(euler[..., 0], 0)
    ry = _axis_rotation(euler[..., 1], 1)
    rz = _axis_rotation(euler[..., 2], 2)
    return rx @ ry @ rz


# ------------------------------------------------------------------ curve helpers


def _smoothstep(u: np.ndarray) -> np.ndarray:
    """C1 ramp from 0 (u <= 0) to 1 (u >= 1)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _keyframes(t: np.ndarray, times: Sequence[float], values: Sequence[float]) -> np.ndarray:
    """Smoothstep interpolation through (times, values); held constant outside. t (T,) s."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[i + 1] - times[i], 1e-9)
    s = _smoothstep((t - times[i]) / span)
    return values[i] + (values[i + 1] - values[i]) * s


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _mirror(angles: np.ndarray) -> np.ndarray:
    """Left-side Euler angles (..., 3) -> the mirrored right-side ones (x kept, y, z negated)."""
    return angles * np.array([1.0, -1.0, -1.0])


def _set_pair(euler: np.ndarray, left: int, right: int, left_val: np.ndarray,
              right_val: np.ndarray | None = None) -> None:
    """Write a joint pair given in the left side's convention (right_val defaults to left_val).

    euler (T, J, 3); values (T, 3) or (3,) rad.
    """
    euler[:, left] = left_val
    euler[:, right] = _mirror(np.asarray(left_val if right_val is None else right_val))


def _vec(x: np.ndarray | float = 0.0, y: np.ndarray | float = 0.0,
         z: np.ndarray | float = 0.0) -> np.ndarray:
    """Stack per-axis angle curves (T,) or scalars into (T, 3) (or (3,))."""
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(np.float64)


# ------------------------------------------------------------------ motion plans


@dataclass
class _Plan:
    """A motion before it becomes AMASS arrays.

    euler: (T, 22, 3) rad, local x-y-z Euler angles of the body joints; row 0 is the root's
        own sway/lean in the model frame (applied after the upright + heading rotation).
    facing: (T,) rad, world heading of the body's forward axis, counter-clockwise from +x.
    base_xy: (T, 2) m, world floor position of the pelvis (walking) or of the planted feet's
        anchor (planted motions).
    lift: (T,) m, extra pelvis height above the leg-supported height (jump flight).
    planted: feet stay put and the pelvis moves over them as the legs bend.
    lateral: (T,) m, pelvis shift to the body's left over the feet (weight shift); the hips
        tilt the legs against it, and against the root's yaw and roll, so feet do not skate.
    """

    euler: np.ndarray
    facing: np.ndarray
    base_xy: np.ndarray
    lift: np.ndarray
    planted: bool = True
    lateral: np.ndarray | None = None


def _standing_euler(n: int) -> np.ndarray:
    """A relaxed standing pose (T, 22, 3) rad: arms down, knees soft, slight pelvis tilt."""
    e = np.zeros((n, NUM_BODY, 3))
    e[:, PELVIS, 0] = 0.04
    _set_pair(e, L_KNEE, R_KNEE, _vec(0.06))
    _set_pair(e, L_HIP, R_HIP, _vec(-0.06, 0.0, 0.03))
    _set_pair(e, L_SHOULDER, R_SHOULDER, _vec(0.0, 0.0, -STANDING_ARM))
    _set_pair(e, L_ELBOW, R_ELBOW, _vec(0.0, -0.25, 0.0))
    _set_pair(e, L_WRIST, R_WRIST, _vec(0.0, 0.0, -0.1))
    return e


def _flatten_feet(e: np.ndarray, amount: float = 1.0) -> None:
    """Turn the ankles so the feet stay (partly) parallel to the floor despite hip/knee bend."""
    for hip, knee, ankle in ((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE)):
        e[:, ankle, 0] -= amount * (e[:, PELVIS, 0] + e[:, hip, 0] + e[:, knee, 0])


def _start(rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """Seeded heading (rad) and floor position (2,) m within a few metres of the origin."""
    return float(rng.uniform(-np.pi, np.pi)), rng.uniform(-2.0, 2.0, size=2)


def _heading_dir(facing: np.ndarray) -> np.ndarray:
    """Unit floor vectors (T, 2) of the headings (T,) rad."""
    return np.stack([np.cos(facing), np.sin(facing)], axis=-1)


def _left_dir(facing: np.ndarray) -> np.ndarray:
    """Unit floor vectors (T, 2) to the body's left (heading turned +90 deg)."""
    return np.stack([-np.sin(facing), np.cos(facing)], axis=-1)


def _integrate_path(start: np.ndarray, speed: np.ndarray, facing: np.ndarray,
                    dt: float) -> np.ndarray:
    """Floor positions (T, 2) m from speed (T,) m/s along facing (T,) rad (trapezoid rule)."""
    vel = speed[:, None] * _heading_dir(facing)
    steps = 0.5 * (vel[1:] + vel[:-1]) * dt
    return start + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])


@dataclass(frozen=True)
class _GaitStyle:
    """Gait parameters: ranges are (low, high) for the seeded draw; angles rad, rates Hz."""

    cadence: tuple[float, float]  # stride (two-step) frequency
    hip_amp: tuple[float, float]  # hip flexion amplitude (thigh angle from vertical)
    duty: float  # fraction of a stride a foot is on the floor (< 0.5: flight phases)
    knee_swing: float  # extra knee flexion at mid-swing
    knee_stance: float  # knee flexion during stance
    knee_load: float  # extra knee flexion while the leg takes the weight
    arm_amp: float  # shoulder swing amplitude
    elbow: float  # elbow flexion
    lean: float  # forward pelvis lean
    bounce: float  # vertical pelvis bounce (m) in the flight phases
    ramp: float  # seconds to accelerate from standing


_WALK = _GaitStyle((0.9, 1.05), (0.44, 0.52), 0.6, 1.0, 0.08, 0.06, 0.35, 0.3, 0.05, 0.0, 0.6)
_RUN = _GaitStyle((1.3, 1.5), (0.5, 0.6), 0.38, 1.5, 0.3, 0.25, 0.6, 1.4, 0.15, 0.04, 0.8)


def _thigh_profile(u: np.ndarray, duty: float) -> np.ndarray:
    """Thigh swing in [-1, 1] (about +-5..15 % overshoot) over the stride fraction u (T,).

    In stance (u < duty) the thigh sweeps back at a constant rate, so the planted foot keeps
    its place under a pelvis moving at constant speed; the swing returns it with a cubic
    Hermite that matches that rate at both ends (C1 continuous).
    """
    slope = -2.0 / duty  # per unit of u
    width = 1.0 - duty
    tau = np.clip((u - duty) / width, 0.0, 1.0)
    swing = (-(2 * tau**3 - 3 * tau**2 + 1) + width * slope * (tau**3 - 2 * tau**2 + tau)
             + (-2 * tau**3 + 3 * tau**2) + width * slope * (tau**3 - tau**2))
    return np.where(u < duty, 1.0 + slope * u, swing)


def _leg_wave(u: np.ndarray, amp: float, style: _GaitStyle,
              env: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip and knee x angles (T,) rad of one leg at stride fraction u (T,) in [0, 1).

    u = 0 is heel strike with the thigh forward; the knee takes a little load early in stance
    and bends most in mid-swing, so the stance leg is the longer one and carries the pelvis.
    """
    hip = -amp * env * _thigh_profile(u, style.duty)
    load = np.sin(np.pi * np.clip(u / (0.5 * style.duty), 0.0, 1.0)) ** 2
    swing = np.sin(np.pi * np.clip((u - style.duty) / (1.0 - style.duty), 0.0, 1.0)) ** 2
    knee = 0.06 + env * (style.knee_stance - 0.06 + style.knee_load * load
                         + style.knee_swing * swing)
    return hip, knee


def _gait_euler(t: np.ndarray, rng: np.random.Generator, style: _GaitStyle,
                amp_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Joint angles of a gait that starts from standing.

    Returns euler (T, 22, 3) rad, the left leg's stride fraction u (T,) in [0, 1), the
    envelope (T,) in [0, 1] and the steady speed (m/s) at which the stance foot stays put.
    """
    freq = rng.uniform(*style.cadence)
    amp = rng.uniform(*style.hip_amp) * amp_scale
    u_left = np.mod(freq * t + rng.uniform(0.0, 1.0), 1.0)
    u_right = np.mod(u_left + 0.5, 1.0)
    env = _smoothstep(t / style.ramp)
    e = _standing_euler(len(t))
    thigh = {}
    for side, u, hip_j, knee_j in (("l", u_left, L_HIP, L_KNEE), ("r", u_right, R_HIP, R_KNEE)):
        e[:, hip_j, 0], e[:, knee_j, 0] = _leg_wave(u, amp, style, env)
        thigh[side] = env * _thigh_profile(u, style.duty)  # > 0: thigh forward
    twist = thigh["l"] - thigh["r"]  # > 0: left leg ahead
    # the pelvis yaws with the forward leg (left ahead: turned right), the chest against it
    e[:, PELVIS] = _vec(style.lean * env, -0.04 * twist, 0.03 * env * np.cos(4 * np.pi * u_left))
    e[:, SPINE3, 1] = 0.03 * twist
    e[:, HEAD, 0] = -0.5 * style.lean * env  # keep the gaze level
    # each arm swings with the opposite leg (shoulder x < 0 is forward)
    arm_l, arm_r = -style.arm_amp * thigh["r"], -style.arm_amp * thigh["l"]
    _set_pair(e, L_SHOULDER, R_SHOULDER, _vec(arm_l, 0.0, -STANDING_ARM),
              _vec(arm_r, 0.0, -STANDING_ARM))
    elbow = -(0.25 + (style.elbow - 0.25) * env)
    # an elbow straightens a little while its arm swings back
    _set_pair(e, L_ELBOW, R_ELBOW, _vec(0.0, elbow + 0.4 * _relu(arm_l)),
              _vec(0.0, elbow + 0.4 * _relu(arm_r)))
    _flatten_feet(e, 0.8)
    stance_travel = 2.0 * (THIGH + SHIN) * np.sin(amp)  # ankle path under the hip per stance
    return e, u_left, env, stance_travel * freq / style.duty


def _stance_speed(e: np.ndarray, steady: np.ndarray, dt: float) -> np.ndarray:
    """Pelvis speed (T,) m/s at which the supporting ankle stays put in the planar leg model.

    e (T, 22, 3) rad; steady (T,) m/s the mean speed; dt s. The supporting leg is the longer
    one; its ankle's backward speed under the hip is the pelvis speed over the floor. The
    result is kept near the steady speed, which also covers the flight phases of a run.
    """
    if len(e) < 2:
        return steady
    pitch = e[:, PELVIS, 0]
    down_l, ahead_l = _leg_offsets(pitch, e[:, L_HIP, 0], e[:, L_KNEE, 0])
    down_r, ahead_r = _leg_offsets(pitch, e[:, R_HIP, 0], e[:, R_KNEE, 0])
    back = -np.where(down_l >= down_r, np.gradient(ahead_l, dt), np.gradient(ahead_r, dt))
    return np.clip(back, 0.7 * steady, 1.3 * steady)


def _gait_plan(t: np.ndarray, rng: np.random.Generator, style: _GaitStyle,
               facing: np.ndarray, start: np.ndarray, amp_scale: float = 1.0) -> _Plan:
    """A gait along the (time-varying) heading facing (T,) rad from start (2,) m."""
    e, u_left, env, speed = _gait_euler(t, rng, style, amp_scale)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    path = _integrate_path(start, _stance_speed(e, speed * env, dt), facing, dt)
    # the pelvis shifts over the stance leg: most to the left at the left mid-stance
    sway = 0.02 * env * np.cos(2 * np.pi * (u_left - 0.5 * style.duty))
    # highest in the flight phases, centred between one foot's lift-off and the other's strike
    flight = 0.5 + 0.5 * np.cos(4 * np.pi * (u_left - 0.25 - 0.5 * style.duty))
    lift = style.bounce * env * flight
    turn_rate = np.gradient(facing, dt) if len(t) > 1 else np.zeros_like(t)
    e[:, PELVIS, 2] -= 0.08 * np.clip(turn_rate * speed, -2.0, 2.0)  # lean into a turn
    return _Plan(e, facing, path, lift, planted=False, lateral=sway)


def _walk(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Walk at about 1-1.4 m/s with a gentle seeded drift of the heading."""
    h0, start = _start(rng)
    facing = h0 + rng.uniform(-0.15, 0.15) * t / max(t[-1], 1e-9)
    return _gait_plan(t, rng, _WALK, facing, start)


def _walk_long(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """A straight walk whose path is centred near the origin (long sequences stay in view)."""
    h0, start = _start(rng)
    facing = np.full_like(t, h0)
    plan = _gait_plan(t, rng, _WALK, facing, np.zeros(2))
    centre = 0.5 * (plan.base_xy[0] + plan.base_xy[-1])
    plan.base_xy += 0.25 * start - centre
    return plan


def _run(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Jog at about 2.5-3.5 m/s with flight phases (small pelvis bounce)."""
    h0, start = _start(rng)
    return _gait_plan(t, rng, _RUN, np.full_like(t, h0), start)


def _turn(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Slow walk that turns by 90-180 deg (seeded side) in the middle of the sequence."""
    h0, start = _start(rng)
    delta = rng.choice([-1.0, 1.0]) * rng.uniform(np.pi / 2, np.pi)
    t_end = max(t[-1], 1e-9)
    facing = h0 + delta * _smoothstep((t / t_end - 0.2) / 0.6)
    plan = _gait_plan(t, rng, _WALK, facing, start, amp_scale=0.7)
    look = np.sign(delta) * 0.3 * np.sin(np.pi * np.clip(t / t_end - 0.1, 0.0, 0.6) / 0.6)
    plan.euler[:, NECK, 1] += look  # the head leads the turn
    return plan


def _still_plan(t: np.ndarray, rng: np.random.Generator, e: np.ndarray) -> _Plan:
    """A planted plan at a seeded spot and heading for the angles e (T, 22, 3)."""
    h0, start = _start(rng)
    return _Plan(e, np.full_like(t, h0), np.tile(start, (len(t), 1)), np.zeros_like(t))


def _stand(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Quiet standing: breathing, weight shifts, looking around."""
    e = _standing_euler(len(t))
    w = 2 * np.pi * rng.uniform(0.15, 0.3) * t + rng.uniform(0, 2 * np.pi)
    e[:, PELVIS, 2] += 0.03 * np.sin(w)  # weight shift: pelvis rolls over one leg
    breath = 0.02 * np.sin(2 * np.pi * rng.uniform(0.2, 0.3) * t)
    e[:, SPINE2, 0] += breath
    look = 2 * np.pi * rng.uniform(0.08, 0.15) * t + rng.uniform(0, 2 * np.pi)
    e[:, NECK, 1] = 0.35 * np.sin(look)
    e[:, HEAD, 0] = 0.08 * np.sin(0.7 * look)
    _flatten_feet(e, 1.0)
    plan = _still_plan(t, rng, e)
    plan.lateral = -0.02 * np.sin(w)  # rolling right (roll > 0) puts the weight on the right
    return plan


def _arm_swing(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Standing arm exercise: alternating lateral raises and forward/back swings."""
    e = _standing_euler(len(t))
    w = 2 * np.pi * rng.uniform(0.5, 0.8) * t
    raise_amp, swing_amp = rng.uniform(1.0, 1.4), rng.uniform(0.5, 0.8)
    for joint, shift in ((L_SHOULDER, 0.0), (R_SHOULDER, np.pi)):
        lift = raise_amp * (0.5 - 0.5 * np.cos(w + shift))
        # the forward swing passes zero whenever the arm hangs down, for both arms
        swing = -swing_amp * np.sin(0.5 * (w + shift)) * _smoothstep(t / 0.5)
        angles = _vec(swing, 0.0, -STANDING_ARM + lift)
        e[:, joint] = angles if joint == L_SHOULDER else _mirror(angles)
    e[:, SPINE3, 1] = 0.1 * np.sin(0.5 * w)
    bounce = 0.05 * (0.5 - 0.5 * np.cos(2 * w))
    _set_pair(e, L_KNEE, R_KNEE, _vec(0.06 + 2 * bounce))
    _set_pair(e, L_HIP, R_HIP, _vec(-0.06 - bounce, 0.0, 0.03))
    _flatten_feet(e, 1.0)
    return _still_plan(t, rng, e)


def _crouch(e: np.ndarray, depth: np.ndarray) -> None:
    """Bend e (T, 22, 3) into a squat of depth (T,) in [0, 1] with the feet flat.

    At depth 1 the thighs are near horizontal, the shins lean forward and the trunk leans
    forward so the body stays over the feet; the pelvis then sits about 0.35 m lower.
    """
    thigh = -1.3 * depth  # cumulative x rotation of the thigh (negative: knee forward)
    shin = 0.5 * depth  # cumulative x rotation of the shin (positive: ankle behind knee)
    lean = 0.42 * depth  # pelvis pitch, kept under 30 deg: the root must stay upright
    e[:, PELVIS, 0] = lean
    _set_pair(e, L_HIP, R_HIP, _vec(thigh - lean, 0.0, 0.03 + 0.12 * depth))
    _set_pair(e, L_KNEE, R_KNEE, _vec(0.06 + shin - thigh))
    _set_pair(e, L_ANKLE, R_ANKLE, _vec(-shin - 0.06))
    e[:, SPINE1, 0] = 0.12 * depth
    e[:, NECK, 0] = -0.2 * depth  # look ahead, not at the floor
    e[:, HEAD, 0] = -0.15 * depth


def _squat(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Repeated squats from standing, seeded depth and tempo."""
    e = _standing_euler(len(t))
    depth = rng.uniform(0.85, 1.0) * (0.5 - 0.5 * np.cos(2 * np.pi * t / rng.uniform(1.8, 2.4)))
    _crouch(e, depth)
    arms = _vec(-1.1 * depth, 0.0, -STANDING_ARM)  # arms forward for balance
    _set_pair(e, L_SHOULDER, R_SHOULDER, arms)
    return _still_plan(t, rng, e)


def _jump_keys(rng: np.random.Generator, t_end: float) -> dict[str, list[float]]:
    """Keyframes of repeated counter-movement jumps until t_end (s).

    Returns lists: times (s), depth (crouch 0..1), arm (shoulder x, rad), toes (ankle x, rad),
    and per jump: takeoff time, flight time (s), forward distance (m).
    """
    keys: dict[str, list[float]] = {k: [] for k in
                                    ("times", "depth", "arm", "toes", "takeoff", "flight", "dist")}
    t0 = 0.0
    while True:
        stand = rng.uniform(0.25, 0.5)
        flight = 2.0 * math.sqrt(2.0 * rng.uniform(0.2, 0.35) / GRAVITY)
        dist = rng.uniform(0.0, 0.25)
        rel = [0.0, stand, stand + 0.45, stand + 0.65, stand + 0.65 + flight]
        rel += [rel[-1] + 0.2, rel[-1] + 0.65]
        if t0 + rel[-1] > t_end and keys["times"]:
            break
        keys["times"] += [t0 + r for r in rel]
        keys["depth"] += [0.0, 0.0, 0.65, 0.0, 0.0, 0.45, 0.0]
        keys["arm"] += [0.0, 0.0, 0.8, -1.6, -1.2, -0.3, 0.0]
        keys["toes"] += [0.0, 0.0, 0.0, 0.5, 0.1, 0.0, 0.0]
        keys["takeoff"].append(t0 + rel[3])
        keys["flight"].append(flight)
        keys["dist"].append(dist)
        t0 += rel[-1] + 1e-3  # keyframe times must increase
    return keys


def _jump(t: np.ndarray, rng: np.random.Generator) -> _Plan:
    """Counter-movement jumps: crouch, push, ballistic flight, landing, recovery."""
    keys = _jump_keys(rng, float(t[-1]))
    e = _standing_euler(len(t))
    _crouch(e, _keyframes(t, keys["times"], keys["depth"]))
    arm = _keyframes(t, keys["times"], keys["arm"])
    _set_pair(e, L_SHOULDER, R_SHOULDER, _vec(arm, 0.0, -STANDING_ARM + 0.3 * _relu(-arm)))
    toes = _keyframes(t, keys["times"], keys["toes"])
    e[:, L_ANKLE, 0] += toes
    e[:, R_ANKLE, 0] += toes
    plan = _still_plan(t, rng, e)
    forward = np.zeros_like(t)
    for t_off, flight, dist in zip(keys["takeoff"], keys["flight"], keys["dist"], strict=True):
        tau = np.clip(t - t_off, 0.0, flight)
        plan.lift += 0.5 * GRAVITY * tau * (flight - tau)  # ballistic: v0 = g * flight / 2
        forward += dist * tau / flight
    plan.base_xy += forward[:, None] * _heading_dir(plan.facing)
    return plan


_BUILDERS: dict[str, Callable[[np.ndarray, np.random.Generator], _Plan]] = {
    "walk": _walk, "turn": _turn, "arm_swing": _arm_swing, "squat": _squat, "jump": _jump,
    "stand": _stand, "run": _run, "walk_long": _walk_long,
}


# ------------------------------------------------------------------ hands, face, assembly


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
    out[:, 12] = _vec(0.3 * thumb, -0.4 * thumb, -0.2 * thumb)
    out[:, 13, 1] = -0.5 * thumb
    out[:, 14, 1] = -0.4 * thumb
    return out


def _extra_euler(t: np.ndarray, rng: np.random.Generator, model_type: str) -> np.ndarray:
    """Angles (T, K - 22, 3) rad of the joints after the body: hands, and jaw/eyes for SMPL-X."""
    if model_type == "smpl":
        hands = np.zeros((len(t), 2, 3))
        hands[:, 0, 2] = -0.1  # SMPL's hand joints: a slight relaxed curl
        hands[:, 1] = _mirror(hands[:, 0])
        return hands
    left = _hand_euler(t, rng)
    right = _mirror(_hand_euler(t, rng))
    if model_type == "smplh":
        return np.concatenate([left, right], axis=1)
    face = np.zeros((len(t), 3, 3))
    face[:, 0, 0] = 0.05 + 0.04 * np.sin(2 * np.pi * rng.uniform(0.2, 0.6) * t)  # jaw
    gaze = 0.1 * np.sin(2 * np.pi * rng.uniform(0.1, 0.3) * t + rng.uniform(0, 2 * np.pi))
    face[:, 1, 1] = face[:, 2, 1] = gaze  # both eyes look the same way
    return np.concatenate([face, left, right], axis=1)


def _leg_offsets(pitch: np.ndarray, hip: np.ndarray,
                 knee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ankle below and ahead of the pelvis (m) in a planar leg model. Inputs (T,) rad about x.

    A rotation c about model x turns the down vector (0, -1, 0) into (0, -cos c, -sin c), so a
    segment of length L drops L cos(c) and moves L sin(-c) forward.
    """
    segments = ((HIP_DROP, pitch), (THIGH, pitch + hip), (SHIN, pitch + hip + knee))
    down = sum(length * np.cos(c) for length, c in segments)
    ahead = sum(-length * np.sin(c) for length, c in segments)
    return down, ahead


def _pelvis_path(plan: _Plan) -> np.ndarray:
    """World pelvis positions (T, 3) m with the lower ankle resting on the floor."""
    e = plan.euler
    pitch = e[:, PELVIS, 0]
    down_l, ahead_l = _leg_offsets(pitch, e[:, L_HIP, 0], e[:, L_KNEE, 0])
    down_r, ahead_r = _leg_offsets(pitch, e[:, R_HIP, 0], e[:, R_KNEE, 0])
    height = ANKLE_HEIGHT + np.maximum(down_l, down_r) + plan.lift
    xy = plan.base_xy
    if plan.lateral is not None:
        xy = xy + plan.lateral[:, None] * _left_dir(plan.facing)
    if plan.planted:  # the pelvis moves back as the knees go forward over fixed feet
        ahead = 0.5 * (ahead_l + ahead_r)
        xy = xy - (ahead - ahead[0])[:, None] * _heading_dir(plan.facing)
    return np.concatenate([xy, height[:, None]], axis=1)


def _root_matrix(plan: _Plan) -> np.ndarray:
    """Root orientation (T, 3, 3): heading about world z, upright (+90 deg about x), sway."""
    heading = _axis_rotation(plan.facing + np.pi / 2, 2)  # model +z faces world -y at 0
    upright = _axis_rotation(np.pi / 2, 0)
    return heading @ upright @ _euler_to_matrix(plan.euler[:, PELVIS])


def _hip_counter(plan: _Plan) -> np.ndarray:
    """Rotations (T, 3, 3) put in front of both hips: they undo the root's yaw and roll and
    tilt the legs against the lateral pelvis shift, so a leg's planar motion (pitch, hip and
    knee flexion) is what reaches the floor."""
    root = plan.euler[:, PELVIS]
    lateral = np.zeros(len(root)) if plan.lateral is None else plan.lateral
    # a leg of length L turned by phi about z moves its ankle L sin(phi) along +x (left)
    tilt = -np.arcsin(np.clip(lateral / (HIP_DROP + THIGH + SHIN), -0.5, 0.5))
    # root = Rx(pitch) Ry(yaw) Rz(roll), so root @ counter = Rx(pitch) Rz(tilt)
    return (_axis_rotation(-root[:, 2], 2) @ _axis_rotation(-root[:, 1], 1)
            @ _axis_rotation(tilt, 2))


def _assemble(plan: _Plan, extras: np.ndarray) -> dict[str, np.ndarray]:
    """AMASS arrays from a plan: poses (T, 3K) axis-angle rad, trans (T, 3) m z-up."""
    local = _euler_to_matrix(np.concatenate([plan.euler, extras], axis=1))  # (T, K, 3, 3)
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
    if kind not in _BUILDERS:
        raise ValueError(f"unknown motion kind {kind!r}; choose one of {', '.join(KINDS)}")
    if model_type not in NUM_JOINTS:
        raise ValueError(f"unknown model_type {model_type!r}; choose smpl, smplh or smplx")
    if not (fps > 0 and seconds >= 0 and math.isfinite(fps * seconds)):
        raise ValueError(f"need fps > 0 and seconds >= 0, got fps={fps}, seconds={seconds}")
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames(seconds, fps)) / fps
    plan = _BUILDERS[kind](t, rng)
    return _assemble(plan, _extra_euler(t, rng, model_type))


# ------------------------------------------------------------------ deterministic npz files


def npz_bytes(arrays: dict[str, np.ndarray], compress: bool = False) -> bytes:
    """The bytes of an .npz holding arrays (as np.savez / np.savez_compressed would write),
    identical on every run: np.savez stamps each zip entry with the current time, here the
    date is fixed. Deflated bytes are fixed for a given zlib build (level 6)."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.create_system = _UNIX
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue(), compress_type=method, compresslevel=6)
    return buf.getvalue()


def _write_atomic(path: Path, data: bytes) -> None:
    """Write data to path via a temporary sibling and os.replace; skip an identical file.

    The temporary name does not end in .npz, so a reader listing the folder never sees a
    half-written archive.
    """
    if path.is_file() and path.stat().st_size == len(data) and path.read_bytes() == data:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# ------------------------------------------------------------------ archive contents


def _betas(rng: np.random.Generator) -> np.ndarray:
    """Seeded shape (16,) with |b| < 2, later components smaller (as in real fits)."""
    scale = 0.8 / np.sqrt(1.0 + np.arange(16) / 4.0)
    return np.clip(rng.normal(0.0, 1.0, 16) * scale, -1.9, 1.9)


def _dmpls(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Small smooth soft-tissue coefficients (T, 8)."""
    amp = rng.uniform(0.05, 0.3, size=8)
    freq = rng.uniform(0.3, 1.5, size=8)
    phase = rng.uniform(0, 2 * np.pi, size=8)
    return amp * np.sin(2 * np.pi * freq * t[:, None] + phase)


def _gender_array(gender: str, as_bytes: bool) -> np.ndarray:
    """0-d gender as AMASS stores it: text (<U) or bytes (|S)."""
    return np.array(gender.encode("ascii")) if as_bytes else np.array(gender)


def _markers(motion: dict[str, np.ndarray], rng: np.random.Generator,
             count: int = 12) -> dict[str, np.ndarray]:
    """Marker keys some files carry (readers ignore them): markers follow the root."""
    poses, trans = motion["poses"], motion["trans"]
    root = axis_angle_to_matrix(poses[:, :3])  # (T, 3, 3)
    offsets = rng.uniform(-0.25, 0.25, size=(count, 3))
    data = trans[:, None, :] + np.einsum("tij,mj->tmi", root, offsets)
    labels = np.array([f"M{i:02d}" for i in range(count)])
    return {"marker_data": data, "marker_labels": labels,
            "vids": rng.integers(0, 6890, size=count)}


@dataclass(frozen=True)
class _Entry:
    """One file of the demo archive. release: 'smplh' (G, *_poses) or 'smplx' (*_stageii).

    flags: 'markers', 'no_dmpls', 'split' (split keys too), 'split_only', 'expression',
    'corrupt' (the first half of a valid file's bytes), 'stored' (no zip compression, like
    np.savez; the others are deflated like np.savez_compressed to keep the archive small).
    """

    relpath: str
    kind: str
    fps: float
    seconds: float
    gender: str
    as_bytes: bool = False
    release: str = "smplh"
    flags: tuple[str, ...] = ()


_DEMO: tuple[_Entry, ...] = (
    _Entry("ACCAD/Female1General_c3d/A1 - Stand_poses.npz", "stand", 120.0, 2.0, "female"),
    _Entry("ACCAD/Female1General_c3d/A2 - Sway_poses.npz", "arm_swing", 120.0, 2.5, "female",
           True),
    _Entry("CMU/01/01_01_poses.npz", "jump", 120.00004577636719, 3.0, "male", False,
           flags=("markers", "stored")),
    _Entry("CMU/02/02_01_poses.npz", "walk", 120.0, 3.5, "male", True, flags=("stored",)),
    _Entry("CMU/02/02_02_poses.npz", "walk", 120.0, 2.0, "male", True,
           flags=("corrupt", "stored")),
    _Entry("MPI_HDM05/bk/HDM_bk_03-02_01_120_poses.npz", "squat", 120.0, 3.5, "male"),
    _Entry("SFU/0005/0005_Jogging001_poses.npz", "run", 250.0, 2.0, "male", True),
    _Entry("Transitions_mocap/mazen_c3d/walk_turn_poses.npz", "turn", 120.0, 4.0, "male"),
    _Entry("TotalCapture/s1/walking2_poses.npz", "walk", 60.0, 5.0, "male"),
    _Entry("KIT/3/turn_left01_poses.npz", "turn", 100.0, 3.0, "neutral"),
    _Entry("SOMA/soma_subject1/jump_001_poses.npz", "jump", 120.0, 2.5, "female",
           flags=("no_dmpls",)),
    _Entry("BMLrub/rub001/0007_normal_walk1_stageii.npz", "walk", 120.0, 3.0, "male",
           release="smplx", flags=("split", "expression")),
    _Entry("HDM05/dg/HDM_dg_05-02_01_120_stageii.npz", "arm_swing", 120.0, 3.0, "neutral",
           release="smplx", flags=("split_only",)),
    _Entry("HDM05/dg/HDM_dg_01-01_01_120_stageii.npz", "squat", 60.0, 4.0, "female", True,
           release="smplx"),
)

#: shape-only files: (relpath, gender, as_bytes, release)
_DEMO_SHAPES = (
    ("ACCAD/Female1General_c3d/shape.npz", "female", False, "smplh"),
    ("BMLrub/rub001/rub001_stagei.npz", "male", False, "smplx"),
)

#: SMPL-X split keys and their column ranges in the packed (T, 165) poses
_SPLIT = (("root_orient", 0, 3), ("pose_body", 3, 66), ("pose_jaw", 66, 69),
          ("pose_eye", 69, 75), ("pose_hand", 75, 165))


def _smplh_file(motion: dict, rng: np.random.Generator, fps: float, gender: np.ndarray,
                betas: np.ndarray, flags: Sequence[str]) -> dict[str, np.ndarray]:
    """Arrays of an SMPL+H G release ``*_poses.npz``."""
    t = np.arange(len(motion["poses"])) / fps
    out = {"trans": motion["trans"], "gender": gender,
           "mocap_framerate": np.array(fps, dtype=np.float64), "betas": betas}
    if "no_dmpls" not in flags:
        out["dmpls"] = _dmpls(t, rng)
    out["poses"] = motion["poses"]
    if "markers" in flags:
        out.update(_markers(motion, rng))
    return out


def _smplx_file(motion: dict, rng: np.random.Generator, fps: float, gender: np.ndarray,
                betas: np.ndarray, flags: Sequence[str]) -> dict[str, np.ndarray]:
    """Arrays of an SMPL-X N/G release ``*_stageii.npz`` (packed and/or split poses)."""
    poses = motion["poses"]
    out = {"gender": gender, "surface_model_type": np.array("smplx"),
           "mocap_frame_rate": np.array(fps, dtype=np.float64),
           "mocap_time_length": np.array((len(poses) - 1) / fps, dtype=np.float64),
           "trans": motion["trans"]}
    if "split_only" not in flags:
        out["poses"] = poses
    out["betas"] = betas
    out["num_betas"] = np.array(len(betas))
    if "split" in flags or "split_only" in flags:
        out.update({key: np.ascontiguousarray(poses[:, a:b]) for key, a, b in _SPLIT})
    if "expression" in flags:
        out["expression"] = 0.1 * rng.standard_normal((len(poses), 10))
        out["num_expressions"] = np.array(10)
    return out


def _entry_bytes(entry: _Entry, seed: int) -> bytes:
    """The bytes of one demo file; seed makes each entry different but fixed."""
    rng = np.random.default_rng(seed)
    motion = make_motion(entry.kind, entry.fps, entry.seconds, seed, entry.release)
    gender = _gender_array(entry.gender, entry.as_bytes)
    build = _smplh_file if entry.release == "smplh" else _smplx_file
    arrays = build(motion, rng, entry.fps, gender, _betas(rng), entry.flags)
    data = npz_bytes(arrays, compress="stored" not in entry.flags)
    return data[: len(data) // 2] if "corrupt" in entry.flags else data


def _shape_bytes(gender: str, as_bytes: bool, release: str, seed: int) -> bytes:
    """Bytes of a shape-only file (``shape.npz`` or ``*_stagei.npz``)."""
    arrays = {"betas": _betas(np.random.default_rng(seed)),
              "gender": _gender_array(gender, as_bytes)}
    if release == "smplx":
        arrays["surface_model_type"] = np.array("smplx")
    return npz_bytes(arrays, compress=True)


def write_demo_archive(root: str | Path) -> Path:
    """Write the small fixed demo archive under root (about 3 MB); returns root as a Path.

    Holds SMPL+H G files (text and bytes genders; 60, 100, 120, 120.00004577636719 and 250 Hz;
    one with marker keys, one without dmpls, one truncated zip), SMPL-X stage-ii files (packed,
    packed + split, split only), a ``shape.npz`` and a ``*_stagei.npz``. Calling it again
    leaves identical files untouched.
    """
    root = Path(root)
    for i, entry in enumerate(_DEMO):
        _write_atomic(root / entry.relpath, _entry_bytes(entry, seed=1000 + i))
    for i, (rel, gender, as_bytes, release) in enumerate(_DEMO_SHAPES):
        _write_atomic(root / rel, _shape_bytes(gender, as_bytes, release, seed=2000 + i))
    return root


# ------------------------------------------------------------------ benchmark archive

_BENCH_SUBSETS = ("ACCAD", "BMLmovi", "CMU", "KIT", "MPI_HDM05", "SFU", "Transitions_mocap",
                  "TotalCapture")
_BENCH_KINDS = ("walk", "turn", "arm_swing", "squat", "jump", "stand", "run", "walk_long")
_BENCH_GENDERS = ("male", "female", "neutral")
_SUBJECTS_PER_SUBSET = 4


def _derived_seed(*keys: int) -> int:
    """An independent 32-bit seed for a tuple of non-negative integers."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


def _bench_location(i: int) -> tuple[int, int]:
    """(subset index, subject index) of sequence i; fills every subset before reusing one."""
    n = len(_BENCH_SUBSETS)
    return i % n, (i // n) % _SUBJECTS_PER_SUBSET


def write_archive(root: str | Path, num_sequences: int, seconds: float, seed: int = 0,
                  fps_choices: Sequence[float] = (60.0, 100.0, 120.0)) -> Path:
    """Write a larger SMPL+H archive for benchmarks; returns root as a Path.

    num_sequences ``*_poses.npz`` files of `seconds` each (frame rate drawn from fps_choices,
    Hz) spread over a few real subset names with up to 4 subjects each; every subject folder
    also gets a ``shape.npz``. Deterministic in (num_sequences, seconds, seed, fps_choices).
    """
    root = Path(root)
    if num_sequences < 0 or not fps_choices:
        raise ValueError("need num_sequences >= 0 and at least one frame rate")
    for i in range(num_sequences):
        subset_i, subject_i = _bench_location(i)
        subject_seed = _derived_seed(seed, subset_i, subject_i)
        gender = _BENCH_GENDERS[(subset_i + subject_i) % 3]
        as_bytes = bool((subset_i + subject_i) % 2)
        folder = root / _BENCH_SUBSETS[subset_i] / f"subject{subject_i:02d}"
        if i < len(_BENCH_SUBSETS) * _SUBJECTS_PER_SUBSET:
            _write_atomic(folder / "shape.npz", _shape_bytes(gender, as_bytes, "smplh",
                                                             subject_seed))
        seq_seed = _derived_seed(seed, 1_000_003, i)
        rng = np.random.default_rng(seq_seed)
        fps = float(fps_choices[int(rng.integers(len(fps_choices)))])
        kind = _BENCH_KINDS[i % len(_BENCH_KINDS)]
        motion = make_motion(kind, fps, seconds, seq_seed)
        betas = _betas(np.random.default_rng(subject_seed))  # one shape per subject
        arrays = _smplh_file(motion, rng, fps, _gender_array(gender, as_bytes), betas, ())
        _write_atomic(folder / f"{i:05d}_{kind}_poses.npz", npz_bytes(arrays))
    return root
