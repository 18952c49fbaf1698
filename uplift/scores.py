"""Scores of predictions against ground truth, in mm: per-frame pose errors, frame-wise and
action-wise (AW) means, PCK at 150 mm and AUC (the protocol of ``uplift.evaluate``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from .metrics import (
    AUC_THRESHOLDS_MATLAB,
    AUC_THRESHOLDS_PAPER,
    joint_errors,
    mpjpe_per_pose,
    n_mpjpe_per_pose,
    p_mpjpe_per_pose,
)
from .report import _POSE_METRICS, H36M_ACTIONS


def pose_errors(pred: np.ndarray, gt: np.ndarray, root: int) -> dict[str, np.ndarray]:
    """Per-frame MPJPE, N-MPJPE, P-MPJPE (mm) and joint errors (T, J) (mm)."""
    p, g = torch.from_numpy(np.asarray(pred, np.float64)), torch.from_numpy(
        np.asarray(gt, np.float64))
    return {"mpjpe_mm": 1000 * mpjpe_per_pose(p, g, root).numpy(),
            "n_mpjpe_mm": 1000 * n_mpjpe_per_pose(p, g, root).numpy(),
            "p_mpjpe_mm": 1000 * p_mpjpe_per_pose(p, g).numpy(),
            "joints_mm": 1000 * joint_errors(p, g, root).numpy()}


def summarise(errors: dict[str, np.ndarray], actions: np.ndarray | None) -> dict[str, Any]:
    """Frame-wise means of per-frame errors and, with `actions` (F,), per-action means and
    their mean (``aw_*``, over the actions present)."""
    out: dict[str, Any] = {"frames": int(len(errors["mpjpe_mm"]))}
    for key in _POSE_METRICS:
        out[key] = float(np.mean(errors[key])) if len(errors[key]) else math.nan
    if actions is not None:
        per = {}
        for a in sorted(set(actions.tolist()), key=_action_order):
            sel = actions == a
            per[a] = {"frames": int(sel.sum()),
                      **{k: float(np.mean(errors[k][sel])) for k in _POSE_METRICS}}
        for key in _POSE_METRICS:
            out[f"aw_{key}"] = float(np.mean([v[key] for v in per.values()])) \
                if per else math.nan
        out["per_action"] = per
    return out


def _action_order(a: str) -> tuple[int, str]:
    return (H36M_ACTIONS.index(a) if a in H36M_ACTIONS else len(H36M_ACTIONS), a)


def pck_scores(joint_err_mm: np.ndarray) -> dict[str, float]:
    """PCK at 150 mm and both AUCs (percent) and MPJPE of (F, J) joint errors (mm)."""
    if not joint_err_mm.size:
        return {"pck150_pct": math.nan, "auc_0_150_pct": math.nan, "auc_5_150_pct": math.nan}
    e = joint_err_mm[..., None]
    return {"pck150_pct": 100 * float(np.mean(joint_err_mm <= 150.0)),
            "auc_0_150_pct": 100 * float(np.mean(e <= np.array(AUC_THRESHOLDS_MATLAB))),
            "auc_5_150_pct": 100 * float(np.mean(e <= np.array(AUC_THRESHOLDS_PAPER)))}
