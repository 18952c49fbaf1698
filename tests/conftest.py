"""Session-wide test data, made once: the synthetic body models, the demo archive, a
workspace with pipeline configs over both, and one small corpus per shard format.

Tests never modify these (a test that damages or edits one copies it first); data that
only one test file needs stays in that file's fixtures.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import pytest

from mocap_pipeline.body import load_body_model
from mocap_pipeline.body.model import BodyModel
from mocap_pipeline.config import load_config
from mocap_pipeline.runner import RunResult, run
from mocap_pipeline.synthetic import dmpl_path, model_path, write_all, write_demo_archive

#: the workspace's pipeline config ({fmt}: parquet or hdf5): small shards, so several tasks
CORPUS_CONFIG = """
input: amass
body_models: models
output: corpus
regressor: h36m17
joint_set: h36m17
fps: 50.0
splits: amass
rig: h36m
views_per_sequence: 2
format: {fmt}
shard_frames: 1500
seed: 7
"""


@pytest.fixture
def no_synthetic_notice():
    """The corpora's SYNTHETIC notice (a warning every reader gives) silenced for a test."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*SYNTHETIC body models")
        yield


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for a test module (restored afterwards)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory) -> Path:
    """Every synthetic body model (SMPL, SMPL-H, SMPL-X x male, female, neutral) and the
    DMPLs, in the real downloads' folder layout."""
    root = tmp_path_factory.mktemp("models")
    write_all(root)
    return root


@pytest.fixture(scope="session")
def model_file(model_dir) -> Callable[[str, str], Path]:
    """``model_file(model_type, gender)``: the path of one synthetic model file
    (``model_file("dmpl", gender)``: its DMPL file)."""
    def path(model_type: str, gender: str = "female") -> Path:
        if model_type == "dmpl":
            return dmpl_path(model_dir, gender)
        return model_path(model_dir, model_type, gender)

    return path


@pytest.fixture(scope="session")
def load_model(model_file) -> Callable[..., BodyModel]:
    """``load_model(model_type, gender="female", dmpl=False)``: a loaded synthetic model,
    loaded once per session (BodyModel arrays are never modified by the code under test)."""
    @functools.cache
    def load(model_type: str, gender: str = "female", dmpl: bool = False) -> BodyModel:
        return load_body_model(model_file(model_type, gender),
                               dmpl_path=model_file("dmpl", gender) if dmpl else None)

    return load


@pytest.fixture(scope="session")
def demo_archive(tmp_path_factory) -> Path:
    """The synthetic demo archive (every AMASS quirk, three deliberately bad files)."""
    return write_demo_archive(tmp_path_factory.mktemp("demo") / "amass")


@pytest.fixture(scope="session")
def workspace(tmp_path_factory, model_dir, demo_archive) -> Path:
    """A folder with ``models`` and ``amass`` (links to the session's) and the configs
    ``parquet.yaml`` and ``hdf5.yaml`` (``CORPUS_CONFIG``) that read them."""
    root = tmp_path_factory.mktemp("ws")
    (root / "models").symlink_to(model_dir, target_is_directory=True)
    (root / "amass").symlink_to(demo_archive, target_is_directory=True)
    for fmt in ("parquet", "hdf5"):
        (root / f"{fmt}.yaml").write_text(CORPUS_CONFIG.format(fmt=fmt))
    return root


def _corpus(workspace: Path, fmt: str) -> tuple[Path, RunResult]:
    cfg = load_config(workspace / f"{fmt}.yaml", output=str(workspace / f"corpus-{fmt}"))
    return Path(cfg.output), run(cfg, workers=1, progress=False)


@pytest.fixture(scope="session")
def parquet_corpus(workspace) -> tuple[Path, RunResult]:
    """(folder, run result) of the demo archive converted with ``parquet.yaml``."""
    return _corpus(workspace, "parquet")


@pytest.fixture(scope="session")
def hdf5_corpus(workspace) -> tuple[Path, RunResult]:
    """(folder, run result) of the demo archive converted with ``hdf5.yaml``."""
    return _corpus(workspace, "hdf5")


@pytest.fixture(scope="session")
def h36m_prepared(tmp_path_factory) -> tuple[Path, Path]:
    """(folder, corpus): a small Human3.6M corpus made by ``mocap-pipeline h36m`` from
    prepared files in `folder` (``data_3d_h36m.npz``, ``data_2d.npz``: the 2D of the
    Human3.6M rig's cameras, lens included); S1 train, S9 and S11 test, 3 actions each."""

    import numpy as np

    from tests.helpers import h36m_world_body, write_prepared_h36m

    root = tmp_path_factory.mktemp("h36m_eval")
    rng = np.random.default_rng(5)
    pos: dict = {}
    for s in ("S1", "S9", "S11"):
        pos[s] = {}
        for a, n in (("Walking 1", 33), ("Eating", 28), ("Directions", 25)):
            body = h36m_world_body(rng)
            sway = 0.1 * np.sin(np.arange(n) / 10.0)[:, None, None] * [1.0, 0.0, 0.0]
            pos[s][a] = (body[None] + sway).astype(np.float32)
    return root, write_prepared_h36m(root, pos)
