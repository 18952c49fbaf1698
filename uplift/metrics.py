"""Losses and metrics of 3D pose uplifting (torch; poses (..., J, 3), any unit).

MPJPE: mean Euclidean joint error after subtracting the root joint.
N-MPJPE: per-pose least-squares scale s = <p, g> / <p, p> applied first.
P-MPJPE: rigid Procrustes alignment with scale applied first.
PCK / AUC (MPI-INF-3DHP; computed from joint errors by ``scores.pck_scores``): the
fraction of joints within 150 mm and the mean PCK over ``AUC_THRESHOLDS_MATLAB`` (0, 5,
..., 150 mm: 31 thresholds, the dataset's public evaluation script) or
``AUC_THRESHOLDS_PAPER`` (5, ..., 150 mm: 30, the paper's text).
The ``*_per_pose`` functions keep one value per pose (shape ``pred.shape[:-2]``).
"""

from __future__ import annotations

import torch


def root_relative(pose: torch.Tensor, root: int = 0) -> torch.Tensor:
    return pose - pose[..., root: root + 1, :]


#: thresholds of the MPI-INF-3DHP evaluation script (mm): 0:5:150, 31 values
AUC_THRESHOLDS_MATLAB = tuple(float(t) for t in range(0, 151, 5))
#: thresholds of the paper's text, "5-150 mm": 30 values
AUC_THRESHOLDS_PAPER = tuple(float(t) for t in range(5, 151, 5))


def joint_errors(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """(..., J) Euclidean error of every joint of root-relative poses."""
    return (root_relative(pred, root) - root_relative(target, root)).norm(dim=-1)


def mpjpe_per_pose(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """(...,) MPJPE of each pose."""
    return joint_errors(pred, target, root).mean(-1)


def n_mpjpe_per_pose(pred: torch.Tensor, target: torch.Tensor, root: int = 0
                     ) -> torch.Tensor:
    """(...,) MPJPE of each pose after its optimal scale s = <p, g> / <p, p> (root-relative)."""
    p, g = root_relative(pred, root), root_relative(target, root)
    scale = (p * g).sum((-1, -2), keepdim=True) / (p * p).sum((-1, -2), keepdim=True).clamp_min(
        1e-12)
    return (scale * p - g).norm(dim=-1).mean(-1)


def mpjpe(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """Mean per-joint position error of root-relative poses (scalar)."""
    return joint_errors(pred, target, root).mean()


def n_mpjpe(pred: torch.Tensor, target: torch.Tensor, root: int = 0) -> torch.Tensor:
    """MPJPE after the per-pose optimal scale of the (root-relative) prediction."""
    return n_mpjpe_per_pose(pred, target, root).mean()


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


def p_mpjpe_per_pose(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(...,) mean joint error of each pose after its Procrustes alignment."""
    return (procrustes_align(pred, target) - target).norm(dim=-1).mean(-1)


def p_mpjpe(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean joint error after Procrustes alignment (scale, rotation, translation)."""
    return p_mpjpe_per_pose(pred, target).mean()


#: how ``uplift_loss`` makes poses root-relative: "authors" (their train.py: the target
#: only) or "both" (target and prediction, i.e. MPJPE)
LOSS_ROOTS = ("authors", "both")


def uplift_loss(sequence: torch.Tensor, centre: torch.Tensor, target_sequence: torch.Tensor,
                centre_index: int, alpha: tuple[float, float] = (0.5, 0.5), root: int = 0,
                *, loss_root: str = "authors") -> torch.Tensor:
    """alpha_1 * sequence error + alpha_2 * centre error (the paper's training objective):
    the mean Euclidean joint error, of the sequence output against every frame of the
    target and of the centre output against its frame `centre_index`.

    The target is made root-relative. With ``loss_root="authors"`` (their ``train.py``)
    the prediction is scored as it is, so the model learns to put its root at zero and
    every joint, the root too, is scored on its own; with ``"both"`` the predicted root
    is subtracted as well (the sequence and centre MPJPE).

    Parameters
    ----------
    sequence : tensor (B, M, J, 3), the sequence output (metres)
    centre : tensor (B, J, 3), the centre output (metres)
    target_sequence : tensor (B, M, J, 3), the ground truth (metres, any origin)
    centre_index : int, the centre frame of the window (M // 2)
    alpha : (sequence weight, centre weight)
    root : int, the root joint
    loss_root : str, one of ``LOSS_ROOTS``
    """
    if loss_root not in LOSS_ROOTS:
        raise ValueError(f"loss_root must be one of {', '.join(LOSS_ROOTS)}, got {loss_root!r}")
    target = root_relative(target_sequence, root)
    if loss_root == "both":
        sequence, centre = root_relative(sequence, root), root_relative(centre, root)
    return alpha[0] * (sequence - target).norm(dim=-1).mean() + \
        alpha[1] * (centre - target[:, centre_index]).norm(dim=-1).mean()
