"""Body models: SMPL-family model files, smplx's reference forward pass, fast exact joints."""

from .model import (
    GENDERS,
    BodyModel,
    find_dmpl_file,
    find_model_file,
    load_body_model,
    load_dmpl,
)

__all__ = [
    "GENDERS",
    "BodyModel",
    "find_dmpl_file",
    "find_model_file",
    "load_body_model",
    "load_dmpl",
]
