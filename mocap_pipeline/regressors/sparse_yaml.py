"""Hand-annotated sparse regressors in YAML: per joint ``vertices`` + ``weights`` and/or
``kinematic: {skeleton joint: weight}``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..skeleton import joint_names
from ..strict_yaml import check_keys, flag, int_list, number, text
from .joint_sets import pick_joint_set
from .regressor import Regressor, optional_text, row_sum_tolerance

#: other spellings of skeleton joints (smplx's SMPL-X names)
ALIASES = {"left_eye_smplhf": "left_eye", "right_eye_smplhf": "right_eye"}


_SPARSE_KEYS = ("name", "joint_set", "topology", "num_vertices", "approximate",
                "description", "source", "row_sum_tolerance", "joints")
_ROW_KEYS = ("vertices", "weights", "kinematic", "note")


def from_sparse(path: Path, data: dict, body_model, joint_set) -> Regressor:
    """A hand-annotated regressor: per joint ``vertices`` + ``weights`` and/or
    ``kinematic: {skeleton joint name or index: weight}``."""
    where = str(path)
    check_keys(data, _SPARSE_KEYS, where)
    js = pick_joint_set(data.get("joint_set"), joint_set, where)
    v = body_model.num_vertices
    declared_v = data.get("num_vertices")
    if declared_v is not None and declared_v != v:
        raise ConfigError(f"{path}: regressor is for a mesh of {declared_v} vertices but body "
                          f"model {body_model.path} has {v}")
    rows = data["joints"]
    if not isinstance(rows, dict):
        raise ConfigError(f"{where}: key 'joints' must map joint names to their weights")
    unknown = [str(k) for k in rows if k not in js.names]
    missing = [n for n in js.names if n not in rows]
    if unknown or missing:
        raise ConfigError(f"{where}: key 'joints' must list the joints of set {js.name}: "
                          + (f"unknown {', '.join(unknown)}; " if unknown else "")
                          + (f"missing {', '.join(missing)}; " if missing else "")
                          + f"expected {', '.join(js.names)}")
    vw = np.zeros((js.num_joints, v))
    kw = np.zeros((js.num_joints, body_model.num_joints))
    names = joint_names(body_model.model_type)
    for j, name in enumerate(js.names):
        _sparse_row(rows[name], f"{where}: joints.{name}", vw[j], kw[j], names, v)
    return Regressor(
        name=text(data.get("name", path.stem), f"{where}: key 'name'"), joint_set=js,
        vertex_weights=vw, kinematic_weights=kw if kw.any() else None, source=where,
        approximate=flag(data.get("approximate", False), f"{where}: key 'approximate'"),
        description=text(data.get("description", ""), f"{where}: key 'description'"),
        topology=optional_text(data, "topology", where), tolerance=row_sum_tolerance(data, where))



def _sparse_row(entry, where: str, vrow: np.ndarray, krow: np.ndarray,
                skeleton: list[str], num_vertices: int) -> None:
    """Fill one row (in place) from its YAML entry; errors name the key and the value."""
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a mapping with vertices/weights/kinematic")
    check_keys(entry, _ROW_KEYS, where)
    if "vertices" in entry:
        ids = int_list(entry["vertices"], f"{where}.vertices")
        for i, vid in enumerate(ids):
            if not 0 <= vid < num_vertices:
                raise ConfigError(f"{where}.vertices[{i}] = {vid} is out of range: the body "
                                  f"model has {num_vertices} vertices (0..{num_vertices - 1})")
        if "weights" in entry:
            w = [number(x, f"{where}.weights") for x in entry["weights"]]
        elif "kinematic" not in entry:
            w = [1.0 / len(ids)] * len(ids)  # plain average of the listed vertices
        else:
            raise ConfigError(f"{where}: with 'kinematic' also present, list 'weights'")
        if len(w) != len(ids):
            raise ConfigError(f"{where}: {len(ids)} vertices but {len(w)} weights")
        for i, x in enumerate(w):
            if x < 0:
                raise ConfigError(f"{where}.weights[{i}] = {x} is negative; weights must be >= 0")
        np.add.at(vrow, ids, w)
    elif "weights" in entry:
        raise ConfigError(f"{where}: 'weights' given without 'vertices'")
    for key, x in (entry.get("kinematic") or {}).items():
        k = _skeleton_index(key, skeleton, f"{where}.kinematic")
        x = number(x, f"{where}.kinematic.{key}")
        if x < 0:
            raise ConfigError(f"{where}.kinematic.{key} = {x} is negative; weights must be >= 0")
        krow[k] += x


def _skeleton_index(key, skeleton: list[str], where: str) -> int:
    if isinstance(key, int) and not isinstance(key, bool):
        if not 0 <= key < len(skeleton):
            raise ConfigError(f"{where}: skeleton joint index {key} out of range 0..."
                              f"{len(skeleton) - 1}")
        return key
    name = ALIASES.get(str(key), str(key))
    if name not in skeleton:
        raise ConfigError(f"{where}: unknown skeleton joint {key!r}; known: "
                          f"{', '.join(skeleton)}")
    return skeleton.index(name)
