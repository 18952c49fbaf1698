"""An approximate regressor meets real body models only when the config allows it, and the
manifest says which regressor file gave the joints."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_pipeline.cli import main
from mocap_pipeline.regressors import REGRESSOR_DIR
from mocap_pipeline.regressors.matrix import read_matrix

CONFIG = """
input: amass
body_models: real_models
regressor: {regressor}
joint_set: h36m17
dmpls: false
splits: amass
rig: h36m
views_per_sequence: 1
seed: 3
"""


@pytest.fixture(scope="module")
def real_world(tmp_path_factory, model_dir, demo_archive) -> Path:
    """One SMPL-H input and SMPL-H models that do not call themselves synthetic (their
    ``notice`` array removed): to the pipeline they are real downloads."""
    root = tmp_path_factory.mktemp("real")
    src = demo_archive / "CMU" / "01" / "01_01_poses.npz"
    (root / "amass" / "CMU" / "01").mkdir(parents=True)
    shutil.copy(src, root / "amass" / "CMU" / "01" / src.name)
    for path in sorted((model_dir / "smplh").glob("*/model.npz")):
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files if k != "notice"}
        dst = root / "real_models" / "smplh" / path.parent.name / "model.npz"
        dst.parent.mkdir(parents=True)
        np.savez(dst, **arrays)
    return root


def _config(root: Path, name: str, regressor: str, extra: str = "") -> Path:
    path = root / f"{name}.yaml"
    path.write_text(CONFIG.format(regressor=regressor) + extra)
    return path


def _run(config: Path, out: Path) -> int:
    return main(["run", str(config), "--output", str(out), "--no-progress"])


def test_approximate_regressor_with_real_models_is_refused(real_world, capsys):
    out = real_world / "refused"
    code = _run(_config(real_world, "refused", "h36m17"), out)
    err = capsys.readouterr().err
    assert code == 2
    assert "is approximate and" in err and "is a real smplh model" in err
    assert len(err.strip()) < 560 and err.strip().count("\n") == 0   # one readable line
    assert "J_regressor_h36m.npy" in err and "allow_approximate_regressor: true" in err
    assert "--regressor" in err and "Traceback" not in err
    assert not (out / "manifest.json").exists()


def test_allowed_approximation_is_recorded(real_world, capsys):
    out = real_world / "allowed"
    cfg = _config(real_world, "allowed", "h36m17", "allow_approximate_regressor: true\n")
    assert _run(cfg, out) == 0
    block = json.loads((out / "manifest.json").read_text())["regressor"]
    assert block["approximate"] is True
    (entry,) = block["models"]
    assert entry["model_type"] == "smplh" and entry["synthetic_body_model"] is False
    shipped = REGRESSOR_DIR / entry["file"].removeprefix("shipped:")
    assert entry["file"].startswith("shipped:") and shipped.is_file()
    assert entry["sha256"] == hashlib.sha256(shipped.read_bytes()).hexdigest()
    assert main(["validate", str(out)]) == 0


def test_a_fitted_matrix_runs_without_the_flag(real_world, capsys):
    # the synthetic mesh's matrix as a bare .npy (no sidecar saying approximate): what a
    # downloaded J_regressor_h36m.npy looks like to the pipeline
    matrix = read_matrix(REGRESSOR_DIR / "h36m17_synthetic_smpl.npz")
    fitted = real_world / "J_regressor_h36m.npy"
    np.save(fitted, matrix)
    out = real_world / "fitted"
    assert _run(_config(real_world, "fitted", str(fitted)), out) == 0
    block = json.loads((out / "manifest.json").read_text())["regressor"]
    assert block["approximate"] is False and block["spec"] == str(fitted)
    (entry,) = block["models"]
    assert entry["file"] == str(fitted)
    assert entry["sha256"] == hashlib.sha256(fitted.read_bytes()).hexdigest()


# ------------------------------------------------------------ check-regressor, compose


@pytest.fixture(scope="module")
def fitted_file(tmp_path_factory) -> Path:
    """The synthetic mesh's h36m17 matrix as a bare .npy, as a downloaded fitted file."""
    path = tmp_path_factory.mktemp("fitted") / "J_regressor_h36m.npy"
    np.save(path, read_matrix(REGRESSOR_DIR / "h36m17_synthetic_smpl.npz"))
    return path


def test_check_regressor_prints_rows_and_passes_a_good_file(fitted_file, model_dir, capsys):
    assert main(["check-regressor", str(fitted_file), "--body-models", str(model_dir)]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line[:3].strip().isdigit()]
    assert len(rows) == 17  # one mesh (SMPL and SMPL-H share it) -> one table
    assert rows[1].split()[1:2] == ["right_hip"] and " right " in rows[1]
    assert " left " in rows[4] and "<- expected" not in out
    assert "ok: rows, weights and sides fit" in out


def test_check_regressor_finds_mirrored_legs_and_gives_the_fix(fitted_file, tmp_path,
                                                               model_dir, capsys):
    mirrored = tmp_path / "J_regressor_h36m.npy"
    legs = [0, 4, 5, 6, 1, 2, 3, *range(7, 17)]
    np.save(mirrored, np.load(fitted_file)[legs])
    assert main(["check-regressor", str(mirrored), "--body-models", str(model_dir)]) == 2
    out = capsys.readouterr().out
    assert out.count("<- expected right") == 3 and out.count("<- expected left") == 3
    assert "left/right swap" in out and f"row_order: {legs}" in out
    # the fix it prints makes the file pass
    mirrored.with_suffix(".yaml").write_text(f"joint_set: h36m17\nrow_order: {legs}\n")
    assert main(["check-regressor", str(mirrored), "--body-models", str(model_dir)]) == 0


def _transfer(smpl, smplx, seed=0):
    """A deformation transfer in smplx's layout: for each SMPL vertex, barycentric weights
    on the 3 nearest SMPL-X rest vertices, then a normals half (unused) of other weights."""
    import scipy.sparse

    rng = np.random.default_rng(seed)
    vs, vx = smpl.v_template, smplx.v_template
    near = np.concatenate([  # (V_smpl, 3) nearest SMPL-X vertices, in chunks of rows
        np.argpartition(((vs[a:a + 1024, None] - vx[None]) ** 2).sum(-1), 3, axis=1)[:, :3]
        for a in range(0, len(vs), 1024)])
    w = rng.random(near.shape) + 0.2
    rows = np.repeat(np.arange(len(vs)), 3)
    cols, vals = near.ravel(), (w / w.sum(1, keepdims=True)).ravel()
    normals = (rows, cols + len(vx), rng.random(len(vals)))
    mtx = scipy.sparse.csc_matrix(
        (np.concatenate([vals, normals[2]]), (np.concatenate([rows, normals[0]]),
                                              np.concatenate([cols, normals[1]]))),
        shape=(len(vs), 2 * len(vx)))
    return mtx


def test_composed_regressor_equals_the_two_matrices_in_turn(fitted_file, model_dir,
                                                            load_model, tmp_path, capsys):
    import pickle

    from mocap_pipeline.body.joints import JointRegressor
    from mocap_pipeline.regressors import load_regressor
    from tests.helpers import smplx_forward

    smplh, smplx = load_model("smplh", "neutral"), load_model("smplx", "neutral")
    mtx = _transfer(smplh, smplx)
    transfer = tmp_path / "smplx2smpl_deftrafo_setup.pkl"
    transfer.write_bytes(pickle.dumps({"mtx": mtx}, protocol=2))
    out = tmp_path / "J_regressor_h36m_smplx.npz"
    assert main(["compose-regressor", "--regressor", str(fitted_file), "--transfer",
                 str(transfer), "--body-models", str(model_dir), "--output", str(out)]) == 0
    assert "17x10475 regressor for the SMPL-X mesh" in capsys.readouterr().out
    composed = load_regressor(out, smplx)
    assert composed.vertex_weights.shape == (17, 10475) and not composed.approximate

    rng = np.random.default_rng(4)
    t = 6
    poses = rng.normal(0, 0.4, (t, 3 * smplx.num_joints))
    betas, trans = rng.normal(0, 1.0, smplx.num_betas), rng.normal(0, 1.0, (t, 3))
    verts_x, _ = smplx_forward(smplx, poses, betas, trans)  # (T, 10475, 3)
    verts_smpl = np.stack([mtx[:, :10475] @ v for v in verts_x])  # scipy applies M
    oracle = np.einsum("jv,tvc->tjc", np.load(fitted_file), verts_smpl)
    fast = JointRegressor(smplx, composed, dtype=torch.float64).evaluate(poses, betas, trans)
    assert np.abs(fast - oracle).max() < 1e-6  # metres; float64 paths agree to ~1e-8


def test_compose_refuses_a_transfer_in_the_wrong_direction(fitted_file, model_dir, tmp_path,
                                                           capsys):
    import pickle

    import scipy.sparse

    rng = np.random.default_rng(1)  # SMPL-X vertices (10475) from SMPL ones (6890): reversed
    rows = np.arange(10475)
    mtx = scipy.sparse.csc_matrix((np.ones(10475), (rows, rng.integers(0, 6890, 10475))),
                                  shape=(10475, 2 * 6890))
    wrong = tmp_path / "smpl2smplx_deftrafo_setup.pkl"
    wrong.write_bytes(pickle.dumps({"mtx": mtx}, protocol=2))
    code = main(["compose-regressor", "--regressor", str(fitted_file), "--transfer",
                 str(wrong), "--body-models", str(model_dir), "--output",
                 str(tmp_path / "x.npz")])
    assert code == 2 and "the smplx2smpl file" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()
