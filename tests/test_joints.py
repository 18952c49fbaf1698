"""Fast exact joints equal smplx's full forward pass followed by the regressor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocap_pipeline.body import load_body_model
from mocap_pipeline.body.joints import JointRegressor, _rodrigues_cols
from mocap_pipeline.errors import BodyModelError
from mocap_pipeline.records import Motion
from mocap_pipeline.rotations import axis_angle_to_matrix
from tests.helpers import reference_joints

T = 24


@pytest.fixture(scope="module")
def models(load_model):
    return {t: load_model(t, "male", dmpl=t != "smplx") for t in ("smpl", "smplh", "smplx")}


def sparse_regressor(model, num_joints=17, per_joint=6, seed=0):
    """Random non-negative rows on a few vertices near random rest joints (like real ones)."""
    rng = np.random.default_rng(seed)
    rest = model.rest_joints()
    reg = np.zeros((num_joints, model.num_vertices))
    for j in range(num_joints):
        centre = rest[rng.integers(model.num_joints)]
        near = np.argsort(np.linalg.norm(model.v_template - centre, axis=1))[: per_joint * 4]
        vs = rng.choice(near, per_joint, replace=False)
        reg[j, vs] = rng.random(per_joint) + 0.1
    return reg / reg.sum(axis=1, keepdims=True)


def random_inputs(model, seed=1, dmpls=False):
    rng = np.random.default_rng(seed)
    poses = rng.normal(0, 0.4, (T, 3 * model.num_joints))
    poses[:, :3] = rng.normal(0, 1.5, (T, 3))  # any root orientation
    betas = rng.normal(0, 1.5, model.num_betas)  # all of them: 16 for SMPL-H / SMPL-X
    trans = rng.normal(0, 3, (T, 3))
    d = rng.normal(0, 1.0, (T, model.num_dmpls)) if dmpls else None
    return poses, betas, trans, d


CASES = [("smpl", False), ("smpl", True), ("smplh", False), ("smplh", True), ("smplx", False)]


@pytest.mark.parametrize("model_type,use_dmpls", CASES)
def test_equal_to_smplx_float64(models, model_type, use_dmpls):
    model = models[model_type]
    reg = sparse_regressor(model)
    poses, betas, trans, dmpls = random_inputs(model, dmpls=use_dmpls)
    ref = reference_joints(model, reg, poses, betas, trans, dmpls)
    fast = JointRegressor(model, reg, dtype=torch.float64).evaluate(poses, betas, trans, dmpls)
    assert np.abs(fast - ref).max() <= 1e-5


@pytest.mark.parametrize("model_type,use_dmpls", CASES)
def test_equal_to_smplx_float32(models, model_type, use_dmpls):
    model = models[model_type]
    reg = sparse_regressor(model, seed=3)
    poses, betas, trans, dmpls = random_inputs(model, seed=4, dmpls=use_dmpls)
    ref = reference_joints(model, reg, poses, betas, trans, dmpls)
    fast = JointRegressor(model, reg, dtype=torch.float32).evaluate(poses, betas, trans, dmpls)
    assert fast.dtype == np.float32
    assert np.abs(fast - ref).max() <= 1e-4


def test_dense_regressor_and_kinematic_mixture(models):
    """A dense row (every vertex) and skeleton-joint mixtures are exact too."""
    model = models["smplh"]
    rng = np.random.default_rng(5)
    vw = np.zeros((3, model.num_vertices))
    vw[0] = rng.random(model.num_vertices)
    vw[0] /= vw[0].sum()
    kw = np.zeros((3, model.num_joints))
    kw[1, [1, 2]] = 0.5     # midpoint of the hips
    kw[2, 15] = 0.3         # head joint mixed with a vertex
    vw[2, 100] = 0.7

    class Reg:
        vertex_weights, kinematic_weights = vw, kw

    poses, betas, trans, dmpls = random_inputs(model, seed=6, dmpls=True)
    ref = reference_joints(model, Reg, poses, betas, trans, dmpls)
    fast = JointRegressor(model, Reg, dtype=torch.float64).evaluate(poses, betas, trans, dmpls)
    assert np.abs(fast - ref).max() <= 1e-5


def test_joints_of_a_motion_and_chunking(models):
    model = models["smplh"]
    reg = sparse_regressor(model, seed=7)
    poses, betas, trans, dmpls = random_inputs(model, seed=8, dmpls=True)
    m = Motion(poses=poses, trans=trans, betas=betas, dmpls=dmpls, gender="male", fps=50.0,
               model_type="smplh", subset="S", subject="s", sequence="q", relpath="S/s/q.npz")
    whole = JointRegressor(model, reg, dtype=torch.float64).joints(m)
    chunked = JointRegressor(model, reg, dtype=torch.float64, chunk_frames=5).joints(m)
    np.testing.assert_allclose(whole, chunked, atol=1e-12)
    assert whole.shape == (T, 17, 3)
    with pytest.raises(BodyModelError, match="smplx motion cannot use the smplh model"):
        JointRegressor(model, reg).joints(m.replace(model_type="smplx"))


def test_sparsity_plan_keeps_only_needed_bones(models):
    model = models["smplh"]
    rest = model.rest_joints()
    # one row on vertices near the left knee: no finger bones or arm chain needed
    knee = np.argsort(np.linalg.norm(model.v_template - rest[4], axis=1))[:6]
    reg = np.zeros((1, model.num_vertices))
    reg[0, knee] = 1 / 6
    plan = JointRegressor(model, reg).plan
    assert set(plan.bones.tolist()) <= {0, 1, 3, 4, 6, 7, 2, 5, 9}
    assert not set(plan.bones.tolist()) & set(range(22, 52))


def test_extra_zero_betas_accepted_nonzero_refused(models):
    model = models["smpl"]  # 10 shape components
    reg = sparse_regressor(model)
    jr = JointRegressor(model, reg, dtype=torch.float64)
    poses = np.zeros((2, 72))
    b16 = np.zeros(16)
    b16[:10] = 0.5
    np.testing.assert_allclose(jr.evaluate(poses, b16), jr.evaluate(poses, b16[:10]))
    b16[12] = 1.0
    with pytest.raises(BodyModelError, match="16 betas but the model has only 10"):
        jr.evaluate(poses, b16)


def test_frames_last_rodrigues_matches_numpy():
    rng = np.random.default_rng(9)
    aa = rng.normal(0, 2, (100, 3))
    aa[:5] *= 1e-7  # near-zero angles: the Taylor branch
    got = _rodrigues_cols(torch.as_tensor(aa.T[None])).numpy()[0].T.reshape(100, 3, 3)
    np.testing.assert_allclose(got, axis_angle_to_matrix(aa), atol=1e-12)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu(models):
    model = models["smplh"]
    reg = sparse_regressor(model)
    poses, betas, trans, dmpls = random_inputs(model, dmpls=True)
    cpu = JointRegressor(model, reg, dtype=torch.float64).evaluate(poses, betas, trans, dmpls)
    gpu = JointRegressor(model, reg, dtype=torch.float64, device="cuda").evaluate(
        poses, betas, trans, dmpls)
    assert np.abs(cpu - gpu).max() <= 1e-9


def test_joints_ignore_rotations_outside_needed_joints(models):
    """Partial resampling relies on this: unneeded joints never change the result."""
    from mocap_pipeline.resample import resample

    model = models["smplh"]
    reg = sparse_regressor(model, seed=11)
    jr = JointRegressor(model, reg, dtype=torch.float64)
    assert len(jr.needed_joints) < model.num_joints
    poses, betas, trans, dmpls = random_inputs(model, seed=12, dmpls=True)
    m = Motion(poses=poses, trans=trans, betas=betas, dmpls=dmpls, gender="male", fps=120.0,
               model_type="smplh", subset="S", subject="s", sequence="q", relpath="S/s/q.npz")
    full = jr.joints(resample(m, 50.0))
    part = resample(m, 50.0, only_joints=jr.needed_joints)
    np.testing.assert_array_equal(jr.joints(part), full)
    others = np.setdiff1d(np.arange(model.num_joints), jr.needed_joints)
    assert not part.poses.reshape(-1, model.num_joints, 3)[:, others].any()


def test_smplx_expression_is_exact(models, tmp_path):
    """A SMPL-X file with expression blend shapes (the v1.0 layout: 10 shape + 10
    expression components): joints with expressions equal smplx's."""
    src = models["smplx"]
    with np.load(src.path) as d:
        arrays = {k: d[k] for k in d.files}
    sd = arrays["shapedirs"]
    # 10 shape + 10 expression components; the synthetic fields stand in for the face
    arrays["shapedirs"] = np.concatenate([sd[:, :, :10], sd[:, :, 6:16]], axis=2)
    path = tmp_path / "SMPLX_MALE.npz"
    np.savez(path, **arrays)
    model = load_body_model(path)
    assert (model.num_betas, model.exprdirs.shape[2]) == (10, 10)
    reg = sparse_regressor(model, seed=13)
    poses, betas, trans, _ = random_inputs(model, seed=14)
    expression = np.random.default_rng(15).normal(0, 1.5, (T, 10))
    ref = reference_joints(model, reg, poses, betas, trans, expression=expression)
    jr = JointRegressor(model, reg, dtype=torch.float64)
    fast = jr.evaluate(poses, betas, trans, expression=expression)
    assert np.abs(fast - ref).max() <= 1e-5
    assert np.abs(fast - jr.evaluate(poses, betas, trans)).max() > 1e-4  # it matters


def test_subject_template_is_exact(models):
    """SMPL-X stageii files may carry the subject's own v_template: it replaces the model's."""
    model = models["smplx"]
    reg = sparse_regressor(model, seed=16)
    poses, betas, trans, _ = random_inputs(model, seed=17)
    rng = np.random.default_rng(18)
    template = model.v_template * 1.05 + rng.normal(0, 0.003, model.v_template.shape)
    ref = reference_joints(model, reg, poses, betas, trans, v_template=template)
    jr = JointRegressor(model, reg, dtype=torch.float64)
    fast = jr.evaluate(poses, betas, trans, v_template=template)
    assert np.abs(fast - ref).max() <= 1e-5
    assert np.abs(fast - jr.evaluate(poses, betas, trans)).max() > 1e-3
    with pytest.raises(BodyModelError, match="subject template has shape"):
        jr.evaluate(poses, betas, trans, v_template=template[:100])
