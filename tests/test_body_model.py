"""Body-model files: type detection, all betas kept, DMPLs, safe pickles, smplx forward."""

from __future__ import annotations

import pickle
import sys
import types
import warnings

import numpy as np
import pytest

from mocap_pipeline.body import find_model_file, load_body_model
from mocap_pipeline.errors import BodyModelError
from tests.helpers import smplx_forward


@pytest.fixture(scope="module")
def models(model_dir, model_file):
    paths = {t: model_file(t, "female") for t in ("smpl", "smplh", "smplx", "dmpl")}
    paths["root"] = model_dir
    return paths


@pytest.mark.parametrize("model_type,v,k,s", [("smpl", 6890, 24, 10), ("smplh", 6890, 52, 16),
                                              ("smplx", 10475, 55, 16)])
def test_load_detects_type_and_keeps_all_betas(models, model_type, v, k, s):
    m = load_body_model(models[model_type])
    assert (m.model_type, m.num_vertices, m.num_joints, m.num_betas) == (model_type, v, k, s)
    assert m.parents[0] == -1 and (m.parents[1:] < np.arange(1, k)).all()
    assert m.gender == "female"
    with pytest.raises(BodyModelError, match="asked for"):
        load_body_model(models[model_type], model_type="smpl" if model_type != "smpl" else "smplx")


def test_find_model_file_layouts(models, tmp_path):
    root = models["root"]
    assert find_model_file(root, "smplh", "female") == models["smplh"]
    assert find_model_file(root, "smpl", "female") == models["smpl"]
    assert find_model_file(root, "smplx", "female") == models["smplx"]
    (tmp_path / "smplh" / "female").mkdir(parents=True)
    (tmp_path / "smplh" / "female" / "model.npz").symlink_to(models["smplh"])
    with pytest.raises(BodyModelError, match="no smplh model for gender 'male'"):
        find_model_file(tmp_path, "smplh", "male")


@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_smplx_forward_runs_on_each_model(models, model_type):
    m = load_body_model(models[model_type])
    rng = np.random.default_rng(0)
    t = 3
    poses = rng.normal(0, 0.3, (t, 3 * m.num_joints))
    trans = rng.normal(0, 1, (t, 3))
    betas = rng.normal(0, 1, m.num_betas)
    verts, joints = smplx_forward(m, poses, betas, trans)
    assert verts.shape == (t, m.num_vertices, 3) and joints.shape == (t, m.num_joints, 3)
    assert np.isfinite(verts).all()
    # the root joint is rotated in place: its position is the shaped rest root + trans
    np.testing.assert_allclose(joints[:, 0], m.rest_joints(betas)[0] + trans, atol=1e-6)


def test_sixteen_betas_differ_from_ten(models):
    m = load_body_model(models["smplh"])
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.2, (2, 156))
    betas = rng.normal(0, 1.5, 16)
    v16, j16 = smplx_forward(m, poses, betas)
    v10, j10 = smplx_forward(m, poses, betas[:10])
    assert np.abs(v16 - v10).max() > 1e-3  # betas 10..15 change the body
    assert np.abs(j16 - j10).max() > 1e-4


def test_betas_beyond_model_are_an_error(models):
    m = load_body_model(models["smpl"])  # 10 components
    with pytest.raises(BodyModelError, match="16 betas but the model has only 10"):
        smplx_forward(m, np.zeros((1, 72)), np.ones(16))


def test_smplx_forward_matches_plain_lbs(models):
    """smplx's module built from our arrays equals a direct LBS written out here."""
    m = load_body_model(models["smplh"])
    rng = np.random.default_rng(2)
    pose = rng.normal(0, 0.4, (1, 156))
    betas = rng.normal(0, 1, 16)
    verts, _ = smplx_forward(m, pose, betas)
    from mocap_pipeline.rotations import axis_angle_to_matrix

    v_shaped = m.v_template + m.shapedirs @ betas
    j = m.J_regressor @ v_shaped
    rot = axis_angle_to_matrix(pose.reshape(52, 3))
    feat = (rot[1:] - np.eye(3)).reshape(-1)
    v_posed = v_shaped + m.posedirs @ feat
    world = np.zeros((52, 4, 4))
    for i in range(52):
        local = np.eye(4)
        local[:3, :3] = rot[i]
        p = m.parents[i]
        local[:3, 3] = j[i] - (j[p] if p >= 0 else 0)
        world[i] = local if p < 0 else world[p] @ local
    skin = world.copy()
    skin[:, :3, 3] -= np.einsum("kab,kb->ka", world[:, :3, :3], j)
    a = np.einsum("vk,kab->vab", m.weights, skin)
    expect = np.einsum("vab,vb->va", a[:, :3, :3], v_posed) + a[:, :3, 3]
    # smplx's Rodrigues adds 1e-8 to every rotation vector, hence ~1e-8 m, not 1e-12
    np.testing.assert_allclose(verts[0], expect, atol=1e-6)


def test_dmpls_change_the_mesh(models):
    m = load_body_model(models["smplh"], dmpl_path=models["dmpl"])
    assert m.num_dmpls == 8
    poses = np.zeros((2, 156))
    betas = np.zeros(16)
    v0, _ = smplx_forward(m, poses, betas)
    v1, _ = smplx_forward(m, poses, betas, dmpls=np.ones((2, 8)))
    np.testing.assert_allclose(v1 - v0, np.broadcast_to(m.dmpldirs.sum(axis=2), v0.shape),
                               atol=1e-9)


def test_dmpl_shape_mismatch_is_an_error(models, tmp_path):
    bad = tmp_path / "model.npz"
    np.savez(bad, eigvec=np.zeros((100, 3, 8)))
    with pytest.raises(BodyModelError, match="'eigvec' has shape"):
        load_body_model(models["smplh"], dmpl_path=bad)


@pytest.mark.parametrize("drop,needle", [("posedirs", r"missing array\(s\) posedirs"),
                                         ("weights", r"missing array\(s\) weights")])
def test_missing_arrays_are_named(models, tmp_path, drop, needle):
    with np.load(models["smpl"]) as d:
        arrays = {k: d[k] for k in d.files if k != drop}
    p = tmp_path / "SMPL_MALE.npz"
    np.savez(p, **arrays)
    with pytest.raises(BodyModelError, match=needle):
        load_body_model(p)


def test_odd_shapes_are_named(models, tmp_path):
    with np.load(models["smpl"]) as d:
        arrays = {k: d[k] for k in d.files}
    arrays["weights"] = arrays["weights"][:, :20]
    p = tmp_path / "SMPL_MALE.npz"
    np.savez(p, **arrays)
    with pytest.raises(BodyModelError, match="'weights' has shape"):
        load_body_model(p)
    arrays = dict(arrays, posedirs=np.zeros((6890, 3, 100)))
    np.savez(p, **arrays)
    with pytest.raises(BodyModelError, match="'posedirs' has shape"):
        load_body_model(p)


# ---------------------------------------------------------------- chumpy pickles


def _fake_modules():
    """Modules standing in for chumpy and scipy while the test writes a pickle."""
    ch_mod = types.ModuleType("chumpy.ch")

    class Ch:  # how chumpy stores a terminal array: its value in attribute x
        def __init__(self, x):
            self.x = x

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch_mod.Ch = Ch
    sp_mod = types.ModuleType("scipy.sparse._csc")

    class csc_matrix:  # noqa: N801 - the real class name
        def __init__(self, dense):
            cols = [np.nonzero(dense[:, c])[0] for c in range(dense.shape[1])]
            self.indices = np.concatenate(cols).astype(np.int32)
            self.indptr = np.concatenate([[0], np.cumsum([len(c) for c in cols])]).astype(
                np.int32)
            self.data = np.concatenate([dense[c, i] for i, c in enumerate(cols)])
            self._shape = dense.shape
            self.maxprint = 50

    csc_matrix.__module__, csc_matrix.__qualname__ = "scipy.sparse._csc", "csc_matrix"
    sp_mod.csc_matrix = csc_matrix
    return {"chumpy": types.ModuleType("chumpy"), "chumpy.ch": ch_mod,
            "scipy": types.ModuleType("scipy"), "scipy.sparse": types.ModuleType("scipy.sparse"),
            "scipy.sparse._csc": sp_mod}


def _write_chumpy_pickle(npz_path, out_path, protocol=2):
    mods = _fake_modules()
    saved = {k: sys.modules.get(k) for k in mods}
    sys.modules.update(mods)
    try:
        with np.load(npz_path) as d:
            arrays = {k: d[k] for k in d.files if k != "notice"}
        obj = {k: v for k, v in arrays.items()}
        obj["shapedirs"] = mods["chumpy.ch"].Ch(arrays["shapedirs"])
        obj["v_template"] = mods["chumpy.ch"].Ch(arrays["v_template"])
        obj["J_regressor"] = mods["scipy.sparse._csc"].csc_matrix(arrays["J_regressor"])
        if arrays["posedirs"].shape[-1] == 459:  # MANO-merged files carry the hand PCA
            obj["hands_componentsl"] = mods["chumpy.ch"].Ch(np.eye(45))
            obj["hands_meanl"] = np.zeros(45)
        obj["bs_style"] = "lbs"
        obj["bs_type"] = "lrotmin"
        with open(out_path, "wb") as fh:
            pickle.dump(obj, fh, protocol=protocol)
        return arrays
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


@pytest.mark.parametrize("model_type,name,protocol", [
    ("smpl", "basicmodel_f_lbs_10_207_0_v1.1.0.pkl", 0),
    ("smpl", "basicmodel_f_lbs_10_207_0_v1.1.0.pkl", 2),
    ("smplh", "SMPLH_female.pkl", 2),  # MANO-merged SMPL-H pickle
])
def test_chumpy_pickle_loads_without_chumpy(models, tmp_path, model_type, name, protocol):
    pkl = tmp_path / name
    arrays = _write_chumpy_pickle(models[model_type], pkl, protocol)
    assert "chumpy" not in sys.modules
    m = load_body_model(pkl)
    assert m.model_type == model_type and m.gender == "female"
    np.testing.assert_allclose(m.shapedirs, arrays["shapedirs"])
    np.testing.assert_allclose(m.J_regressor, arrays["J_regressor"])
    ref = load_body_model(models[model_type])
    poses = np.zeros((1, 3 * m.num_joints))
    v_pkl, _ = smplx_forward(m, poses, np.ones(m.num_betas))
    v_npz, _ = smplx_forward(ref, poses, np.ones(m.num_betas))
    np.testing.assert_allclose(v_pkl, v_npz, atol=1e-6)


def test_model_pickle_loads_where_numpy_core_is_an_empty_stub(models, tmp_path, monkeypatch):
    """numpy 1.26 ships an empty ``numpy._core`` package (numpy 2 moved ``numpy.core``
    there): once something imports it, the name alone must not send the unpickler to it."""
    pkl = tmp_path / "SMPL_FEMALE.pkl"
    arrays = _write_chumpy_pickle(models["smpl"], pkl, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # numpy 2's numpy.core shim
        assert np.core.multiarray.scalar  # numpy 2: bind the shim's module before the stub
        with monkeypatch.context() as patch:  # numpy itself needs the real one elsewhere
            patch.setattr(np, "_core", types.ModuleType("numpy._core"))
            m = load_body_model(pkl)
    np.testing.assert_allclose(m.shapedirs, arrays["shapedirs"])


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned",))


def test_pickle_naming_other_classes_is_refused(tmp_path):
    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps({"v_template": _Evil()}, protocol=2))
    with pytest.raises(BodyModelError, match="forbidden object .*system"):
        load_body_model(p)
    p.write_bytes(pickle.dumps({"x": types.SimpleNamespace(a=1)}, protocol=2))
    with pytest.raises(BodyModelError, match="forbidden object types.SimpleNamespace"):
        load_body_model(p)


def test_pickled_side_arrays_are_skipped_required_ones_refused(models, tmp_path):
    """Official SMPL-X npz files carry pickled dicts (joint2num, part2num): skip them."""
    with np.load(models["smplx"]) as d:
        arrays = {k: d[k] for k in d.files}
    p = tmp_path / "SMPLX_FEMALE.npz"
    np.savez(p, joint2num=np.array({"pelvis": 0}, dtype=object), **arrays)
    m = load_body_model(p)
    assert m.model_type == "smplx"
    np.savez(p, **dict(arrays, weights=np.array([{}], dtype=object)))
    with pytest.raises(BodyModelError, match="'weights' is stored as pickled"):
        load_body_model(p)
