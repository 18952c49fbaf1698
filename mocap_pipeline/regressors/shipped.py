"""Where the shipped joint sets and regressors are, and what is there."""

from __future__ import annotations

import os
from pathlib import Path


def _shipped_dir() -> Path:
    """$MOCAP_PIPELINE_REGRESSORS, else the source tree's top-level ``regressors/``, else
    the copy a wheel installs as ``mocap_pipeline/regressor_data``."""
    if os.environ.get("MOCAP_PIPELINE_REGRESSORS"):
        return Path(os.environ["MOCAP_PIPELINE_REGRESSORS"])
    package = Path(__file__).resolve().parents[1]
    tree = package.parent / "regressors"
    return tree if tree.is_dir() else package / "regressor_data"


#: the shipped regressor folder (see _shipped_dir)
REGRESSOR_DIR = _shipped_dir()
JOINT_SET_DIR = REGRESSOR_DIR / "joint_sets"
TOPOLOGY_FILE = REGRESSOR_DIR / "topologies.yaml"
MATRIX_SUFFIXES = (".npy", ".npz")
YAML_SUFFIXES = (".yaml", ".yml")


def shipped_joint_sets() -> list[str]:
    """Names of the joint sets in ``regressors/joint_sets/``."""
    return sorted(p.stem for p in JOINT_SET_DIR.glob("*.yaml"))


def shipped_regressors(topology: str | None = None) -> list[str]:
    """Shipped regressor file stems, or the regressor names of one topology."""
    stems = sorted(p.stem for p in REGRESSOR_DIR.glob("*.yaml") if p.name != TOPOLOGY_FILE.name)
    if topology is None:
        return stems
    suffix = f"_{topology}"
    return [s[: -len(suffix)] for s in stems if s.endswith(suffix)
            and not s[: -len(suffix)].endswith("_synthetic")]
