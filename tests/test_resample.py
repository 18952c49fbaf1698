"""Frame-rate conversion: analytic rotations, identity, lengths, and quaternion properties."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap_pipeline.errors import BadInput
from mocap_pipeline.records import Motion
from mocap_pipeline.resample import (
    apply_fps_override,
    output_length,
    resample,
    sample_positions,
)
from mocap_pipeline.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quat,
    matrix_to_axis_angle,
    quat_slerp,
    quat_to_axis_angle,
)


def motion(poses, fps, trans=None, dmpls=None, subset="CMU", relpath="CMU/01/a_poses.npz"):
    t = poses.shape[0]
    trans = np.zeros((t, 3)) if trans is None else trans
    return Motion(poses=poses, trans=trans, betas=np.zeros(16), dmpls=dmpls, gender="male",
                  fps=fps, model_type="smplh", subset=subset, subject="01", sequence="a",
                  relpath=relpath)


def rotation_angle_between(a, b):
    """Geodesic angle (rad) between rotations given as axis-angle arrays (..., 3)."""
    ra, rb = axis_angle_to_matrix(a), axis_angle_to_matrix(b)
    rel = np.einsum("...ji,...jk->...ik", ra, rb)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(cos, -1, 1))


def test_constant_angular_velocity_matches_analytic_rotation():
    fps_in, fps_out, secs = 120.0, 50.0, 3.0
    t_in = np.arange(int(secs * fps_in) + 1) / fps_in
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(52, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    omega = rng.uniform(0.5, 6.0, size=52)  # rad/s; angles wrap past pi several times
    base = rng.normal(0, 0.5, size=(52, 3))

    def pose_at(t):  # R(t) = R_axis(omega t) @ R_base, as axis-angle (T, 156)
        rot = axis_angle_to_matrix(axes[None] * (omega[None, :, None] * t[:, None, None]))
        return matrix_to_axis_angle(rot @ axis_angle_to_matrix(base)[None]).reshape(len(t), -1)

    out = resample(motion(pose_at(t_in), fps_in), fps_out)
    t_out = np.arange(out.num_frames) / fps_out
    assert out.num_frames == output_length(len(t_in), fps_in, fps_out) == 151
    err = rotation_angle_between(out.poses.reshape(-1, 52, 3), pose_at(t_out).reshape(-1, 52, 3))
    assert err.max() < 1e-6


@pytest.mark.parametrize("only_joints", [None, np.array([0, 5])])
def test_two_key_rotations_meet_on_the_short_arc(only_joints):
    """Hand-computed: +3 rad and -3 rad about one tilted axis are 2 pi - 6 = 0.28 rad apart
    through the half turn, so the midpoint is the rotation by pi about that axis; averaging
    the axis-angle vectors would give no rotation at all. 3 frames at 75 Hz give 50 Hz
    frames at source positions 0 and 1.5 (the midpoint of frames 1 and 2)."""
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    poses = np.zeros((3, 52, 3))
    poses[1, [0, 5]] = 3.0 * axis
    poses[2, [0, 5]] = -3.0 * axis
    out = resample(motion(poses.reshape(3, -1), 75.0), 50.0, only_joints=only_joints)
    assert out.num_frames == 2
    half_turn = np.pi * axis
    for joint in (0, 5):
        got = out.poses[1].reshape(52, 3)[joint]
        assert rotation_angle_between(got, half_turn) < 1e-9


def test_translation_and_dmpls_are_linear():
    fps_in = 100.0
    t = np.arange(301) / fps_in
    trans = np.stack([1.3 * t, -0.2 * t + 1, np.full_like(t, 0.9)], axis=1)
    dmpls = np.stack([t * k for k in range(8)], axis=1)
    out = resample(motion(np.zeros((301, 156)), fps_in, trans=trans, dmpls=dmpls), 50.0)
    t_out = np.arange(out.num_frames) / 50.0
    np.testing.assert_allclose(out.trans[:, 0], 1.3 * t_out, atol=1e-12)
    np.testing.assert_allclose(out.dmpls[:, 3], 3 * t_out, atol=1e-12)


def test_identity_when_rates_equal():
    rng = np.random.default_rng(0)
    m = motion(rng.normal(0, 1, (20, 156)), 50.0)
    out = resample(m, 50.0)
    np.testing.assert_array_equal(out.poses, m.poses)
    assert out.fps == 50.0
    near = resample(motion(m.poses, 50.00004577636719), 50.0)  # AMASS-style float noise
    np.testing.assert_array_equal(near.poses, m.poses)


def sample_times_within(frames: int, fps_in: Fraction, fps_out: int) -> int:
    """Oracle: count the output times k / fps_out (k = 0, 1, ...) that fall within the
    source's duration (frames - 1) / fps_in, in exact fractions."""
    duration = Fraction(frames - 1) / fps_in
    count = 0
    while Fraction(count, fps_out) <= duration:
        count += 1
    return count


@pytest.mark.parametrize("t,fps_in,fps_out,expect", [
    (481, 120, 50, 201),   # 4 s exactly
    (480, 120, 50, 200),   # 3.99 s
    (1001, 250, 50, 201),
    (241, 60, 50, 201),
    (2, 120, 50, 1),
    (2998, "119.88", 50, 1251),  # 2997 intervals at 119.88 Hz: 25 s exactly
    (2997, "119.88", 50, 1250),  # 24.99 s
    (481, "119.88", 50, 201),    # 4.004 s
])
def test_output_length(t, fps_in, fps_out, expect):
    """Hand-computed lengths, and the same count of sample times by a loop."""
    assert sample_times_within(t, Fraction(fps_in), fps_out) == expect
    assert output_length(t, float(Fraction(fps_in)), float(fps_out)) == expect


def test_rates_below_target_refused_unless_allowed():
    m = motion(np.zeros((30, 156)), 30.0)
    with pytest.raises(BadInput, match="allow_upsample"):
        resample(m, 50.0)
    up = resample(m, 50.0, allow_upsample=True)
    assert up.num_frames == output_length(30, 30.0, 50.0)


def test_fps_override_table():
    m = motion(np.zeros((10, 156)), 120.0, subset="TotalCapture", relpath="TotalCapture/s1/a.npz")
    assert apply_fps_override(m, {"TotalCapture": 60.0}).fps == 60.0
    assert apply_fps_override(m, {"TotalCapture": 60.0, "TotalCapture/s1/": 30.0}).fps == 30.0
    assert apply_fps_override(m, {"CMU": 60.0}).fps == 120.0
    assert apply_fps_override(m, None).fps == 120.0


aa_strategy = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None)
@given(a=aa_strategy, b=aa_strategy, w=st.floats(0, 1))
def test_slerp_stays_unit_and_on_geodesic(a, b, w):
    qa, qb = axis_angle_to_quat(a), axis_angle_to_quat(b)
    q = quat_slerp(qa, qb, np.array([w]))
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    total = rotation_angle_between(a, b)
    d0 = rotation_angle_between(a, quat_to_axis_angle(q))
    d1 = rotation_angle_between(quat_to_axis_angle(q), b)
    assert d0 + d1 == pytest.approx(total, abs=1e-6)  # on the shortest arc
    assert d0 == pytest.approx(w * total, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(a=aa_strategy)
def test_axis_angle_round_trip_same_rotation(a):
    back = quat_to_axis_angle(axis_angle_to_quat(a))
    assert np.linalg.norm(back) <= np.pi + 1e-9
    np.testing.assert_allclose(axis_angle_to_matrix(back), axis_angle_to_matrix(a), atol=1e-9)
    np.testing.assert_allclose(matrix_to_axis_angle(axis_angle_to_matrix(a)), back, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(t=st.integers(2, 60), fps_in=st.sampled_from([59.94, 60.0, 100.0, 120.0, 250.0]),
       seed=st.integers(0, 1000))
def test_resample_shapes_and_endpoints(t, fps_in, seed):
    rng = np.random.default_rng(seed)
    m = motion(rng.normal(0, 1, (t, 156)), fps_in, trans=rng.normal(0, 1, (t, 3)),
               dmpls=rng.normal(0, 1, (t, 8)))
    out = resample(m, 50.0)
    n = output_length(t, fps_in, 50.0)
    assert out.poses.shape == (n, 156) and out.trans.shape == (n, 3) and out.dmpls.shape == (n, 8)
    assert np.isfinite(out.poses).all()
    # frame 0 is the source frame 0 (same rotation)
    assert rotation_angle_between(out.poses[0].reshape(52, 3), m.poses[0].reshape(52, 3)).max() \
        < 1e-7
    # last output time never runs past the source duration
    assert (n - 1) / 50.0 <= (t - 1) / fps_in + 1e-9


@pytest.mark.parametrize("t, fps_in, fps_out", [(126, 100.0, 24.0), (451, 100.0, 24.0),
                                                 (241, 120.0, 50.0)])
def test_a_last_frame_at_the_source_end_is_the_source_last_frame(t, fps_in, fps_out):
    """(t - 1) / fps_in * fps_out is a whole number here, so the last output frame falls
    on the source's last frame, and no position lies past it (at 100 -> 24 Hz the product
    j * fps_in / fps_out lands a few 1e-14 past it and must not extrapolate)."""
    rng = np.random.default_rng(t)
    m = motion(rng.normal(0, 1, (t, 156)), fps_in, trans=rng.normal(0, 1, (t, 3)))
    out = resample(m, fps_out)
    positions = sample_positions(t, fps_in, fps_out)
    assert out.num_frames == len(positions) == round((t - 1) / fps_in * fps_out) + 1
    assert positions.max() <= t - 1 and positions[-1] == pytest.approx(t - 1, abs=1e-9)
    np.testing.assert_allclose(out.trans[-1], m.trans[-1], rtol=0, atol=1e-12)
    assert rotation_angle_between(out.poses[-1].reshape(52, 3),
                                  m.poses[-1].reshape(52, 3)).max() < 1e-7


def test_slerp_between_equal_rotations_is_that_rotation():
    """Two equal frames: every in-between frame is the same rotation, finite (a quaternion
    dot product with itself rounds to just above 1, where arccos has no value)."""
    rng = np.random.default_rng(5)
    rot = rng.normal(0, 1.5, (1, 156))
    out = resample(motion(np.repeat(rot, 31, axis=0), 100.0), 30.0)   # 100 -> 30 Hz:
    assert np.isfinite(out.poses).all()                                # frames in between
    same = np.broadcast_to(rot.reshape(1, 52, 3), (len(out.poses), 52, 3))
    assert rotation_angle_between(out.poses.reshape(-1, 52, 3), same).max() < 1e-7


@pytest.mark.parametrize("t,expect", [(481, 201), (241, 101), (1201, 501)])
def test_noisy_stored_rate_gives_nominal_length(t, expect):
    noisy = 120.00004577636719  # how AMASS stores 120 Hz
    assert output_length(t, noisy, 50.0) == expect
    m = resample(motion(np.zeros((t, 156)), noisy), 50.0)
    assert m.num_frames == expect


def test_fps_override_matches_whole_path_components():
    m = motion(np.zeros((10, 156)), 120.0, subset="Transitions_mocap",
               relpath="Transitions_mocap/s1/a_poses.npz")
    assert apply_fps_override(m, {"Transitions": 60.0}).fps == 120.0
    assert apply_fps_override(m, {"Transitions_mocap/s1": 30.0}).fps == 30.0
