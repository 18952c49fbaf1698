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

from .body.model import BodyModel, find_model_file, load_body_model
from .config import PipelineConfig
from .errors import ConfigError, PipelineError
from .files import sha256_file
from .regressors import REGRESSOR_DIR, Regressor, load_joint_set, load_regressor

#: the model types a run can meet, and the genders tried to find one file of each
MODEL_TYPES = ("smplh", "smplx", "smpl")
GENDERS = ("neutral", "male", "female")

#: where the fitted matrix of a joint set comes from, for the refusal's message
FITTED_SOURCES = {
    "h36m17": ("the fitted Human3.6M regressor J_regressor_h36m.npy (17 x 6890, for SMPL "
               "and SMPL-H; distributed with SPIN, downloaded by its fetch_data.sh); for "
               "SMPL-X bodies compose one with `mocap-pipeline compose-regressor`. Check a "
               "download with `mocap-pipeline check-regressor FILE --body-models DIR`"),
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
    mirrored rows, ...; one that fits some types only skips the other types' inputs) or when an approximate regressor meets a real (non-synthetic) body model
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
    return (f"{where}: key 'regressor': {reg.name} ({reg.source}) is an approximate "
            f"regressor and {model.path} is a real {model.model_type} body model: its joints "
            "lie centimetres from the target dataset's own, so a pre-training corpus would "
            "teach a skeleton the fine-tuning set does not have. Fix: give the fitted matrix, "
            f"{fitted}, as --regressor FILE (pipelines/amass_h36m.yaml reads it from "
            "${H36M_REGRESSOR}), or set `allow_approximate_regressor: true` in the config to "
            "use the approximation knowingly")
