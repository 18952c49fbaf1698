"""The view rules of ``view_rules`` for a whole batch of windows at once, in torch, on the
device the windows are on (CPU or CUDA), in float32 or float64: ``views_batch`` draws
either rule's views of coordinate-major world planes (3, B, M, J).

The pieces: ``view_tensors`` (the rig's cameras as tensors, the draws, the views, work
buffers), ``view_project`` (the projection with the lens and the full in_view check),
``view_search`` (the in_view search) and, here, the authors' rule. Results are a pure
function of each window's joints and draws: a batch equals its windows one by one on
the same device and dtype (tested).
"""

from __future__ import annotations

import numpy as np
import torch

from .view_project import Projected, project
from .view_rules import ViewRule
from .view_search import in_view_batch
from .view_tensors import BatchViews, Draws, RigTensors, Scratch


def authors_batch(world: torch.Tensor, roots: torch.Tensor, rig: RigTensors, draws: Draws,
                  mirrored: torch.Tensor | None = None, scratch: Scratch | None = None
                  ) -> BatchViews:
    """``view_rules.authors_window`` of every window.

    Parameters
    ----------
    world : tensor (3, B, M, J), m, world x, y, z planes of the windows (float32 or
        float64, the compute dtype); the joints of ``mirrored`` windows already swapped
        left / right
    roots : tensor (3, B, M), m, the root joint's planes (``world[..., root]``, contiguous)
    rig : RigTensors on their device, in their dtype; draws : Draws of the B windows
    mirrored : (B,) bool tensor or None: windows mirrored in the world (x negated here)
    scratch : Scratch or None, work buffers to reuse
    """
    _, b, m, j = world.shape
    dev = world.device
    u = torch.as_tensor(draws.uniform(np.arange(b), 0, 1)[:, 0], device=dev)
    cam = (u * rig.count).long().clamp_(max=rig.count - 1)
    A = rig.R[cam]
    if mirrored is not None:  # the world's x negated: the first column of R
        A = A.clone()
        A[:, :, 0] *= 1.0 - 2.0 * mirrored[:, None].to(A.dtype)
    out = Projected.empty(b, m * j, m, world, scratch)
    project(world.reshape(3, b, m * j), roots, A, rig.t[cam], cam, rig, out, clamp=True,
            scratch=scratch)
    zeros = torch.zeros(b, dtype=torch.float64, device=dev)
    return BatchViews(cam, zeros, torch.zeros(b, 3, dtype=torch.float64, device=dev),
                      torch.ones(b, dtype=torch.bool, device=dev),
                      out.cam.view(3, b, m, j), out.lens.view(2, b, m, j), out.root,
                      rig.f_norm[cam], rig.c_norm[cam])


def views_batch(world: torch.Tensor, roots: torch.Tensor, rig: RigTensors, draws: Draws,
                rule: ViewRule, mirrored: torch.Tensor | None = None,
                scratch: Scratch | None = None) -> BatchViews:
    """The views of ``rule.rule`` (``authors_batch`` or ``in_view_batch``) of world planes
    (3, B, M, J) with root planes (3, B, M); ``mirrored``: authors rule only (see there)."""
    if rule.rule == "authors":
        return authors_batch(world, roots, rig, draws, mirrored, scratch)
    return in_view_batch(world, roots, rig, draws, rule, scratch)


__all__ = ["BatchViews", "Draws", "RigTensors", "Scratch", "authors_batch",
           "in_view_batch", "views_batch"]
