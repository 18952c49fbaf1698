"""Session-wide test data: the synthetic body models and the demo archive, written once.

Corpora and other data that only one test file needs stay in that file's fixtures.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import pytest

from mocap_pipeline.body import load_body_model
from mocap_pipeline.body.model import BodyModel
from mocap_pipeline.synthetic import dmpl_path, model_path, write_all, write_demo_archive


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
