"""The reference forward pass: smplx's own SMPL / SMPLH / SMPLX modules, built from our arrays.

smplx 0.1.28 picks files by name, caps shape components at 10 and reads hand-PCA arrays
AMASS files lack. We build its modules from a prepared ``Struct`` (SMPL-X: a temporary
``.npz``, since its class only reads files) and then put the full shape space (plus DMPLs)
into the module's buffers, so the slow path is smplx's code on exactly our model.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from contextlib import redirect_stdout
from io import StringIO

import numpy as np
import torch

from ..errors import BodyModelError
from .model import BodyModel

_HAND = 45  # 15 joints x 3, per hand


def _struct_arrays(model: BodyModel) -> dict[str, np.ndarray]:
    kintree = np.stack([model.parents, np.arange(model.num_joints)]).astype(np.int64)
    out = {
        "v_template": model.v_template,
        "shapedirs": model.shapedirs,
        "posedirs": model.posedirs,
        "J_regressor": model.J_regressor,
        "weights": model.weights,
        "kintree_table": kintree,
        "f": model.faces if model.faces.size else np.zeros((1, 3), dtype=np.int64),
        # flat hand mean and identity components: with use_pca=False smplx ignores them,
        # but SMPLH/SMPLX read them anyway.
        "hands_componentsl": np.eye(_HAND),
        "hands_componentsr": np.eye(_HAND),
        "hands_meanl": np.zeros(_HAND),
        "hands_meanr": np.zeros(_HAND),
        "lmk_faces_idx": np.zeros(1, dtype=np.int64),
        "lmk_bary_coords": np.full((1, 3), 1.0 / 3.0),
    }
    return out


def build_smplx_module(model: BodyModel, dtype: torch.dtype = torch.float64):
    """An smplx ``SMPL``/``SMPLH``/``SMPLX`` module holding all of `model`'s shape space.

    Its ``shapedirs`` buffer is (V, 3, S + D): S shape components then D DMPL components.
    """
    import smplx
    from smplx.utils import Struct

    arrays = _struct_arrays(model)
    common = dict(dtype=dtype, batch_size=1, num_betas=model.num_betas, gender=model.gender)
    with redirect_stdout(StringIO()), warnings.catch_warnings():  # smplx prints warnings
        warnings.simplefilter("ignore")
        if model.model_type == "smpl":
            module = smplx.SMPL("", data_struct=Struct(**arrays), **common)
        elif model.model_type == "smplh":
            module = smplx.SMPLH("", data_struct=Struct(**arrays), use_pca=False,
                                 flat_hand_mean=True, **common)
        else:
            module = _build_smplx_x(arrays, common)
    shape = model.shapedirs
    if model.dmpldirs is not None:
        shape = np.concatenate([shape, model.dmpldirs], axis=2)
    module.shapedirs = torch.as_tensor(shape, dtype=dtype)
    module._num_betas = shape.shape[2]
    if model.model_type == "smplx":
        expr = model.exprdirs if model.exprdirs is not None else \
            np.zeros((model.num_vertices, 3, 1))
        module.expr_dirs = torch.as_tensor(expr, dtype=dtype)
    return module


def _build_smplx_x(arrays: dict, common: dict):
    import smplx

    fd, tmp = tempfile.mkstemp(suffix=".npz", prefix="smplx_ref_")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        return smplx.SMPLX(tmp, use_pca=False, flat_hand_mean=True, ext="npz",
                           num_expression_coeffs=1, **common)
    finally:
        os.unlink(tmp)


def pose_kwargs(model: BodyModel, pose: torch.Tensor,
                 expression: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Split (B, 3K) kinematic-order axis-angle into smplx's keyword arguments;
    expression (B, E) for SMPL-X (zeros when None)."""
    kw = {"global_orient": pose[:, 0:3], "body_pose": pose[:, 3:66]}
    if model.model_type == "smpl":
        kw["body_pose"] = pose[:, 3:72]
    elif model.model_type == "smplh":
        kw["left_hand_pose"] = pose[:, 66:111]
        kw["right_hand_pose"] = pose[:, 111:156]
    else:
        kw.update(jaw_pose=pose[:, 66:69], leye_pose=pose[:, 69:72], reye_pose=pose[:, 72:75],
                  left_hand_pose=pose[:, 75:120], right_hand_pose=pose[:, 120:165])
        e = 1 if model.exprdirs is None else model.exprdirs.shape[2]
        kw["expression"] = expression if expression is not None else \
            torch.zeros((pose.shape[0], e), dtype=pose.dtype)
    return kw


def shape_components(model: BodyModel, betas: np.ndarray, dmpls: np.ndarray | None,
                     num_frames: int) -> np.ndarray:
    """(T, S + D) coefficients: betas zero-padded to S, then DMPLs (zeros when absent)."""
    betas = np.asarray(betas, dtype=np.float64)
    betas = np.broadcast_to(betas, (num_frames, betas.shape[-1]))
    if betas.shape[1] > model.num_betas:
        raise BodyModelError(f"{model.path}: motion has {betas.shape[1]} betas but the model "
                             f"has only {model.num_betas} shape components")
    out = np.zeros((num_frames, model.num_betas + model.num_dmpls))
    out[:, : betas.shape[1]] = betas
    if dmpls is not None:
        if model.dmpldirs is None:
            raise BodyModelError(f"{model.path}: DMPLs given but no DMPL file is attached")
        dmpls = np.asarray(dmpls, dtype=np.float64)
        out[:, model.num_betas: model.num_betas + dmpls.shape[1]] = dmpls
    return out
