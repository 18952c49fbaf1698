"""Joint sets and joint regressors: which 3D joints a corpus holds and how the body gives them.

A regressor maps a posed body (vertices and skeleton joints in the same frame, translation
included, metres) to the J target joints of a joint set:

    joint_j = sum_v vertex_weights[j, v] vertex_v + sum_k kinematic_weights[j, k] skeleton_k

The weights of a row are non-negative and sum to about 1, so a regressor commutes with
rigid motions of the whole body.

Shipped data lives in the repository's top-level ``regressors/`` folder (see its README):

- ``joint_sets/<name>.yaml``: ``h36m17``, ``mpi_inf_3dhp17``, ``smpl24``;
- ``<name>_<topology>.yaml`` (+ ``.npz`` of the same stem for dense matrices): the regressor
  called ``<name>`` for one mesh topology (``smpl`` = the real SMPL / SMPL-H mesh,
  ``smplx`` = the real SMPL-X mesh, ``synthetic_smpl`` / ``synthetic_smplx`` = the project's
  synthetic stand-ins); ``load_regressor("h36m17", model)`` picks the topology of `model`;
- ``topologies.yaml``: how a body model's topology is recognised.

``load_regressor`` runs ``check_regressor``, which also catches mirrored legs or arms (the
SPIN copy of the Human3.6M regressor has rows 1-3 and 4-6 swapped) and prints the
``row_order`` that fixes them.

Modules: ``joint_sets`` (names, tree, flips), ``regressor`` (the record, evaluation),
``load`` (every spec -> Regressor), ``matrix`` and ``sparse_yaml`` (the file formats),
``topology`` (which mesh a model has), ``checks`` (shapes, weights, swap detector),
``fitting`` (fit a sparse regressor from meshes and joints).
"""

from .checks import check_regressor, check_sides
from .joint_sets import (
    JointSet,
    joint_set_from_dict,
    load_joint_set,
    validate_joint_set,
)
from .load import load_regressor
from .matrix import read_matrix, write_matrix_npz
from .regressor import DEFAULT_TOLERANCE, Regressor, evaluate
from .shipped import (
    JOINT_SET_DIR,
    REGRESSOR_DIR,
    TOPOLOGY_FILE,
    shipped_joint_sets,
    shipped_regressors,
)
from .topology import detect_topology

__all__ = [
    "DEFAULT_TOLERANCE", "JOINT_SET_DIR", "REGRESSOR_DIR", "TOPOLOGY_FILE", "JointSet",
    "Regressor", "check_regressor", "check_sides", "detect_topology", "evaluate",
    "joint_set_from_dict", "load_joint_set", "load_regressor", "read_matrix",
    "shipped_joint_sets", "shipped_regressors", "validate_joint_set", "write_matrix_npz",
]
