"""Losses and metrics of 3D pose uplifting (torch; poses (..., J, 3), any unit).

MPJPE: mean Euclidean joint error after subtracting the root joint.
N-MPJPE: per-pose least-squares scale s = <p, g> / <p, p> applied first.
P-MPJPE: rigid Procrustes alignment with scale applied first.
PCK / AUC (MPI-INF-3DHP): fraction of joints within 150 mm, and the mean PCK over
thresholds 5, 10, ..., 150 mm (30 thresholds), on root-relative poses in millimetres.
"""

from __future__ import annotations

import torch


def root_relative(pose: torch.Tensor, root: int = 0) -> torch.Tensor:
    return pose - pose[..., root: root + 1, :]


def mpjpe(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """Mean per-joint position error of root-relative poses (scalar)."""
    return (root_relative(pred, root) - root_relative(target, root)).norm(dim=-1).mean()


def n_mpjpe(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """MPJPE after the per-pose optimal scale of the (root-relative) prediction."""
    p, g = root_relative(pred, root), root_relative(target, root)
    scale = (p * g).sum((-1, -2), keepdim=True) / (p * p).sum((-1, -2), keepdim=True).clamp_min(
        1e-12)
    return (scale * p - g).norm(dim=-1).mean()


def procrustes_align(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """pred (..., J, 3) moved by the similarity transform (rotation, scale, translation)
    that best fits target in least squares."""
    mp, mt = pred.mean(-2, keepdim=True), target.mean(-2, keepdim=True)
    p, t = pred - mp, target - mt
    u, s, vh = torch.linalg.svd(p.transpose(-1, -2) @ t)         # (..., 3, 3)
    d = torch.sign(torch.linalg.det(u @ vh))                      # no reflections
    fix = torch.ones_like(s)
    fix[..., -1] = d
    rot = u @ torch.diag_embed(fix) @ vh                          # applied as p @ rot
    scale = (s * fix).sum(-1)[..., None, None] / (p * p).sum((-1, -2), keepdim=True)
    return scale * p @ rot + mt


def p_mpjpe(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean joint error after Procrustes alignment (scale, rotation, translation)."""
    return (procrustes_align(pred, target) - target).norm(dim=-1).mean()


def pck(pred_mm: torch.Tensor, target_mm: torch.Tensor, threshold_mm: float = 150.0,
        root: int = 0) -> torch.Tensor:
    """Fraction of root-relative joints within `threshold_mm`."""
    err = (root_relative(pred_mm, root) - root_relative(target_mm, root)).norm(dim=-1)
    return (err <= threshold_mm).float().mean()


def auc(pred_mm: torch.Tensor, target_mm: torch.Tensor, root: int = 0) -> torch.Tensor:
    """Mean PCK over the thresholds 5, 10, ..., 150 mm."""
    err = (root_relative(pred_mm, root) - root_relative(target_mm, root)).norm(dim=-1)
    thresholds = torch.arange(5.0, 151.0, 5.0, dtype=err.dtype, device=err.device)  # 30
    return (err[..., None] <= thresholds).float().mean()


def uplift_loss(sequence: torch.Tensor, centre: torch.Tensor, target_sequence: torch.Tensor,
                centre_index: int, alpha: tuple[float, float] = (0.5, 0.5), root: int = 0
                ) -> torch.Tensor:
    """alpha_1 * sequence MPJPE + alpha_2 * centre MPJPE (the paper's training objective).

    sequence, target_sequence: (B, M, J, 3); centre: (B, J, 3)."""
    return alpha[0] * mpjpe(sequence, target_sequence, root) + \
        alpha[1] * mpjpe(centre, target_sequence[:, centre_index], root)
