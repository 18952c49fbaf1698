"""Sparse non-negative regressor fitting: the simplex solver, recovery, files and the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.regressors import evaluate, load_regressor
from mocap_pipeline.regressors.fitting import (
    fit_regressor,
    main_fit,
    simplex_lstsq,
    write_dense_regressor,
)
from tests.helpers import smplx_forward

TRAIN = 40


@pytest.fixture(scope="module")
def pairs(load_model):
    """Posed synthetic SMPL meshes (N, V, 3) and the joints (N, 17, 3) of a known regressor:
    6 random vertices among the 30 nearest each shipped h36m17 rest joint, random weights.

    ``vertices`` carry a 3 mm random perturbation per vertex and frame (like soft tissue),
    which makes the true vertex set the only exact one; ``rigid`` are the plain meshes, on
    which many vertex sets of the same body parts fit equally well."""
    model = load_model("smpl", "male")
    rng = np.random.default_rng(11)
    rest = evaluate(load_regressor("h36m17", model), model.v_template[None])[0]
    truth = np.zeros((17, model.num_vertices))
    for j, target in enumerate(rest):
        near = np.argsort(np.linalg.norm(model.v_template - target, axis=1))[:30]
        truth[j, rng.choice(near, 6, replace=False)] = rng.dirichlet(np.ones(6))
    n = TRAIN + 20
    poses = rng.normal(0, 0.35, (n, 72))
    poses[:, :3] = rng.normal(0, 1.0, (n, 3))
    rigid, _ = smplx_forward(model, poses, rng.normal(0, 1, 10), rng.normal(0, 1, (n, 3)))
    verts = rigid + rng.normal(0, 0.003, rigid.shape)
    return {"model": model, "truth": truth, "vertices": verts, "rigid": rigid,
            "joints": np.einsum("jv,nvc->njc", truth, verts),
            "rigid_joints": np.einsum("jv,nvc->njc", truth, rigid)}


def test_simplex_lstsq_kkt_and_barycentric():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(12, 7))
    b = rng.normal(size=12)
    w = simplex_lstsq(a.T @ a, a.T @ b)
    assert (w >= 0).all() and abs(w.sum() - 1) < 1e-12
    grad = a.T @ (a @ w - b)
    nu = grad[w > 0].mean()
    np.testing.assert_allclose(grad[w > 0], nu, atol=1e-9)  # equal on the support
    assert (grad[w == 0] >= nu - 1e-9).all()  # no vertex outside would lower the cost
    # a point inside a triangle: the weights are its barycentric coordinates
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    p = np.array([0.2, 0.3])
    d = tri - p
    np.testing.assert_allclose(simplex_lstsq(d @ d.T, np.zeros(3)), [0.5, 0.2, 0.3], atol=1e-12)
    # duplicate columns (singular Gram matrix) are fine
    dup = np.vstack([d, d[:1]])
    w = simplex_lstsq(dup @ dup.T, np.zeros(4))
    np.testing.assert_allclose(w @ dup, 0.0, atol=1e-12)


def held_out_error(weights, vertices, joints) -> np.ndarray:
    """(frames, J) joint error in metres on the pairs not used for the fit."""
    pred = np.einsum("jv,nvc->njc", weights, vertices[TRAIN:])
    return np.linalg.norm(pred - joints[TRAIN:], axis=2)


def test_fit_recovers_a_known_sparse_regressor(pairs):
    v, j, truth = pairs["vertices"], pairs["joints"], pairs["truth"]
    weights, report = fit_regressor(v[:TRAIN], j[:TRAIN], k=8)
    assert weights.shape == truth.shape
    assert (weights >= 0).all() and ((weights > 0).sum(1) <= 8).all()
    np.testing.assert_allclose(weights.sum(1), 1.0, atol=1e-12)
    assert held_out_error(weights, v, j).max() < 1e-3  # every joint, every unseen pose
    found = [len(set(np.flatnonzero(weights[r])) & set(np.flatnonzero(truth[r])))
             for r in range(17)]
    assert sum(found) >= 0.9 * 6 * 17  # the true vertices are found
    assert report["max_rms_mm"] < 1.0 and len(report["rms_mm"]) == 17
    assert report["num_pairs"] == TRAIN and report["k"] == 8


@pytest.mark.parametrize("k", [1, 3, 5])
def test_an_exact_mix_of_k_vertices_is_found_with_k_vertices(k):
    """A joint that is exactly a mix of k vertices (weights chosen by hand) of a random
    moving point cloud (generic positions: no other mix of k or fewer fits) gets exactly
    those k non-zeros, their weights, and a fit error at rounding level."""
    rng = np.random.default_rng(k)
    vertices = rng.normal(0.0, 0.3, (25, 40, 3))            # 25 frames, 40 vertices, m
    chosen = [3, 17, 22, 30, 38][:k]
    mix = np.array([0.4, 0.25, 0.2, 0.1, 0.05][:k])
    mix /= mix.sum()
    joints = np.einsum("v,nvc->nc", mix, vertices[:, chosen])[:, None]
    weights, report = fit_regressor(vertices, joints, k=k)
    assert np.flatnonzero(weights[0]).tolist() == chosen
    np.testing.assert_allclose(weights[0, chosen], mix, atol=1e-9)
    assert report["vertices"] == [k] and report["max_mm"][0] < 1e-6


def test_fit_on_rigidly_posed_meshes_generalises(pairs):
    """Without perturbation the vertex set is not unique; unseen poses still fit to 1 mm."""
    rows = [0, 11, 14]  # pelvis and shoulders: vertices from several bones
    v, j = pairs["rigid"], pairs["rigid_joints"][:, rows]
    weights, _ = fit_regressor(v[:TRAIN], j[:TRAIN], k=8)
    err = held_out_error(weights, v, j)
    assert np.sqrt((err ** 2).mean(0)).max() < 1e-3


def test_fit_input_errors(pairs):
    v, j = pairs["vertices"][:3], pairs["joints"][:3]
    with pytest.raises(ConfigError, match=r"joints must be \(N, J, 3\) with N = 3"):
        fit_regressor(v, j[:2])
    with pytest.raises(ConfigError, match=r"vertices must be \(N, V, 3\)"):
        fit_regressor(v[0], j)
    with pytest.raises(ConfigError, match="k must be >= 1"):
        fit_regressor(v, j, k=0)
    with pytest.raises(ConfigError, match="2 joint names for 17 joints"):
        fit_regressor(v, j, names=["a", "b"])


def test_write_and_cli_round_trip(pairs, tmp_path, capsys):
    model = pairs["model"]
    np.savez(tmp_path / "pairs.npz", vertices=pairs["vertices"][:TRAIN],
             joints=pairs["joints"][:TRAIN])
    out = tmp_path / "fitted" / "h36m_fit.npz"
    out.parent.mkdir()
    assert main_fit(["--pairs", str(tmp_path / "pairs.npz"), "--joint-set", "h36m17",
                     "--k", "6", "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "right_hip" in printed and "mean rms" in printed and "k = 6" in printed
    meta = yaml.safe_load(out.with_suffix(".yaml").read_text())
    assert meta["joint_set"] == "h36m17" and meta["approximate"] is False
    assert set(meta["fit"]["rms_mm"]) == set(load_regressor("h36m17", model).joint_set.names)
    reg = load_regressor(out, model)  # passes every check, the swap detector included
    assert reg.name == "h36m_fit" and ((reg.vertex_weights > 0).sum(1) <= 6).all()
    # write_dense_regressor adds the suffix and refuses a wrong joint count
    path = write_dense_regressor(tmp_path / "plain", reg.vertex_weights, "h36m17")
    assert path.name == "plain.npz" and path.with_suffix(".yaml").is_file()
    with pytest.raises(ConfigError, match="joint set smpl24 has 24 joints"):
        write_dense_regressor(tmp_path / "x", reg.vertex_weights, "smpl24")


def test_cli_checks_the_pairs_file(pairs, tmp_path):
    np.savez(tmp_path / "p.npz", verts=pairs["vertices"][:2])
    with pytest.raises(ConfigError, match=r"p\.npz: missing array\(s\) vertices, joints"):
        main_fit(["--pairs", str(tmp_path / "p.npz"), "--joint-set", "h36m17",
                  "--output", str(tmp_path / "o.npz")])
    np.savez(tmp_path / "q.npz", vertices=pairs["vertices"][:2], joints=pairs["joints"][:2])
    with pytest.raises(ConfigError, match="joint set mpi_inf_3dhp17 has 17 joints|smpl24 has 24"):
        main_fit(["--pairs", str(tmp_path / "q.npz"), "--joint-set", "smpl24",
                  "--output", str(tmp_path / "o.npz")])
