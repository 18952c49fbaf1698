"""A regressor: target joints as weighted sums of posed vertices and skeleton joints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..strict_yaml import number, text
from .joint_sets import JointSet

#: allowed distance of a row's weight sum (vertex + kinematic) from 1
DEFAULT_TOLERANCE = 1e-2


@dataclass
class Regressor:
    """Target joints as weighted sums of posed vertices and posed skeleton joints.

    vertex_weights: (J, V) float64 dense, non-negative.
    kinematic_weights: (J, K) float64 over the body model's skeleton joints, or None.
    source: where it came from (a file path, ``kinematic`` or ``array``), for messages.
    approximate: True for hand-made stand-ins of a fitted regressor.
    row_order: the row remap already applied to the file's matrix (None: identity).
    sidecar: the YAML beside a matrix file (where a ``row_order`` fix goes), or None.
    topology: the mesh topology the file declares, or None.
    tolerance: the file's own ``row_sum_tolerance`` (overrides the caller's), or None.
    """

    name: str
    joint_set: JointSet
    vertex_weights: np.ndarray
    kinematic_weights: np.ndarray | None
    source: str
    approximate: bool
    description: str = ""
    row_order: list[int] | None = None
    sidecar: str | None = None
    topology: str | None = None
    tolerance: float | None = None

    @property
    def num_joints(self) -> int:
        return int(self.vertex_weights.shape[0])


def evaluate(regressor: Regressor, vertices: np.ndarray,
             skeleton_joints: np.ndarray | None = None) -> np.ndarray:
    """Reference evaluation: vertices (T, V, 3) and skeleton joints (T, K, 3) in metres
    (same frame) to target joints (T, J, 3). `skeleton_joints` may be None when the
    regressor has no kinematic weights."""
    out = np.einsum("jv,tvc->tjc", regressor.vertex_weights, vertices)
    kw = regressor.kinematic_weights
    if kw is not None and np.any(kw):
        if skeleton_joints is None:
            raise ValueError(f"regressor {regressor.name} mixes skeleton joints: pass them")
        out = out + np.einsum("jk,tkc->tjc", kw, skeleton_joints)
    return out


def row_sum_tolerance(meta: dict, where: str) -> float | None:
    if "row_sum_tolerance" not in meta:
        return None
    tol = number(meta["row_sum_tolerance"], f"{where}: key 'row_sum_tolerance'")
    if tol < 0:
        raise ConfigError(f"{where}: key 'row_sum_tolerance' must be >= 0, got {tol}")
    return tol


def optional_text(meta: dict, key: str, where: str) -> str | None:
    """``meta[key]`` as text, or None when absent."""
    return None if key not in meta else text(meta[key], f"{where}: key '{key}'")
