"""Loading a regressor from any spec: shipped name, matrix file (+ sidecar YAML), sparse
YAML, ``kinematic``, an array; every result is checked against its body model."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..skeleton import joint_names
from ..strict_yaml import check_keys, flag, int_list, read_mapping, text
from .checks import check_regressor, check_topology
from .joint_sets import JointSet, load_joint_set, pick_joint_set
from .matrix import read_matrix
from .regressor import DEFAULT_TOLERANCE, Regressor, optional_text, row_sum_tolerance
from .shipped import MATRIX_SUFFIXES, REGRESSOR_DIR, YAML_SUFFIXES, shipped_regressors
from .sparse_yaml import ALIASES, from_sparse
from .topology import detect_topology

if TYPE_CHECKING:
    from ..body.model import BodyModel


def load_regressor(spec: str | Path | np.ndarray | Regressor, body_model: BodyModel,
                   joint_set: str | Path | JointSet | None = None,
                   tolerance: float = DEFAULT_TOLERANCE, check: bool = True) -> Regressor:
    """Build and (unless ``check=False``, for tools that report on a bad file) check a
    regressor for `body_model`.

    spec is one of:
    - a shipped name (``h36m17``, ``mpi_inf_3dhp17``): ``regressors/<name>_<topology>.yaml``
      for the model's topology; a full stem (``h36m17_smpl``) names one file;
    - a path to a dense (J, V) matrix ``.npy`` / ``.npz`` with an optional YAML of the
      same stem beside it (``joint_set``, ``row_order``, ``approximate``, ``description``);
    - a path to a YAML file: a sparse hand-annotated regressor (key ``joints``) or the
      sidecar of a matrix of the same stem;
    - ``"kinematic"``: the model's own skeleton joints (default joint set ``smpl24``);
    - a (J, V) numpy array, with `joint_set` naming its rows;
    - a Regressor (only checked).
    joint_set: required for arrays; for files it must agree with the file's ``joint_set``.
    tolerance: allowed |row sum - 1| (a file's ``row_sum_tolerance`` key overrides it).
    Raises ConfigError naming the file and the fix.
    """
    if isinstance(spec, Regressor):
        reg = spec
    elif isinstance(spec, np.ndarray):
        reg = _from_array(spec, joint_set)
    elif str(spec) == "kinematic":
        reg = _from_skeleton(body_model, joint_set)
    else:
        reg = _from_file(_resolve(spec, body_model), body_model, joint_set)
    if not check:
        return reg
    if reg.topology is not None:
        check_topology(reg, body_model)
    check_regressor(reg, body_model, tolerance if reg.tolerance is None else reg.tolerance)
    return reg


def _resolve(spec, body_model) -> Path:
    """The file a string spec names: an existing path, a shipped stem, or name + topology."""
    text = str(spec)
    path = Path(text)
    if path.suffix in MATRIX_SUFFIXES + YAML_SUFFIXES or path.exists():
        if not path.is_file():
            raise ConfigError(f"{path}: regressor file not found")
        return path
    stem = REGRESSOR_DIR / f"{text}.yaml"
    if stem.is_file():
        return stem
    topology = detect_topology(body_model)
    named = REGRESSOR_DIR / f"{text}_{topology}.yaml"
    if not named.is_file():
        raise ConfigError(
            f"no shipped regressor {text!r} for the {topology} mesh of {body_model.path}; "
            f"shipped for it: {', '.join(shipped_regressors(topology)) or 'none'} "
            "(or give a file path, or 'kinematic')")
    return named



def _from_array(array: np.ndarray, joint_set) -> Regressor:
    if joint_set is None:
        raise ConfigError("an in-memory regressor array needs joint_set naming its rows")
    js = load_joint_set(joint_set)
    vw = np.array(array, dtype=np.float64)
    return Regressor(f"array:{js.name}", js, vw, None, "array", False)


def _from_skeleton(body_model, joint_set) -> Regressor:
    """One-hot rows on the model's skeleton; SMPL's hand joints map to SMPL-H/X middle1."""
    js = load_joint_set("smpl24" if joint_set is None else joint_set)
    names = joint_names(body_model.model_type)
    kw = np.zeros((js.num_joints, body_model.num_joints))
    approximate = False
    for j, name in enumerate(js.names):
        target = ALIASES.get(name, name)
        if target not in names and target.endswith("_hand"):
            target, approximate = target.replace("_hand", "_middle1"), True
        if target not in names:
            raise ConfigError(f"kinematic regressor: joint {name!r} of set {js.name} is not a "
                              f"skeleton joint of the {body_model.model_type} model "
                              f"(joints: {', '.join(names)})")
        kw[j, names.index(target)] = 1.0
    vw = np.zeros((js.num_joints, body_model.num_vertices))
    desc = "the body model's own skeleton joints"
    if approximate:
        desc += "; SMPL's hand joints taken as the middle-finger base (middle1)"
    return Regressor(f"kinematic:{js.name}", js, vw, kw, "kinematic", approximate, desc)


def _from_file(path: Path, body_model, joint_set) -> Regressor:
    if path.suffix in YAML_SUFFIXES:
        data = read_mapping(path)
        if "joints" in data:
            return from_sparse(path, data, body_model, joint_set)
        matrix = _beside(path, MATRIX_SUFFIXES)
        if matrix is None:
            raise ConfigError(f"{path}: neither a sparse regressor (no key 'joints') nor "
                              f"beside a matrix {path.stem}.npz / {path.stem}.npy")
        return _from_matrix(matrix, path, joint_set)
    return _from_matrix(path, _beside(path, YAML_SUFFIXES), joint_set)


def _beside(path: Path, suffixes: tuple[str, ...]) -> Path | None:
    for s in suffixes:
        p = path.with_suffix(s)
        if p.is_file():
            return p
    return None


_SIDECAR_KEYS = ("name", "joint_set", "row_order", "approximate", "description", "source",
                 "topology", "num_vertices", "row_sum_tolerance", "fit")


def _from_matrix(path: Path, sidecar: Path | None, joint_set) -> Regressor:
    """A dense (or stored-sparse) matrix file plus the YAML beside it."""
    meta = read_mapping(sidecar) if sidecar is not None else {}
    where = str(sidecar or path)
    check_keys(meta, _SIDECAR_KEYS, where)
    js = pick_joint_set(meta.get("joint_set"), joint_set, where)
    matrix = read_matrix(path)
    row_order = None
    if "row_order" in meta:
        row_order = int_list(meta["row_order"], f"{where}: key 'row_order'")
        matrix = _apply_row_order(matrix, row_order, js, where)
    if matrix.shape[0] != js.num_joints:
        raise ConfigError(f"{path}: matrix has {matrix.shape[0]} rows but joint set {js.name} "
                          f"has {js.num_joints} joints; select rows with `row_order: [...]` "
                          f"in {path.with_suffix('.yaml')}")
    return Regressor(
        name=text(meta.get("name", path.stem), f"{where}: key 'name'"), joint_set=js,
        vertex_weights=matrix, kinematic_weights=None, source=str(path),
        approximate=flag(meta.get("approximate", False), f"{where}: key 'approximate'"),
        description=text(meta.get("description", ""), f"{where}: key 'description'"),
        row_order=row_order, sidecar=str(sidecar) if sidecar else None,
        topology=optional_text(meta, "topology", where), tolerance=row_sum_tolerance(meta, where))


def _apply_row_order(matrix: np.ndarray, order: list[int], js: JointSet, where: str):
    n = matrix.shape[0]
    if len(order) != js.num_joints:
        raise ConfigError(f"{where}: key 'row_order' has {len(order)} entries; joint set "
                          f"{js.name} has {js.num_joints} joints")
    bad = [i for i in order if not 0 <= i < n]
    if bad or len(set(order)) != len(order):
        raise ConfigError(f"{where}: key 'row_order' must pick distinct rows 0..{n - 1} of the "
                          f"matrix, got {order}")
    return matrix[order]
