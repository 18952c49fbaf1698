"""Which regressor a run uses, and whether it may: approximate regressors meet only the
project's synthetic body models unless the config allows them.

A corpus regressed with a hand-annotated stand-in (joints a few centimetres from the target
dataset's own) teaches a pre-trained model a skeleton the fine-tuning set does not have, so
a run over real body models with an ``approximate`` regressor is refused before any input
is read. The manifest records, per model type, which file gave the joints (sha256) and
whether it is approximate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .body.model import BodyModel, find_model_file, load_body_model
from .body.transfer import read_deformation_transfer
from .config import PipelineConfig
from .errors import ConfigError, PipelineError
from .files import sha256_file, write_bytes
from .regressors import (
    REGRESSOR_DIR,
    Regressor,
    detect_topology,
    load_joint_set,
    load_regressor,
)
from .regressors.compose import compose
from .regressors.describe import row_table
from .regressors.matrix import write_matrix_npz

#: the model types a run can meet, and the genders tried to find one file of each
MODEL_TYPES = ("smplh", "smplx", "smpl")
GENDERS = ("neutral", "male", "female")

#: where the fitted matrix of a joint set comes from, for the refusal's message
FITTED_SOURCES = {
    "h36m17": ("Human3.6M regressor J_regressor_h36m.npy (SPIN's fetch_data.sh; for SMPL-X "
               "`mocap-pipeline compose-regressor`)"),
}


def model_files(folder: str | Path) -> dict[str, Path]:
    """The first model file found per model type under `folder` (see find_model_file)."""
    found = {}
    for model_type in MODEL_TYPES:
        for gender in GENDERS:
            try:
                found[model_type] = find_model_file(folder, model_type, gender)
                break
            except PipelineError:
                continue
    return found


def regressor_record(reg: Regressor, model: BodyModel) -> dict:
    """One manifest entry: the file that gave the joints, its sha256, approximate or not."""
    source = Path(reg.source)
    entry: dict = {"name": reg.name, "model_type": model.model_type,
                   "approximate": bool(reg.approximate),
                   "synthetic_body_model": bool(model.synthetic)}
    if source.is_file():
        shipped = source.resolve().parent == REGRESSOR_DIR.resolve()
        entry["file"] = f"shipped:{source.name}" if shipped else str(source)
        entry["sha256"] = sha256_file(source)
    else:  # "kinematic" or an in-memory array
        entry["file"], entry["sha256"] = reg.source, ""
    if reg.sidecar:
        entry["sidecar_sha256"] = sha256_file(reg.sidecar)
    return entry


def check_regressor_choice(cfg: PipelineConfig) -> dict:
    """Load the config's regressor for one body model of each type in ``body_models``.

    Returns the manifest's ``regressor`` block ``{"spec", "approximate", "models": [...]}``.
    Raises ConfigError (exit 2) when the regressor fits none of the models (shapes,
    mirrored rows, ...; one that fits some types only skips the other types' inputs), or
    when an approximate regressor meets a real (non-synthetic) body model
    and ``allow_approximate_regressor`` is false."""
    where = cfg.source or "config"
    joint_set = load_joint_set(cfg.joint_set)
    entries, errors = [], []
    for model_type, path in model_files(cfg.body_models).items():
        try:
            model = load_body_model(path, model_type=model_type)
        except PipelineError:  # a bad model file: its inputs are skipped with the reason
            continue
        try:
            reg = load_regressor(cfg.regressor, model, joint_set)
        except PipelineError as exc:  # e.g. a matrix for another mesh: those inputs skip
            errors.append(f"{where}: key 'regressor': {exc}")
            continue
        if reg.approximate and not model.synthetic and not cfg.allow_approximate_regressor:
            raise ConfigError(_refusal(where, reg, model, joint_set.name))
        entries.append(regressor_record(reg, model))
    if errors and not entries:  # fits no model at all: every input would be skipped
        raise ConfigError(errors[0])
    return {"spec": cfg.regressor, "approximate": any(e["approximate"] for e in entries),
            "models": entries}


def _refusal(where: str, reg: Regressor, model: BodyModel, joint_set: str) -> str:
    fitted = FITTED_SOURCES.get(joint_set, f"a fitted regressor for joint set {joint_set}")
    return (f"{where}: key 'regressor': {reg.name} is approximate and {model.path} is a "
            f"real {model.model_type} model (its joints would sit centimetres off the "
            f"dataset's own); give the fitted {fitted} as --regressor FILE, or set "
            "`allow_approximate_regressor: true` to use it knowingly (README: Real data)")


def check_regressor_file(spec: str, body_models: str | Path,
                         joint_set: str | None = None) -> tuple[list[str], bool]:
    """Report on a regressor file against every body model type in `body_models` whose
    mesh it fits: its rows (weights, sides on the rest pose, nearest joints), then "ok"
    or the problem with its fix. Returns (lines, ok). Raises ConfigError when no model in
    the folder has the file's vertex count."""
    lines, ok, fitted, seen = [], True, 0, set()
    found = model_files(body_models)
    if not found:
        raise ConfigError(f"{body_models}: no body model file there (looked for "
                          "smplh/<gender>/model.npz, smplx/SMPLX_<GENDER>.npz, "
                          "smpl/SMPL_<GENDER>.npz|.pkl and the other usual layouts); pass the "
                          "folder of the downloaded models as --body-models")
    for model_type, path in found.items():
        model = load_body_model(path, model_type=model_type)
        reg = load_regressor(spec, model, _joint_set_of(spec, joint_set), check=False)
        topology = detect_topology(model)
        if reg.vertex_weights.shape[1] != model.num_vertices or topology in seen:
            continue  # another mesh, or one already reported (SMPL-H after SMPL's mesh)
        seen.add(topology)
        fitted += 1
        shape = "x".join(map(str, reg.vertex_weights.shape))
        lines += [f"{spec}: {shape} regressor, joint set {reg.joint_set.name}, against the "
                  f"{model_type} model {path}"
                  + (" (approximate)" if reg.approximate else ""), *row_table(reg, model)]
        try:
            load_regressor(reg, model)
            lines.append(f"ok: rows, weights and sides fit the {model_type} model")
        except PipelineError as exc:
            ok = False
            lines.append(f"problem: {exc}")
    if not fitted:
        raise ConfigError(f"{spec}: no body model under {body_models} has this regressor's "
                          "vertex count; pass --body-models with the SMPL / SMPL-H (6890 "
                          "vertices) or SMPL-X (10475) model files")
    return lines, ok


def _joint_set_of(spec: str, given: str | None) -> str | None:
    """The joint set for a file: the one given, else its sidecar's, else ``h36m17`` for a
    bare matrix (the fitted Human3.6M file has no sidecar)."""
    if given is not None:
        return given
    sidecar = Path(spec).with_suffix(".yaml")
    return None if sidecar.is_file() or Path(spec).suffix in (".yaml", ".yml") else "h36m17"


def compose_regressor_file(regressor: str, transfer: str | Path, body_models: str | Path,
                           output: str | Path, joint_set: str | None = None) -> list[str]:
    """Compose a regressor for the source mesh of a deformation transfer (SMPL-X, from
    ``smplx2smpl_deftrafo_setup.pkl``) from one for its target mesh (SMPL / SMPL-H, e.g.
    the fitted J_regressor_h36m.npy): writes ``output`` (.npz, coo) and the YAML beside it,
    checks the result on the SMPL-X model, and returns the lines to print.

    `body_models` must hold an SMPL-H (or SMPL) model, on which the input is checked
    (mirrored rows are refused with their fix), and the SMPL-X model."""
    models = model_files(body_models)
    target_type = next((t for t in ("smplh", "smpl") if t in models), None)
    if target_type is None or "smplx" not in models:
        raise ConfigError(f"{body_models}: compose-regressor needs an SMPL-H (or SMPL) and "
                          "an SMPL-X model file there (to check the input and the result)")
    target = load_body_model(models[target_type], model_type=target_type)
    source = load_body_model(models["smplx"], model_type="smplx")
    reg = load_regressor(regressor, target, _joint_set_of(regressor, joint_set))
    if reg.kinematic_weights is not None and np.any(reg.kinematic_weights):
        raise ConfigError(f"{reg.source}: uses the model's skeleton joints, which no vertex "
                          "transfer carries over; compose a pure vertex regressor (a fitted "
                          "matrix)")
    tr = read_deformation_transfer(transfer)
    if tr.shape != (target.num_vertices, source.num_vertices):
        raise ConfigError(f"{transfer}: maps {tr.shape[1]} source vertices to {tr.shape[0]} "
                          f"target ones; this needs {source.num_vertices} (SMPL-X) to "
                          f"{target.num_vertices} ({target_type}): the smplx2smpl file")
    matrix = compose(reg.vertex_weights, tr.rows, tr.cols, tr.weights, tr.shape[1])
    output = Path(output).with_suffix(".npz")
    write_matrix_npz(output, matrix, sparse=True)
    sidecar = output.with_suffix(".yaml")
    write_bytes(sidecar, _sidecar_yaml(reg, regressor, transfer, matrix,
                                       detect_topology(source)).encode())
    composed = load_regressor(output, source)  # shapes, weights, sides on SMPL-X
    return [f"{output}: {matrix.shape[0]}x{matrix.shape[1]} regressor for the SMPL-X mesh "
            f"(+ {sidecar.name}), composed from {regressor} and {transfer}",
            *row_table(composed, source),
            "ok: rows, weights and sides fit the smplx model"]


def _sidecar_yaml(reg: Regressor, regressor: str, transfer: str | Path,
                  matrix: np.ndarray, topology: str) -> str:
    meta = {
        "name": f"{reg.joint_set.name}_composed_smplx", "joint_set": reg.joint_set.name,
        "topology": topology, "num_vertices": int(matrix.shape[1]),
        "approximate": bool(reg.approximate),
        "source": f"{Path(regressor).name} (sha256 {sha256_file(reg.source)}) times "
                  f"{Path(transfer).name} (sha256 {sha256_file(transfer)})",
        "description": "composed by mocap-pipeline compose-regressor: the input regressor "
                       "applied to the SMPL mesh that the deformation transfer makes from "
                       "SMPL-X vertices",
    }
    return yaml.safe_dump(meta, sort_keys=False, width=88)
