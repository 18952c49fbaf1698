"""Mesh topologies: which shipped regressors fit a body model (``topologies.yaml``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..strict_yaml import read_mapping
from .shipped import TOPOLOGY_FILE

if TYPE_CHECKING:
    from ..body.model import BodyModel


def _topology_table() -> dict:
    if not TOPOLOGY_FILE.is_file():
        raise ConfigError(f"{TOPOLOGY_FILE}: shipped topology table missing (reinstall, or "
                          "run regressors/build_synthetic.py)")
    return read_mapping(TOPOLOGY_FILE)


def detect_topology(body_model: BodyModel) -> str:
    """Name of the shipped mesh topology `body_model` has (``smpl``, ``synthetic_smpl``, ...).

    Topologies with probe vertices (the synthetic meshes) match when those vertices sit,
    relative to the rest pelvis joint and up to a per-axis scale (the genders), where the
    table says; otherwise the vertex count decides (real SMPL / SMPL-H or SMPL-X)."""
    v = body_model.num_vertices
    table = _topology_table()
    fallback = None
    for name, entry in table.items():
        if entry.get("num_vertices") != v:
            continue
        if "probes" not in entry:
            fallback = fallback or name
        elif _probes_match(body_model, entry["probes"], entry.get("tolerance_m", 0.005)):
            return name
    if fallback is None:
        raise ConfigError(f"{body_model.path}: no shipped regressor fits a mesh of {v} vertices "
                          "(known: " + ", ".join(f"{k} = {e.get('num_vertices')}"
                                                 for k, e in table.items())
                          + "); give a regressor file of your own or use 'kinematic'")
    return fallback


def _probes_match(body_model, probes: dict, tolerance_m: float) -> bool:
    ids = np.asarray(probes["ids"], dtype=np.int64)
    ref = np.asarray(probes["offsets"], dtype=np.float64)
    if ids.max() >= body_model.num_vertices:
        return False
    rel = body_model.v_template[ids] - body_model.rest_joints()[0]
    scale = (rel * ref).sum(0) / np.maximum((ref * ref).sum(0), 1e-12)
    if np.any(scale < 0.8) or np.any(scale > 1.25):
        return False
    return float(np.sqrt(((rel - scale * ref) ** 2).sum(1).mean())) < tolerance_m
