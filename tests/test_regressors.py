"""Joint sets, regressor files and their checks (shapes, weights, left/right swaps)."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from mocap_pipeline import skeleton
from mocap_pipeline.body import load_body_model
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.regressors import (
    REGRESSOR_DIR,
    JointSet,
    Regressor,
    check_regressor,
    detect_topology,
    evaluate,
    load_joint_set,
    load_regressor,
    read_matrix,
    shipped_joint_sets,
    write_matrix_npz,
)
from mocap_pipeline.synthetic import write_body_model
from tests.helpers import smplx_forward

H36M_LEGS_SWAPPED = [0, 4, 5, 6, 1, 2, 3, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]
H36M_ARMS_SWAPPED = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 14, 15, 16, 11, 12, 13]


@pytest.fixture(scope="module")
def models(load_model):
    out = {t: load_model(t, "female") for t in ("smpl", "smplh", "smplx")}
    out["smplh_male"] = load_model("smplh", "male")
    return out


def shuffled(model, seed=0):
    """The model with its vertices permuted: same body, a mesh that is not the synthetic one
    (it stands in for a real SMPL-topology model in these tests)."""
    perm = np.random.default_rng(seed).permutation(model.num_vertices)
    inverse = np.argsort(perm)
    return dataclasses.replace(
        model, v_template=model.v_template[perm], shapedirs=model.shapedirs[perm],
        posedirs=model.posedirs[perm], J_regressor=model.J_regressor[:, perm],
        weights=model.weights[perm], faces=inverse[model.faces])


def h36m_matrix(model) -> np.ndarray:
    return load_regressor("h36m17", model).vertex_weights


def write_yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --------------------------------------------------------------------------- joint sets


def test_shipped_joint_sets_are_valid_trees_with_involutive_flips():
    assert {"h36m17", "mpi_inf_3dhp17", "smpl24"} <= set(shipped_joint_sets())
    h36m = load_joint_set("h36m17")
    assert h36m.num_joints == 17 and h36m.root == 0
    assert h36m.parents == [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
    assert h36m.names[1] == "right_hip" and h36m.names[13] == "left_wrist"
    mpi = load_joint_set("mpi_inf_3dhp17")
    assert mpi.root == 14 and mpi.parents[14] == -1 and mpi.names[0] == "head_top"
    for name in ("h36m17", "mpi_inf_3dhp17", "smpl24"):
        js = load_joint_set(name)
        perm = js.flip_permutation()
        np.testing.assert_array_equal(perm[perm], np.arange(js.num_joints))
        for lt, rt in zip(js.flip_left, js.flip_right, strict=True):
            assert js.names[lt].startswith("left_") and js.names[rt] == "right_" + js.names[lt][5:]
    assert list(h36m.flip_permutation()[[1, 4, 11, 14]]) == [4, 1, 14, 11]


def test_smpl24_matches_the_model_tree(models):
    smpl24 = load_joint_set("smpl24")
    assert smpl24.parents == models["smpl"].parents.tolist()


def _js(**changes) -> dict:
    data = {"name": "tiny", "names": ["root", "left_leg", "right_leg"], "parents": [-1, 0, 0],
            "root": 0, "flip_left": [1], "flip_right": [2]}
    data.update(changes)
    return data


def test_user_joint_set_by_path(tmp_path):
    js = load_joint_set(write_yaml(tmp_path / "tiny.yaml", _js()))
    assert isinstance(js, JointSet) and js.names[2] == "right_leg"
    assert list(js.flip_permutation()) == [0, 2, 1]


@pytest.mark.parametrize("changes,message", [
    ({"parents": [-1, 2, 1]}, "key 'parents' has a cycle"),
    ({"parents": [0, 0, 0]}, "key 'parents': the root 0 \\(root\\) must have parent -1"),
    ({"parents": [-1, 0, 7]}, r"key 'parents'\[2\] \(right_leg\) = 7"),
    ({"parents": [-1, 0]}, "key 'parents' has 2 entries for 3 names"),
    ({"root": 5}, "key 'root' = 5 is not a joint index"),
    ({"flip_right": [2, 0]}, "keys 'flip_left' \\(1 entries\\) and 'flip_right' \\(2\\)"),
    ({"flip_left": [3]}, "key 'flip_left' has index\\(es\\) \\[3\\] out of range"),
    ({"colour": "red"}, "unknown key\\(s\\) colour"),
    ({"names": ["a", "a", "b"]}, "key 'names' must list unique"),
])
def test_joint_set_validation_names_file_and_key(tmp_path, changes, message):
    path = write_yaml(tmp_path / "bad.yaml", _js(**changes))
    with pytest.raises(ConfigError, match=message) as err:
        load_joint_set(path)
    assert str(path) in str(err.value)


def test_unknown_joint_set_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="unknown joint set 'coco'; shipped: h36m17"):
        load_joint_set("coco")


# --------------------------------------------------------------------------- shipped files


@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx", "smplh_male"])
@pytest.mark.parametrize("name", ["h36m17", "mpi_inf_3dhp17"])
def test_shipped_regressors_load_on_synthetic_models(models, model_type, name):
    model = models[model_type]
    topology = "synthetic_smplx" if model.model_type == "smplx" else "synthetic_smpl"
    assert detect_topology(model) == topology
    reg = load_regressor(name, model)
    assert reg.name == f"{name}_{topology}" and reg.approximate
    vw = reg.vertex_weights
    assert vw.shape == (17, model.num_vertices) and (vw >= 0).all()
    np.testing.assert_allclose(vw.sum(1), 1.0, atol=1e-9)
    assert 4 <= (vw > 0).sum(1).mean() <= 9
    # limb rows hit the model's own rest joints (the targets the build script used)
    rest = evaluate(reg, model.v_template[None])[0]
    skeleton = model.rest_joints()
    for joint in ("left_hip", "right_knee", "left_wrist", "right_shoulder"):
        k = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
             "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
             "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
             "left_elbow", "right_elbow", "left_wrist", "right_wrist"].index(joint)
        np.testing.assert_allclose(rest[reg.joint_set.index(joint)], skeleton[k], atol=2e-4)


@pytest.mark.parametrize("model_type", ["smplh", "smplx"])
def test_hand_annotated_regressors_load_on_other_topologies(models, model_type):
    model = shuffled(models[model_type])
    assert detect_topology(model) == ("smplx" if model_type == "smplx" else "smpl")
    for name in ("h36m17", "mpi_inf_3dhp17"):
        reg = load_regressor(name, model)
        assert reg.approximate and "APPROXIMATE" in reg.description
        assert reg.kinematic_weights is not None
        assert reg.kinematic_weights.shape == (17, model.num_joints)
        pelvis = reg.joint_set.index("pelvis")
        np.testing.assert_allclose(reg.kinematic_weights[pelvis, [1, 2]], [0.5, 0.5])


def test_shipped_topology_must_match_the_model(models):
    with pytest.raises(ConfigError, match="regressor is for the smpl mesh but body model .* has "
                                          "the synthetic_smpl mesh"):
        load_regressor("h36m17_smpl", models["smplh"])
    with pytest.raises(ConfigError, match="no shipped regressor 'coco17' for the synthetic_smpl "
                                          "mesh .* shipped for it: h36m17, mpi_inf_3dhp17"):
        load_regressor("coco17", models["smpl"])


def _load_build_script():
    spec = importlib.util.spec_from_file_location("build_synthetic",
                                                  REGRESSOR_DIR / "build_synthetic.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _octant_radius(template: np.ndarray, ok: np.ndarray, point: np.ndarray, k: int) -> float:
    """Metres: the largest, over the 8 octants around `point`, of the distance to the k-th
    nearest eligible vertex in that octant (a distance, so ties in rank do not matter)."""
    offset = template - point
    octant = (offset[:, 0] >= 0) + 2 * (offset[:, 1] >= 0) + 4 * (offset[:, 2] >= 0)
    dist = np.linalg.norm(offset, axis=1)
    return max(float(np.sort(dist[(octant == o) & ok])[:k].max()) for o in range(8)
               if ((octant == o) & ok).any())


def test_build_script_regenerates_the_shipped_files(tmp_path):
    """The rebuilt regressors do what the shipped ones do, within tolerances that hold on
    any CPU and BLAS. Which vertices carry weight is NOT compared: the re-solve on the kept
    vertices is nearly singular (many vertex sets hit the point), so its support follows the
    last bits of the solver's arithmetic (another CPU gave 56 of 117,130 entries different,
    and 4 instead of 8 vertices for a knee). What the pipeline uses is the joints, and those
    are pinned by construction: every row is a convex combination of nearby template
    vertices that hits its target point to 0.1 mm (HIT_M) on the neutral rest mesh, and the
    genders are that mesh scaled, which rows summing to 1 commute with."""
    build = _load_build_script()
    written = build.build(tmp_path)
    assert sorted(p.name for p in written) == sorted(
        f"{s}_{t}.{e}" for s in ("h36m17", "mpi_inf_3dhp17")
        for t in ("synthetic_smpl", "synthetic_smplx") for e in ("npz", "yaml")
    ) + ["topologies.yaml"]
    with tempfile.TemporaryDirectory() as tmp:
        meshes = {t: {g: load_body_model(write_body_model(tmp, m, g))
                      for g in ("neutral", "female", "male")}
                  for t, m in (("synthetic_smpl", "smpl"), ("synthetic_smplx", "smplx"))}
    for path in written:
        shipped = REGRESSOR_DIR / path.name
        assert shipped.is_file(), f"{shipped} not shipped: run regressors/build_synthetic.py"
        if path.name == "topologies.yaml":
            new, old = yaml.safe_load(path.read_text()), yaml.safe_load(shipped.read_text())
            for t in ("synthetic_smpl", "synthetic_smplx"):
                # offsets are rounded to 0.1 mm: a last-bit difference may flip one rounding
                np.testing.assert_allclose(new[t]["probes"].pop("offsets"),
                                           old[t]["probes"].pop("offsets"), atol=1.01e-4)
            assert new == old
        elif path.suffix == ".yaml":
            assert yaml.safe_load(path.read_text()) == yaml.safe_load(shipped.read_text())
        else:
            set_name, topology = path.stem.split("_synthetic_")[0], "synthetic_" + \
                path.stem.split("_synthetic_")[1]
            _check_rebuilt_matrix(read_matrix(path), read_matrix(shipped), set_name,
                                  meshes[topology], build)


def _check_rebuilt_matrix(new: np.ndarray, old: np.ndarray, set_name: str, meshes: dict,
                          build) -> None:
    neutral = meshes["neutral"]
    assert new.shape == old.shape == (17, neutral.num_vertices)
    face = [i for i, n in enumerate(skeleton.joint_names(neutral.model_type))
            if n in ("jaw", "left_eye", "right_eye")]
    ok = ~(neutral.weights[:, face] > 0).any(axis=1)  # any([]) is False: all eligible
    targets = build.target_points(neutral, set_name)
    for m in (new, old):
        assert (m >= 0).all()
        np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-9)
        assert not m[:, ~ok].any(), "weight on a jaw or eyeball vertex"
        # the build promises 0.1 mm on the neutral rest mesh
        np.testing.assert_allclose(m @ neutral.v_template, targets, atol=1e-4, rtol=0)
        for j, point in enumerate(targets):
            # local: no farther than the 3 nearest vertices per octant the build starts from
            reach = np.linalg.norm(neutral.v_template[m[j] > 0] - point, axis=1).max()
            assert reach <= _octant_radius(neutral.v_template, ok, point, 3) + 1e-6, j
    for mesh in meshes.values():  # both hit their targets to 0.1 mm: they agree to 0.2 mm
        np.testing.assert_allclose(new @ mesh.v_template, old @ mesh.v_template,
                                   atol=2e-4, rtol=0)


# --------------------------------------------------------------------------- evaluate


def test_evaluate_matches_direct_product(models, tmp_path):
    model = models["smplh"]
    rng = np.random.default_rng(3)
    poses = rng.normal(0, 0.3, (3, 3 * model.num_joints))
    verts, skel = smplx_forward(model, poses, rng.normal(0, 1, 16), rng.normal(0, 1, (3, 3)))
    reg = load_regressor("h36m17", model)
    direct = np.stack([(verts[t].T @ reg.vertex_weights.T).T for t in range(3)])
    np.testing.assert_allclose(evaluate(reg, verts, skel), direct, atol=1e-12)
    mixed = dataclasses.replace(reg, vertex_weights=0.5 * reg.vertex_weights,
                                kinematic_weights=np.full((17, model.num_joints),
                                                          0.5 / model.num_joints))
    direct = np.stack([(verts[t].T @ mixed.vertex_weights.T + skel[t].T
                        @ mixed.kinematic_weights.T).T for t in range(3)])
    np.testing.assert_allclose(evaluate(mixed, verts, skel), direct, atol=1e-12)
    with pytest.raises(ValueError, match="mixes skeleton joints"):
        evaluate(mixed, verts)


def test_kinematic_spec_gives_the_skeleton(models):
    model = models["smpl"]
    reg = load_regressor("kinematic", model)
    assert reg.joint_set.name == "smpl24" and not reg.approximate
    rest = evaluate(reg, model.v_template[None], model.rest_joints()[None])[0]
    np.testing.assert_allclose(rest, model.rest_joints(), atol=1e-12)
    hands = load_regressor("kinematic", models["smplh"])
    assert hands.approximate and "middle1" in hands.description
    assert hands.kinematic_weights[22, 25] == 1.0  # left_hand -> left_middle1
    names = list(skeleton.joint_names("smplx"))
    left = [j for j, n in enumerate(names) if n.startswith("left_")]
    full_set = JointSet("smplx55", names, skeleton.parents("smplx").tolist(), 0, left,
                        [names.index("right_" + names[j][5:]) for j in left])
    full = load_regressor("kinematic", models["smplx"], joint_set=full_set)
    np.testing.assert_array_equal(full.kinematic_weights, np.eye(55))


# --------------------------------------------------------------------------- dense files


def test_dense_npy_with_sidecar_and_npz_layouts(models, tmp_path):
    model = models["smpl"]
    matrix = h36m_matrix(model)
    np.save(tmp_path / "mine.npy", matrix)
    write_yaml(tmp_path / "mine.yaml", {"joint_set": "h36m17", "description": "test"})
    reg = load_regressor(tmp_path / "mine.npy", model)
    assert reg.name == "mine" and not reg.approximate and reg.joint_set.name == "h36m17"
    np.testing.assert_array_equal(reg.vertex_weights, matrix)
    # the YAML path works too, and so do dense and sparse .npz files
    np.testing.assert_array_equal(load_regressor(tmp_path / "mine.yaml", model).vertex_weights,
                                  matrix)
    write_matrix_npz(tmp_path / "sparse.npz", matrix, sparse=True)
    np.testing.assert_array_equal(
        load_regressor(tmp_path / "sparse.npz", model, joint_set="h36m17").vertex_weights, matrix)
    rows, cols = np.nonzero(matrix)
    ptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=17))])
    np.savez(tmp_path / "csr.npz", data=matrix[rows, cols], indices=cols, indptr=ptr,
             shape=np.array(matrix.shape), format=np.array(b"csr"))
    np.testing.assert_array_equal(read_matrix(tmp_path / "csr.npz"), matrix)
    np.testing.assert_array_equal(
        load_regressor(matrix, model, joint_set="h36m17").vertex_weights, matrix)
    # a joint-set file named in the YAML is found beside it
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "my_set.yaml").write_text((REGRESSOR_DIR / "joint_sets" / "h36m17.yaml").read_text()
                                     .replace("name: h36m17", "name: my_set"))
    np.save(sub / "m.npy", matrix)
    write_yaml(sub / "m.yaml", {"joint_set": "my_set.yaml"})
    assert load_regressor(sub / "m.npy", model).joint_set.name == "my_set"


def test_dense_without_joint_set_says_what_to_write(models, tmp_path):
    np.save(tmp_path / "bare.npy", h36m_matrix(models["smpl"]))
    with pytest.raises(ConfigError, match="Write `joint_set: h36m17`"):
        load_regressor(tmp_path / "bare.npy", models["smpl"])
    with pytest.raises(ConfigError, match="needs joint_set"):
        load_regressor(h36m_matrix(models["smpl"]), models["smpl"])
    write_yaml(tmp_path / "bare.yaml", {"joint_set": "h36m17"})
    with pytest.raises(ConfigError, match="declares joint_set h36m17 but mpi_inf_3dhp17 was "
                                          "asked for"):
        load_regressor(tmp_path / "bare.npy", models["smpl"], joint_set="mpi_inf_3dhp17")


def test_wrong_vertex_count_names_file_and_sizes(models, tmp_path):
    np.save(tmp_path / "x.npy", h36m_matrix(models["smplx"]))
    write_yaml(tmp_path / "x.yaml", {"joint_set": "h36m17"})
    with pytest.raises(ConfigError, match=r"x\.npy: regressor has shape \(17, 10475\), i\.e\. "
                                          r"10475 vertices, but the smpl body model .* has 6890"):
        load_regressor(tmp_path / "x.npy", models["smpl"])


def test_negative_weights_and_bad_row_sums(models, tmp_path):
    model = models["smpl"]
    matrix = h36m_matrix(model)
    bad = matrix.copy()
    col = int(np.flatnonzero(bad[3])[0])
    bad[3, col] -= 2 * bad[3, col] + 0.01
    with pytest.raises(ConfigError, match=r"negative weight\(s\), e\.g\. row 3 \(right_ankle\) "
                                          f"column {col}"):
        load_regressor(bad, model, joint_set="h36m17")
    scaled = matrix.copy()
    scaled[8] *= 0.9
    with pytest.raises(ConfigError, match=r"row sums must be 1 \+- 0\.01 .* row 8 \(thorax\) "
                                          "sums to 0.9000"):
        load_regressor(scaled, model, joint_set="h36m17")
    load_regressor(scaled, model, joint_set="h36m17", tolerance=0.2)  # configurable
    np.save(tmp_path / "s.npy", scaled)
    write_yaml(tmp_path / "s.yaml", {"joint_set": "h36m17", "row_sum_tolerance": 0.15})
    load_regressor(tmp_path / "s.npy", model)
    empty = matrix.copy()
    empty[10] = 0
    with pytest.raises(ConfigError, match=r"empty row 10 \(head\)"):
        load_regressor(empty, model, joint_set="h36m17")
    with pytest.raises(ConfigError, match="has 16 rows but joint set h36m17 has 17"):
        load_regressor(matrix[:16], model, joint_set="h36m17")


def test_unknown_sidecar_key_and_bad_row_order(models, tmp_path):
    np.save(tmp_path / "m.npy", h36m_matrix(models["smpl"]))
    write_yaml(tmp_path / "m.yaml", {"joint_set": "h36m17", "rows": [1, 2]})
    with pytest.raises(ConfigError, match=r"m\.yaml: unknown key\(s\) rows; allowed: name"):
        load_regressor(tmp_path / "m.npy", models["smpl"])
    write_yaml(tmp_path / "m.yaml", {"joint_set": "h36m17", "row_order": [0] * 17})
    with pytest.raises(ConfigError, match="key 'row_order' must pick distinct rows 0..16"):
        load_regressor(tmp_path / "m.npy", models["smpl"])


# --------------------------------------------------------------------------- swap detector


def test_mirrored_legs_are_detected_and_row_order_fixes_them(models, tmp_path):
    model = models["smpl"]
    matrix = h36m_matrix(model)
    np.save(tmp_path / "spin.npy", matrix[H36M_LEGS_SWAPPED])  # like the SPIN copy
    write_yaml(tmp_path / "spin.yaml", {"joint_set": "h36m17"})
    with pytest.raises(ConfigError) as err:
        load_regressor(tmp_path / "spin.npy", model)
    msg = str(err.value)
    assert "left/right swap" in msg and "spin.npy" in msg
    assert re.search(r"rows 1 \(right_hip, 0\.0 cm from the model's left_hip\), 2 \(right_knee",
                     msg)
    assert "4 (left_hip, 0.0 cm from the model's right_hip" in msg and "6 (left_ankle" in msg
    assert "lie on the body's left side (+x)" in msg
    assert f"write the line `row_order: {H36M_LEGS_SWAPPED}` in {tmp_path / 'spin.yaml'}" in msg
    write_yaml(tmp_path / "spin.yaml", {"joint_set": "h36m17", "row_order": H36M_LEGS_SWAPPED})
    fixed = load_regressor(tmp_path / "spin.npy", model)
    np.testing.assert_array_equal(fixed.vertex_weights, matrix)


def test_mirrored_arms_without_sidecar_and_in_memory(models, tmp_path):
    model = models["smplx"]
    matrix = h36m_matrix(model)
    np.save(tmp_path / "arms.npy", matrix[H36M_ARMS_SWAPPED])
    expected = (r"rows 14 \(right_shoulder.*16 \(right_wrist, 0\.0 cm from the model's "
                r"left_wrist.*create .*arms\.yaml beside the matrix with the lines "
                r"`joint_set: h36m17` and `row_order: " + re.escape(str(H36M_ARMS_SWAPPED)))
    with pytest.raises(ConfigError, match=expected):
        load_regressor(tmp_path / "arms.npy", model, joint_set="h36m17")
    with pytest.raises(ConfigError, match=re.escape(f"pass array[{H36M_ARMS_SWAPPED}]")):
        load_regressor(matrix[H36M_ARMS_SWAPPED], model, joint_set="h36m17")


def test_swap_fix_composes_with_an_existing_row_order(models, tmp_path):
    model = models["smplh"]
    matrix = h36m_matrix(model)
    np.save(tmp_path / "m.npy", matrix)
    write_yaml(tmp_path / "m.yaml", {"joint_set": "h36m17", "row_order": H36M_LEGS_SWAPPED})
    with pytest.raises(ConfigError, match=re.escape(f"`row_order: {list(range(17))}`")):
        load_regressor(tmp_path / "m.npy", model)


def test_joints_on_one_side_are_reported(models):
    model = models["smpl"]
    matrix = h36m_matrix(model)
    one_side = matrix.copy()
    one_side[1] = matrix[4]  # right hip row regresses the left hip
    with pytest.raises(ConfigError, match=r"not on opposite sides .* row 4 \(left_hip\) at "
                                          r"x = \+0\.0\d\d m and row 1 \(right_hip\) at x = \+0"):
        load_regressor(one_side, model, joint_set="h36m17")


def test_check_regressor_on_a_hand_built_regressor(models):
    model = models["smpl"]
    js = load_joint_set("h36m17")
    reg = Regressor("mine", js, h36m_matrix(model), None, "array", False)
    check_regressor(reg, model)
    bad_k = dataclasses.replace(reg, kinematic_weights=np.zeros((17, 52)))
    with pytest.raises(ConfigError, match=r"kinematic weights have shape \(17, 52\), expected "
                                          r"\(17, 24\)"):
        check_regressor(bad_k, model)


# --------------------------------------------------------------------------- sparse YAML


def _sparse(**joints) -> dict:
    rows = {n: {"kinematic": {n: 1.0}} for n in load_joint_set("h36m17").names}
    for n in ("pelvis", "spine", "thorax", "neck_nose", "head"):
        rows[n] = {"kinematic": {"pelvis": 1.0}}
    rows.update(joints)
    return {"joint_set": "h36m17", "joints": rows}


def test_sparse_yaml_mixes_vertices_and_skeleton(models, tmp_path):
    model = models["smpl"]
    path = write_yaml(tmp_path / "mix.yaml", _sparse(
        head={"vertices": [10, 20], "weights": [0.25, 0.25], "kinematic": {"head": 0.5}},
        neck_nose={"vertices": [5, 6]},  # no weights: plain average
        thorax={"kinematic": {12: 0.5, "spine3": 0.5}}))
    reg = load_regressor(path, model)
    head = reg.joint_set.index("head")
    assert reg.vertex_weights[head, [10, 20]].tolist() == [0.25, 0.25]
    assert reg.kinematic_weights[head, 15] == 0.5
    assert reg.vertex_weights[reg.joint_set.index("neck_nose"), [5, 6]].tolist() == [0.5, 0.5]
    assert reg.kinematic_weights[reg.joint_set.index("thorax"), [12, 9]].tolist() == [0.5, 0.5]


@pytest.mark.parametrize("change,message", [
    ({"head": {"vertices": [10, 6890], "weights": [0.5, 0.5]}},
     r"joints\.head\.vertices\[1\] = 6890 is out of range: the body model has 6890 vertices"),
    ({"head": {"vertices": [10, 11], "weights": [1.5, -0.5]}},
     r"joints\.head\.weights\[1\] = -0\.5 is negative"),
    ({"head": {"kinematic": {"noggin": 1.0}}},
     r"joints\.head\.kinematic: unknown skeleton joint 'noggin'; known: pelvis, left_hip"),
    ({"head": {"kinematic": {24: 1.0}}}, r"skeleton joint index 24 out of range 0\.\.\.23"),
    ({"head": {"kinematic": {"head": -1.0, "neck": 2.0}}}, r"joints\.head\.kinematic\.head = -1"),
    ({"head": {"vertices": [1], "weight": [1.0]}},
     r"joints\.head: unknown key\(s\) weight; allowed: vertices, weights"),
    ({"head": {"vertices": [1, 2], "weights": [1.0]}}, r"2 vertices but 1 weights"),
    ({"head": {"kinematic": {"head": 0.8}}}, r"row 10 \(head\) sums to 0\.8000"),
    ({"chin": {"kinematic": {"head": 1.0}}}, r"key 'joints' must list the joints of set h36m17: "
                                             r"unknown chin"),
])
def test_sparse_yaml_errors(models, tmp_path, change, message):
    path = write_yaml(tmp_path / "bad.yaml", _sparse(**change))
    with pytest.raises(ConfigError, match=message) as err:
        load_regressor(path, models["smpl"])
    assert str(path) in str(err.value)


def test_sparse_yaml_top_level_errors(models, tmp_path):
    data = _sparse()
    data["scale"] = 2
    with pytest.raises(ConfigError, match=r"unknown key\(s\) scale"):
        load_regressor(write_yaml(tmp_path / "a.yaml", data), models["smpl"])
    data = _sparse()
    del data["joints"]["head"]
    with pytest.raises(ConfigError, match="missing head"):
        load_regressor(write_yaml(tmp_path / "b.yaml", data), models["smpl"])
    data = _sparse()
    data["num_vertices"] = 10475
    with pytest.raises(ConfigError, match="mesh of 10475 vertices but body model .* has 6890"):
        load_regressor(write_yaml(tmp_path / "c.yaml", data), models["smpl"])
    data = _sparse(right_hip={"kinematic": {"left_hip": 1.0}},
                   left_hip={"kinematic": {"right_hip": 1.0}})
    with pytest.raises(ConfigError, match="left/right swap.*swap the entries of those joints"):
        load_regressor(write_yaml(tmp_path / "d.yaml", data), models["smpl"])


def test_topology_detection(models):
    for key in ("smpl", "smplh", "smplh_male"):
        assert detect_topology(models[key]) == "synthetic_smpl"
    assert detect_topology(models["smplx"]) == "synthetic_smplx"
    odd = dataclasses.replace(models["smpl"], v_template=models["smpl"].v_template[:100])
    with pytest.raises(ConfigError, match="no shipped regressor fits a mesh of 100 vertices"):
        detect_topology(odd)
