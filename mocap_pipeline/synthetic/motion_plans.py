"""Motion plans of the synthetic archive: body joint-angle curves and a floor path per kind.

Model frame: y up, the body faces +z, its left side is +x; local joint rotations are
Euler angles (radians) in the parent's frame, turned into axis-angle by ``motion.py``.
World: z up, floor near z = 0, metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..skeleton import NUM_BODY
from .curves import keyframes, mirror, relu, set_pair, smoothstep, vec

KINDS = ("walk", "turn", "arm_swing", "squat", "jump", "stand", "run", "walk_long", "circle",
         "wander")
GRAVITY = 9.81  # m/s^2

# SMPL kinematic joint ids (0..21 are shared by SMPL, SMPL+H and SMPL-X)
(PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3, L_FOOT,
 R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER, L_ELBOW, R_ELBOW, L_WRIST,
 R_WRIST) = range(22)

# Rough rest skeleton (metres, model frame) used only to place the pelvis over the feet.
ROOT_OFFSET_WORLD = np.array([0.0, -0.22, 0.028])  # J0, added to trans unrotated (see above)
HIP_DROP = 0.09  # pelvis joint -> hip joint, straight down
THIGH = 0.38  # hip -> knee
SHIN = 0.40  # knee -> ankle
ANKLE_HEIGHT = 0.08  # ankle joint above the floor when the foot is flat
STANDING_ARM = 1.2  # rad about z that lowers a T-pose arm to the side
# ------------------------------------------------------------------ motion plans


@dataclass
class Plan:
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
    set_pair(e, L_KNEE, R_KNEE, vec(0.06))
    set_pair(e, L_HIP, R_HIP, vec(-0.06, 0.0, 0.03))
    set_pair(e, L_SHOULDER, R_SHOULDER, vec(0.0, 0.0, -STANDING_ARM))
    set_pair(e, L_ELBOW, R_ELBOW, vec(0.0, -0.25, 0.0))
    set_pair(e, L_WRIST, R_WRIST, vec(0.0, 0.0, -0.1))
    return e


def _flatten_feet(e: np.ndarray, amount: float = 1.0) -> None:
    """Turn the ankles so the feet stay (partly) parallel to the floor despite hip/knee bend."""
    for hip, knee, ankle in ((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE)):
        e[:, ankle, 0] -= amount * (e[:, PELVIS, 0] + e[:, hip, 0] + e[:, knee, 0])


def _start(rng: np.random.Generator) -> tuple[float, np.ndarray]:
    """Seeded heading (rad) and floor position (2,) m within a few metres of the origin."""
    return float(rng.uniform(-np.pi, np.pi)), rng.uniform(-2.0, 2.0, size=2)


def heading_dir(facing: np.ndarray) -> np.ndarray:
    """Unit floor vectors (T, 2) of the headings (T,) rad."""
    return np.stack([np.cos(facing), np.sin(facing)], axis=-1)


def left_dir(facing: np.ndarray) -> np.ndarray:
    """Unit floor vectors (T, 2) to the body's left (heading turned +90 deg)."""
    return np.stack([-np.sin(facing), np.cos(facing)], axis=-1)


def _integrate_path(start: np.ndarray, speed: np.ndarray, facing: np.ndarray,
                    dt: float) -> np.ndarray:
    """Floor positions (T, 2) m from speed (T,) m/s along facing (T,) rad (trapezoid rule)."""
    vel = speed[:, None] * heading_dir(facing)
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
                amp_scale: float = 1.0, env: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Joint angles of a gait that starts from standing.

    env: (T,) in [0, 1], how much of the gait is on (0: standing); default a ramp from
    standing over ``style.ramp`` seconds. Returns euler (T, 22, 3) rad, the left leg's
    stride fraction u (T,) in [0, 1), the envelope (T,) and the steady speed (m/s) at
    which the stance foot stays put.
    """
    freq = rng.uniform(*style.cadence)
    amp = rng.uniform(*style.hip_amp) * amp_scale
    u_left = np.mod(freq * t + rng.uniform(0.0, 1.0), 1.0)
    u_right = np.mod(u_left + 0.5, 1.0)
    if env is None:
        env = smoothstep(t / style.ramp)
    e = _standing_euler(len(t))
    thigh = {}
    for side, u, hip_j, knee_j in (("l", u_left, L_HIP, L_KNEE), ("r", u_right, R_HIP, R_KNEE)):
        e[:, hip_j, 0], e[:, knee_j, 0] = _leg_wave(u, amp, style, env)
        thigh[side] = env * _thigh_profile(u, style.duty)  # > 0: thigh forward
    twist = thigh["l"] - thigh["r"]  # > 0: left leg ahead
    # the pelvis yaws with the forward leg (left ahead: turned right), the chest against it
    e[:, PELVIS] = vec(style.lean * env, -0.04 * twist, 0.03 * env * np.cos(4 * np.pi * u_left))
    e[:, SPINE3, 1] = 0.03 * twist
    e[:, HEAD, 0] = -0.5 * style.lean * env  # keep the gaze level
    # each arm swings with the opposite leg (shoulder x < 0 is forward)
    arm_l, arm_r = -style.arm_amp * thigh["r"], -style.arm_amp * thigh["l"]
    set_pair(e, L_SHOULDER, R_SHOULDER, vec(arm_l, 0.0, -STANDING_ARM),
              vec(arm_r, 0.0, -STANDING_ARM))
    elbow = -(0.25 + (style.elbow - 0.25) * env)
    # an elbow straightens a little while its arm swings back
    set_pair(e, L_ELBOW, R_ELBOW, vec(0.0, elbow + 0.4 * relu(arm_l)),
              vec(0.0, elbow + 0.4 * relu(arm_r)))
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
    down_l, ahead_l = leg_offsets(pitch, e[:, L_HIP, 0], e[:, L_KNEE, 0])
    down_r, ahead_r = leg_offsets(pitch, e[:, R_HIP, 0], e[:, R_KNEE, 0])
    back = -np.where(down_l >= down_r, np.gradient(ahead_l, dt), np.gradient(ahead_r, dt))
    return np.clip(back, 0.7 * steady, 1.3 * steady)


def _gait_plan(t: np.ndarray, rng: np.random.Generator, style: _GaitStyle,
               facing: np.ndarray, start: np.ndarray, amp_scale: float = 1.0,
               env: np.ndarray | None = None) -> Plan:
    """A gait along the (time-varying) heading facing (T,) rad from start (2,) m; env as in
    ``_gait_euler``."""
    e, u_left, env, speed = _gait_euler(t, rng, style, amp_scale, env)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    path = _integrate_path(start, _stance_speed(e, speed * env, dt), facing, dt)
    # the pelvis shifts over the stance leg: most to the left at the left mid-stance
    sway = 0.02 * env * np.cos(2 * np.pi * (u_left - 0.5 * style.duty))
    # highest in the flight phases, centred between one foot's lift-off and the other's strike
    flight = 0.5 + 0.5 * np.cos(4 * np.pi * (u_left - 0.25 - 0.5 * style.duty))
    lift = style.bounce * env * flight
    turn_rate = np.gradient(facing, dt) if len(t) > 1 else np.zeros_like(t)
    e[:, PELVIS, 2] -= 0.08 * np.clip(turn_rate * speed, -2.0, 2.0)  # lean into a turn
    return Plan(e, facing, path, lift, planted=False, lateral=sway)


def _walk(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Walk at about 1-1.4 m/s with a gentle seeded drift of the heading."""
    h0, start = _start(rng)
    facing = h0 + rng.uniform(-0.15, 0.15) * t / max(t[-1], 1e-9)
    return _gait_plan(t, rng, _WALK, facing, start)


def _walk_long(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """A straight walk whose path is centred near the origin (long sequences stay in view)."""
    h0, start = _start(rng)
    facing = np.full_like(t, h0)
    plan = _gait_plan(t, rng, _WALK, facing, np.zeros(2))
    centre = 0.5 * (plan.base_xy[0] + plan.base_xy[-1])
    plan.base_xy += 0.25 * start - centre
    return plan


def _run(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Jog at about 2.5-3.5 m/s with flight phases (small pelvis bounce)."""
    h0, start = _start(rng)
    return _gait_plan(t, rng, _RUN, np.full_like(t, h0), start)


def _turn(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Slow walk that turns by 90-180 deg (seeded side) in the middle of the sequence."""
    h0, start = _start(rng)
    delta = rng.choice([-1.0, 1.0]) * rng.uniform(np.pi / 2, np.pi)
    t_end = max(t[-1], 1e-9)
    facing = h0 + delta * smoothstep((t / t_end - 0.2) / 0.6)
    plan = _gait_plan(t, rng, _WALK, facing, start, amp_scale=0.7)
    look = np.sign(delta) * 0.3 * np.sin(np.pi * np.clip(t / t_end - 0.1, 0.0, 0.6) / 0.6)
    plan.euler[:, NECK, 1] += look  # the head leads the turn
    return plan


def _circle(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Walk round a circle of 1.5-3 m radius (seeded side), as in a capture studio."""
    h0, start = _start(rng)
    radius = rng.uniform(1.5, 3.0)
    rate = rng.choice([-1.0, 1.0]) * _NOMINAL_WALK_SPEED / radius  # rad/s once under way
    env = smoothstep(t / _WALK.ramp)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    facing = h0 + rate * np.concatenate([[0.0], np.cumsum(0.5 * (env[1:] + env[:-1]) * dt)])
    return _gait_plan(t, rng, _WALK, facing, start, env=env)


#: walking speed the path planners assume (m/s); the gait's own is 1.0-1.4
_NOMINAL_WALK_SPEED = 1.2
#: half-width (m) of the square floor area a wandering subject keeps to (a mocap studio)
_STUDIO_HALF_M = 3.0


def _wander_keys(rng: np.random.Generator, t_end: float) -> tuple[list[float], list[float],
                                                                  list[float]]:
    """Keyframe times (s), headings (rad) and gait envelope (0 stand, 1 walk) of a walk
    with turns and standing phases that stays within about +-_STUDIO_HALF_M of its start.

    Straight legs of 2-6 s (shorter where the studio's edge is nearer) alternate with
    turns, now and then after a stop of 1.5-4 s; a turn heads back towards the start when
    the planned position is near the edge, else turns a seeded 60-150 deg either way.
    """
    times, heading, gait = [0.0], [float(rng.uniform(-np.pi, np.pi))], [0.0]
    pos, clock = np.zeros(2), 0.0
    while clock < t_end:
        ahead = np.array([math.cos(heading[-1]), math.sin(heading[-1])])
        walk = min(rng.uniform(2.0, 6.0), max(1.0, _to_edge(pos, ahead) - 1.5)
                   / _NOMINAL_WALK_SPEED)
        pos = pos + _NOMINAL_WALK_SPEED * walk * ahead
        clock += walk
        times.append(clock)
        heading.append(heading[-1])
        gait.append(1.0)
        if rng.uniform() < 0.3:  # slow down within 0.8 s, then stand for a while
            for pause in (0.8, rng.uniform(1.5, 4.0)):
                clock += pause
                times.append(clock)
                heading.append(heading[-1])
                gait.append(0.0)
        if np.abs(pos).max() > _STUDIO_HALF_M - 1.5:
            back = math.atan2(-pos[1], -pos[0]) + rng.uniform(-0.4, 0.4)
            turn = (back - heading[-1] + np.pi) % (2 * np.pi) - np.pi
        else:
            turn = rng.choice([-1.0, 1.0]) * rng.uniform(np.pi / 3, 5 * np.pi / 6)
        duration = 1.0 + abs(turn) / np.pi  # turning takes 1-2 s while walking on
        middle = heading[-1] + 0.5 * turn
        pos = pos + 0.6 * _NOMINAL_WALK_SPEED * duration * np.array([math.cos(middle),
                                                                    math.sin(middle)])
        clock += duration
        times.append(clock)
        heading.append(heading[-1] + turn)
        gait.append(1.0)
    return times, heading, gait


def _to_edge(pos: np.ndarray, ahead: np.ndarray) -> float:
    """Distance (m) from pos (2,) along the unit vector ahead (2,) to the studio's edge."""
    limits = [(np.sign(a) * _STUDIO_HALF_M - p) / a for p, a in zip(pos, ahead, strict=True)
              if abs(a) > 1e-9]
    return float(max(0.0, min(limits)))


def _wander(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Walking with turns and standing phases within a studio-sized floor area."""
    _, start = _start(rng)
    times, heading, gait = _wander_keys(rng, float(t[-1]))
    env = keyframes(t, times, gait) * smoothstep(t / _WALK.ramp)
    facing = keyframes(t, times, heading)
    plan = _gait_plan(t, rng, _WALK, facing, start, env=env)
    turn_rate = np.gradient(facing, t) if len(t) > 1 else np.zeros_like(t)
    plan.euler[:, NECK, 1] += 0.25 * np.tanh(turn_rate)  # the head leads each turn
    return plan


def _still_plan(t: np.ndarray, rng: np.random.Generator, e: np.ndarray) -> Plan:
    """A planted plan at a seeded spot and heading for the angles e (T, 22, 3)."""
    h0, start = _start(rng)
    return Plan(e, np.full_like(t, h0), np.tile(start, (len(t), 1)), np.zeros_like(t))


def _stand(t: np.ndarray, rng: np.random.Generator) -> Plan:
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


def _arm_swing(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Standing arm exercise: alternating lateral raises and forward/back swings."""
    e = _standing_euler(len(t))
    w = 2 * np.pi * rng.uniform(0.5, 0.8) * t
    raise_amp, swing_amp = rng.uniform(1.0, 1.4), rng.uniform(0.5, 0.8)
    for joint, shift in ((L_SHOULDER, 0.0), (R_SHOULDER, np.pi)):
        lift = raise_amp * (0.5 - 0.5 * np.cos(w + shift))
        # the forward swing passes zero whenever the arm hangs down, for both arms
        swing = -swing_amp * np.sin(0.5 * (w + shift)) * smoothstep(t / 0.5)
        angles = vec(swing, 0.0, -STANDING_ARM + lift)
        e[:, joint] = angles if joint == L_SHOULDER else mirror(angles)
    e[:, SPINE3, 1] = 0.1 * np.sin(0.5 * w)
    bounce = 0.05 * (0.5 - 0.5 * np.cos(2 * w))
    set_pair(e, L_KNEE, R_KNEE, vec(0.06 + 2 * bounce))
    set_pair(e, L_HIP, R_HIP, vec(-0.06 - bounce, 0.0, 0.03))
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
    set_pair(e, L_HIP, R_HIP, vec(thigh - lean, 0.0, 0.03 + 0.12 * depth))
    set_pair(e, L_KNEE, R_KNEE, vec(0.06 + shin - thigh))
    set_pair(e, L_ANKLE, R_ANKLE, vec(-shin - 0.06))
    e[:, SPINE1, 0] = 0.12 * depth
    e[:, NECK, 0] = -0.2 * depth  # look ahead, not at the floor
    e[:, HEAD, 0] = -0.15 * depth


def _squat(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Repeated squats from standing, seeded depth and tempo."""
    e = _standing_euler(len(t))
    depth = rng.uniform(0.85, 1.0) * (0.5 - 0.5 * np.cos(2 * np.pi * t / rng.uniform(1.8, 2.4)))
    _crouch(e, depth)
    arms = vec(-1.1 * depth, 0.0, -STANDING_ARM)  # arms forward for balance
    set_pair(e, L_SHOULDER, R_SHOULDER, arms)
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


def _jump(t: np.ndarray, rng: np.random.Generator) -> Plan:
    """Counter-movement jumps: crouch, push, ballistic flight, landing, recovery."""
    keys = _jump_keys(rng, float(t[-1]))
    e = _standing_euler(len(t))
    _crouch(e, keyframes(t, keys["times"], keys["depth"]))
    arm = keyframes(t, keys["times"], keys["arm"])
    set_pair(e, L_SHOULDER, R_SHOULDER, vec(arm, 0.0, -STANDING_ARM + 0.3 * relu(-arm)))
    toes = keyframes(t, keys["times"], keys["toes"])
    e[:, L_ANKLE, 0] += toes
    e[:, R_ANKLE, 0] += toes
    plan = _still_plan(t, rng, e)
    forward = np.zeros_like(t)
    for t_off, flight, dist in zip(keys["takeoff"], keys["flight"], keys["dist"], strict=True):
        tau = np.clip(t - t_off, 0.0, flight)
        plan.lift += 0.5 * GRAVITY * tau * (flight - tau)  # ballistic: v0 = g * flight / 2
        forward += dist * tau / flight
    plan.base_xy += forward[:, None] * heading_dir(plan.facing)
    return plan


BUILDERS: dict[str, Callable[[np.ndarray, np.random.Generator], Plan]] = {
    "walk": _walk, "turn": _turn, "arm_swing": _arm_swing, "squat": _squat, "jump": _jump,
    "stand": _stand, "run": _run, "walk_long": _walk_long, "circle": _circle,
    "wander": _wander,
}


def leg_offsets(pitch: np.ndarray, hip: np.ndarray,
                 knee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ankle below and ahead of the pelvis (m) in a planar leg model. Inputs (T,) rad about x.

    A rotation c about model x turns the down vector (0, -1, 0) into (0, -cos c, -sin c), so a
    segment of length L drops L cos(c) and moves L sin(-c) forward.
    """
    segments = ((HIP_DROP, pitch), (THIGH, pitch + hip), (SHIN, pitch + hip + knee))
    down = sum(length * np.cos(c) for length, c in segments)
    ahead = sum(-length * np.sin(c) for length, c in segments)
    return down, ahead
