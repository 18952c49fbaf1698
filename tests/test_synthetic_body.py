"""Synthetic SMPL / SMPL-H / SMPL-X / DMPL files: layout, geometry, and smplx compatibility."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import smplx
import torch
from smplx.joint_names import JOINT_NAMES
from smplx.lbs import lbs
from smplx.utils import Struct

from mocap_pipeline import skeleton, synthetic

CASES = [("smpl", "male"), ("smplh", "female"), ("smplx", "neutral")]
SIZES = {"smpl": (6890, 24, 10), "smplh": (6890, 52, 16), "smplx": (10475, 55, 16)}
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
SMPLX_EXTRAS = {
    "lmk_faces_idx": ((51,), np.int64),
    "lmk_bary_coords": ((51, 3), np.floating),
    "dynamic_lmk_faces_idx": ((79, 17), np.int64),
    "dynamic_lmk_bary_coords": ((79, 17, 3), np.floating),
    "hands_componentsl": ((45, 45), np.floating),
    "hands_componentsr": ((45, 45), np.floating),
    "hands_meanl": ((45,), np.floating),
    "hands_meanr": ((45,), np.floating),
}
RELATIVE_PATHS = {
    ("smpl", "male"): "smpl/SMPL_MALE.npz",
    ("smplh", "female"): "smplh/female/model.npz",
    ("smplx", "neutral"): "smplx/SMPLX_NEUTRAL.npz",
}


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:  # the project's loader refuses pickles too
        return {k: data[k] for k in data.files}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def root(model_dir) -> Path:
    return model_dir


@pytest.fixture(scope="module")
def files(model_file) -> dict[tuple[str, str], Path]:
    """The session's written file of each case (writing is the slow part)."""
    return {case: model_file(*case) for case in CASES}


@pytest.fixture(scope="module")
def arrays(files) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    return {case: _load(path) for case, path in files.items()}


def _expected_layout(model_type: str) -> dict[str, tuple[tuple[int, ...], type]]:
    v, k, s = SIZES[model_type]
    layout = {
        "notice": ((), np.str_),
        "v_template": ((v, 3), np.floating),
        "f": (None, np.uint32),
        "shapedirs": ((v, 3, s), np.floating),
        "posedirs": ((v, 3, 9 * (k - 1)), np.floating),
        "J_regressor": ((k, v), np.floating),
        "weights": ((v, k), np.floating),
        "kintree_table": ((2, k), np.uint32),
    }
    if model_type == "smplx":
        layout.update(SMPLX_EXTRAS)
    return layout


def _parents(a: dict) -> np.ndarray:
    p = a["kintree_table"][0].astype(np.int64)
    p[0] = -1
    return p


def _descendants(parents: np.ndarray, joint: int) -> list[int]:
    out = [joint]
    for k in range(joint + 1, len(parents)):
        if parents[k] in out:
            out.append(k)
    return out


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(V,) distance from points p (V,3) to the segment a-b (3,)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _bone_distances(verts: np.ndarray, joints: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(V, K) distance to each bone: joint k to each child, or the joint itself for leaves."""
    out = np.full((len(verts), len(joints)), np.inf)
    for k in range(len(joints)):
        children = np.flatnonzero(parents == k)
        ends = [joints[c] for c in children] or [joints[k]]
        for end in ends:
            out[:, k] = np.minimum(out[:, k], _segment_distance(verts, joints[k], end))
    return out


# --------------------------------------------------------------------------- file layout


@pytest.mark.parametrize("case", CASES)
def test_file_has_the_real_keys_shapes_and_dtypes(case, files, arrays, root):
    model_type = case[0]
    assert files[case] == root / RELATIVE_PATHS[case]
    a = arrays[case]
    layout = _expected_layout(model_type)
    assert set(a) == set(layout)
    for key, (shape, dtype) in layout.items():
        if shape is not None:
            assert a[key].shape == shape, key
        assert np.issubdtype(a[key].dtype, dtype), (key, a[key].dtype)
    assert a["f"].ndim == 2 and a["f"].shape[1] == 3
    assert "SYNTHETIC" in str(a["notice"]) and "not SMPL" in str(a["notice"])
    k = SIZES[model_type][1]
    assert a["kintree_table"][0, 0] == 4294967295
    np.testing.assert_array_equal(a["kintree_table"][1], np.arange(k))


@pytest.mark.parametrize("case", CASES)
def test_writing_twice_gives_identical_bytes(case, files, tmp_path):
    again = synthetic.write_body_model(tmp_path, *case)
    assert _sha256(again) == _sha256(files[case])
    assert not list(again.parent.glob("*.tmp")), "temporary file left behind"


def test_kinematic_trees_follow_the_smpl_family():
    np.testing.assert_array_equal(skeleton.parents("smpl"), SMPL_PARENTS)
    finger = lambda wrist, first: [wrist, first, first + 1]  # noqa: E731
    left = sum((finger(20, 22 + 3 * f) for f in range(5)), [])
    right = sum((finger(21, 37 + 3 * f) for f in range(5)), [])
    np.testing.assert_array_equal(skeleton.parents("smplh"), SMPL_PARENTS[:22] + left + right)
    left_x = sum((finger(20, 25 + 3 * f) for f in range(5)), [])
    right_x = sum((finger(21, 40 + 3 * f) for f in range(5)), [])
    np.testing.assert_array_equal(skeleton.parents("smplx"),
                                  SMPL_PARENTS[:22] + [15, 15, 15] + left_x + right_x)
    # names as in the installed smplx package (which calls the eyes *_smplhf)
    names = [n.replace("_smplhf", "") for n in JOINT_NAMES[:55]]
    assert list(skeleton.joint_names("smplx")) == names


def test_bad_arguments_are_rejected(tmp_path):
    with pytest.raises(ValueError):
        synthetic.write_body_model(tmp_path, "smpl+h", "male")
    with pytest.raises(ValueError):
        synthetic.write_body_model(tmp_path, "smpl", "MALE")
    with pytest.raises(ValueError):
        synthetic.write_dmpl(tmp_path, "other")


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("case", CASES)
def test_template_has_human_proportions_in_the_smpl_frame(case, arrays):
    a = arrays[case]
    v = a["v_template"]
    joints = a["J_regressor"] @ v
    names = skeleton.joint_names(case[0])
    j = {n: joints[names.index(n)] for n in names}
    assert 1.55 < v[:, 1].max() - v[:, 1].min() < 1.9
    assert -1.22 < v[:, 1].min() < -1.13 and 0.49 < v[:, 1].max() < 0.57
    assert -0.25 <= j["pelvis"][1] <= -0.2
    for part in ("hip", "shoulder", "knee", "elbow", "wrist", "ankle"):
        assert j[f"left_{part}"][0] > 0 > j[f"right_{part}"][0], part
    assert 0.15 < j["left_hip"][0] - j["right_hip"][0] < 0.2
    assert 0.33 < j["left_shoulder"][0] - j["right_shoulder"][0] < 0.42
    assert 1.55 < v[:, 0].max() - v[:, 0].min() < 1.85  # T-pose arm span
    assert j["left_foot"][2] > j["left_ankle"][2]  # toes point forward (+z)
    assert j["head"][1] > j["neck"][1] > j["spine3"][1] > j["pelvis"][1] > j["left_knee"][1]


@pytest.mark.parametrize("case", CASES)
def test_joint_regressor_is_local_and_exact(case, arrays):
    a = arrays[case]
    reg = a["J_regressor"]
    assert reg.min() >= 0.0
    np.testing.assert_allclose(reg.sum(axis=1), 1.0, atol=1e-9)
    assert ((reg > 0).sum(axis=1) <= 12).all()
    intended = synthetic.intended_joints(*case)
    np.testing.assert_allclose(reg @ a["v_template"], intended, atol=1e-3)


@pytest.mark.parametrize("case", CASES)
def test_skinning_weights_are_sparse_and_near_their_bone(case, arrays):
    a = arrays[case]
    w, v = a["weights"], a["v_template"]
    assert w.min() >= 0.0
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert ((w > 1e-3).sum(axis=1) <= 3).all()
    dist = _bone_distances(v, a["J_regressor"] @ v, _parents(a))
    main = dist[np.arange(len(v)), w.argmax(axis=1)]
    assert main.max() < 0.2  # metres from the vertex to its main bone
    assert (main - dist.min(axis=1)).max() < 0.1


@pytest.mark.parametrize("case", CASES)
def test_faces_form_closed_outward_surfaces(case, arrays):
    a = arrays[case]
    v, f = a["v_template"], a["f"].astype(np.int64)
    assert f.min() >= 0 and f.max() < len(v)
    assert np.unique(f).size == len(v)  # every vertex is on the surface
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.linalg.norm(cross, axis=1).min() > 1e-8  # no degenerate triangles
    volume = np.einsum("ij,ij->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6
    assert 0.04 < volume < 0.1  # m^3 of a ~70 kg adult (overlapping parts count twice)


def test_male_is_taller_and_broader_than_female():
    male, female = (synthetic.intended_joints("smpl", g) for g in ("male", "female"))
    neutral = synthetic.intended_joints("smpl", "neutral")
    stature = [j[15, 1] - j[10, 1] for j in (male, neutral, female)]  # head over the foot
    assert stature[0] > stature[1] > stature[2]
    assert male[16, 0] > neutral[16, 0] > female[16, 0]


def test_smpl_and_smplh_share_the_template(arrays):
    smplh = arrays[("smplh", "female")]
    female_smpl = synthetic.build_arrays("smpl", "female")
    np.testing.assert_array_equal(female_smpl["v_template"], smplh["v_template"])
    np.testing.assert_array_equal(female_smpl["f"], smplh["f"])


# --------------------------------------------------------------------------- blend shapes


def test_every_shape_component_moves_the_joints(arrays):
    a = arrays[("smplh", "female")]
    reg, dirs = a["J_regressor"], a["shapedirs"].astype(np.float64)
    joint_dirs = np.einsum("kv,vcs->kcs", reg, dirs)  # (K, 3, S) metres per unit beta
    assert (np.abs(joint_dirs).max(axis=(0, 1)) > 2e-3).all()
    assert (np.abs(dirs).max(axis=(0, 1)) < 0.08).all()  # a few cm per unit beta
    v = a["v_template"]
    taller = v + dirs[:, :, 0]
    gain = (np.ptp(taller[:, 1]) - np.ptp(v[:, 1]))
    assert 0.02 < gain < 0.06  # component 0 is height


def test_betas_10_to_15_change_smplh_joints_through_lbs(arrays):
    a = arrays[("smplh", "female")]
    t = lambda x: torch.tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
    pose = torch.zeros(1, 52 * 3)
    posedirs = t(a["posedirs"].reshape(-1, a["posedirs"].shape[-1]).T)
    args = (t(a["v_template"]), t(a["shapedirs"]), posedirs, t(a["J_regressor"]),
            torch.tensor(_parents(a)), t(a["weights"]))
    _, rest = lbs(torch.zeros(1, 16), pose, *args)
    for s in range(10, 16):
        betas = torch.zeros(1, 16)
        betas[0, s] = 1.0
        _, joints = lbs(betas, pose, *args)
        assert (joints - rest).abs().max() > 2e-3, s


@pytest.mark.parametrize("case", CASES)
def test_pose_correctives_are_local_and_small(case, arrays):
    a = arrays[case]
    names = skeleton.joint_names(case[0])
    elbow = names.index("left_elbow")
    rot = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # 90 deg about y
    feature = np.zeros(a["posedirs"].shape[-1])
    feature[9 * (elbow - 1):9 * elbow] = (rot - np.eye(3)).ravel()
    offset = np.linalg.norm(a["posedirs"].astype(np.float64) @ feature, axis=1)  # (V,)
    assert 2e-3 < offset.max() < 0.03
    far = np.linalg.norm(a["v_template"] - a["J_regressor"][elbow] @ a["v_template"], axis=1)
    assert offset[far > 0.3].max() == 0.0
    assert (a["posedirs"] == 0).mean() > 0.8  # mostly zeros: the files stay small


# --------------------------------------------------------------------------- smplx package


def _smplx_model(case, files, arrays):
    """The smplx module for a case: SMPL/SMPL-H from a data struct, SMPL-X from the file."""
    model_type, gender = case
    if model_type == "smplx":
        # 16 shape dirs < smplx's 300 + 100: it keeps 10 betas and reads dirs 10..15 as
        # expressions, so at most 6 expression coefficients fit
        return smplx.SMPLX(model_path=str(files[case]), gender=gender, num_betas=10,
                           num_expression_coeffs=6, use_pca=False, flat_hand_mean=True)
    a = dict(arrays[case])
    if model_type == "smpl":
        return smplx.SMPL(model_path=str(files[case]), data_struct=Struct(**a))
    # AMASS's SMPL+H files have no MANO hand PCA; smplx reads it even with use_pca=False
    a.update(hands_componentsl=np.eye(45), hands_componentsr=np.eye(45),
             hands_meanl=np.zeros(45), hands_meanr=np.zeros(45))
    return smplx.SMPLH(model_path=str(files[case]), data_struct=Struct(**a), num_betas=16,
                       use_pca=False, flat_hand_mean=True)


@pytest.mark.parametrize("case", CASES)
def test_smplx_package_runs_a_random_pose(case, files, arrays):
    torch.manual_seed(0)
    model = _smplx_model(case, files, arrays)
    v, k, _ = SIZES[case[0]]
    body = 3 * (21 if case[0] != "smpl" else 23)
    kwargs = {"body_pose": 0.3 * torch.randn(2, body), "global_orient": 0.3 * torch.randn(2, 3),
              "betas": torch.randn(2, 10)}
    if case[0] != "smpl":
        kwargs.update(left_hand_pose=0.3 * torch.randn(2, 45),
                      right_hand_pose=0.3 * torch.randn(2, 45))
    if case[0] == "smplx":
        kwargs.update(jaw_pose=0.2 * torch.randn(2, 3), expression=torch.zeros(2, 6),
                      leye_pose=torch.zeros(2, 3), reye_pose=torch.zeros(2, 3))
    out = model(**kwargs)
    assert out.vertices.shape == (2, v, 3)
    assert out.joints.shape[0] == 2 and out.joints.shape[1] >= k
    assert torch.isfinite(out.vertices).all() and torch.isfinite(out.joints).all()
    rest = model(betas=torch.zeros(1, 10))
    np.testing.assert_allclose(rest.vertices[0].detach().numpy(),
                               arrays[case]["v_template"], atol=1e-5)


@pytest.mark.parametrize("case", CASES)
def test_bending_the_left_elbow_moves_only_the_left_forearm_and_hand(case, files, arrays):
    a = arrays[case]
    model = _smplx_model(case, files, arrays)
    names = skeleton.joint_names(case[0])
    elbow = names.index("left_elbow")
    body = torch.zeros(1, 3 * (21 if case[0] != "smpl" else 23))
    body[0, 3 * (elbow - 1) + 1] = -np.pi / 2  # forearm swings forward, towards +z
    moved = (model(body_pose=body).vertices - model().vertices)[0].norm(dim=1).detach().numpy()
    below = a["weights"][:, _descendants(_parents(a), elbow)].sum(axis=1)
    assert moved[below == 0].max() < 0.02  # elsewhere only the small pose correctives act
    assert moved[a["v_template"][:, 0] < 0].max() < 1e-6  # the right side is untouched
    hand = below > 0.99
    far = np.linalg.norm(a["v_template"] - a["J_regressor"][elbow] @ a["v_template"], axis=1)
    assert moved[hand & (far > 0.2)].min() > 0.25
    tip = a["v_template"][:, 0].argmax()
    posed = model(body_pose=body).vertices[0, tip].detach().numpy()
    assert posed[2] > 0.3  # the fingertip now points forward


def test_project_loader_reads_the_files(root, files):
    from mocap_pipeline.body import find_model_file, load_body_model

    for model_type, gender in CASES:
        path = find_model_file(root, model_type, gender)
        assert path == files[(model_type, gender)]
        model = load_body_model(path)
        assert model.model_type == model_type and model.gender == gender
        assert model.num_betas == SIZES[model_type][2]


# --------------------------------------------------------------------------- DMPL, write_all


def test_dmpl_file(tmp_path):
    path = synthetic.write_dmpl(tmp_path, "male")
    assert path == tmp_path / "dmpls" / "male" / "model.npz"
    a = _load(path)
    assert set(a) == {"notice", "eigvec"} and "SYNTHETIC" in str(a["notice"])
    eig = a["eigvec"]
    assert eig.shape == (6890, 3, 8) and np.isfinite(eig).all()
    peak = np.abs(eig).max(axis=(0, 1))
    assert (peak > 1e-3).all() and (peak < 0.05).all()  # mm to cm per unit
    f = synthetic.build_arrays("smplh", "male")["f"].astype(np.int64)
    jump = np.abs(eig[f] - eig[np.roll(f, 1, axis=1)]).max(axis=(2, 3))  # (F, 3) per edge
    assert jump.max() < 0.01 and np.percentile(jump, 99) < 0.005  # neighbours move alike
    assert _sha256(synthetic.write_dmpl(tmp_path / "again", "male")) == _sha256(path)


def test_write_all_fills_in_missing_files_only(tmp_path):
    expected = {(t, g): synthetic.model_path(tmp_path, t, g)
                for t in skeleton.MODEL_TYPES for g in synthetic.GENDERS}
    expected.update({("dmpl", g): tmp_path / "dmpls" / g / "model.npz"
                     for g in synthetic.GENDERS})
    assert expected[("smplh", "male")] == tmp_path / "smplh" / "male" / "model.npz"
    assert expected[("smplx", "female")] == tmp_path / "smplx" / "SMPLX_FEMALE.npz"
    assert expected[("smpl", "neutral")] == tmp_path / "smpl" / "SMPL_NEUTRAL.npz"
    missing = ("dmpl", "neutral")
    for key, path in expected.items():  # placeholders stand for files written earlier
        if key != missing:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(b"placeholder")
    out = synthetic.write_all(tmp_path)
    assert out == expected
    assert all(p.read_bytes() == b"placeholder" for k, p in expected.items() if k != missing)
    assert _load(expected[missing])["eigvec"].shape == (6890, 3, 8)
