"""An approximate regressor meets real body models only when the config allows it, and the
manifest says which regressor file gave the joints."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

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
    assert "is an approximate regressor" in err and "real smplh body model" in err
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
