"""The projection of a batch of windows with the lens, and the full in_view check of it.

Windows are coordinate-major planes (``view_tensors``): every step below is one torch
call over whole planes (the three camera-frame coordinates of n windows are one call
per column of the 3 x 3 turn), in place in work buffers (``Scratch``) that stay in the
cache, ``CHUNK_ROWS`` windows at a time. Each value is a function of its own window's
joints and draws only (elementwise steps and per-window minima / maxima), so a window
gets the same bits in any batch.

The full check is ``Camera.visible`` of every joint plus the root depth range, as
minima and maxima per window of the projection the window needs anyway: the near plane
on ``Z``; the image bounds with the margin on the pinhole coordinates and on the
distorted ones (in pinhole units: ``x_lo = (margin - cx) / fx``, ...); the lens's
monotonic range as ``RigTensors.lens_test`` says (for Human3.6M's lenses it holds over
the whole image, so the pinhole bounds imply it and nothing more is computed).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .view_rules import ViewRule
from .view_tensors import LENS_FOLD, LENS_POLY, RigTensors, Scratch, buffer

#: windows projected at a time (their work buffers stay in the CPU's cache)
CHUNK_ROWS = 256


@dataclass
class Projected:
    """Projections of n windows of M frames: cam (3, n, K) m, the camera-frame planes
    (K = M * J); lens (2, n, K), the distorted pinhole coordinates (``lens.distort`` of
    ``X / Z``, ``Y / Z``); root (3, n, M) m, every frame's root in the camera frame."""

    cam: torch.Tensor
    lens: torch.Tensor
    root: torch.Tensor

    @classmethod
    def empty(cls, n: int, size: int, frames: int, like: torch.Tensor,
              scratch: Scratch | None = None, name: str = "out") -> Projected:
        """Uninitialised tensors in `like`'s dtype and device (buffers ``name*`` of
        `scratch`)."""
        return cls(buffer(scratch, name + "_cam", (3, n, size), like),
                   buffer(scratch, name + "_lens", (2, n, size), like),
                   buffer(scratch, name + "_root", (3, n, frames), like))

    def rows(self, rows: slice) -> Projected:
        return Projected(self.cam[:, rows], self.lens[:, rows], self.root[:, rows])


def project(world: torch.Tensor, roots: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
            cam: torch.Tensor, rig: RigTensors, out: Projected, *, clamp: bool = False,
            check: ViewRule | None = None, scratch: Scratch | None = None
            ) -> torch.Tensor | None:
    """Windows through ``A X + b`` into the camera frame and through the lens of their
    cameras; with ``check`` the full check of each.

    Parameters
    ----------
    world : (3, n, K) planes, m, world x, y, z of n windows (K = M * J points each)
    roots : (3, n, M) m, the world root of every frame (the same values as in world)
    A : (n, 3, 3), b : (n, 3) m, the world-to-camera map of each window
    cam : (n,) int64, rig cameras (their lenses); rig : RigTensors in world's dtype
    out : Projected, filled
    clamp : bool, ``X / Z`` and ``Y / Z`` clamped to [-1, 1] before the lens (the authors')
    check : ViewRule or None, its near plane and root depth range are tested
    scratch : Scratch or None, work buffers to reuse

    Returns (n,) bool, whether each window passes the full check (None without check).
    """
    n = world.shape[1]
    fits = torch.empty(n, dtype=torch.bool, device=world.device) if check else None
    for lo in range(0, n, CHUNK_ROWS):
        rows = slice(lo, min(n, lo + CHUNK_ROWS))
        part = out.rows(rows)
        _turn(roots[:, rows], A[rows], b[rows], part.root)
        ok = _project_rows(world[:, rows], A[rows], b[rows], cam[rows], rig, part, clamp,
                           check, scratch)
        if fits is not None:
            fits[rows] = ok
    return fits


def _turn(world: torch.Tensor, A: torch.Tensor, b: torch.Tensor, out: torch.Tensor) -> None:
    """out (3, n, L) = A world + b for planes world (3, n, L): one call per column of A,
    each over the three planes (the same steps for every size of L: the root of a frame
    gets the bits its joint gets)."""
    columns = A.permute(2, 1, 0)[..., None]                             # (3, 3, n, 1)
    torch.mul(world[0:1], columns[0], out=out)
    out.addcmul_(world[1:2], columns[1]).addcmul_(world[2:3], columns[2])
    out.add_(b.T[..., None])


def _project_rows(world: torch.Tensor, A: torch.Tensor, b: torch.Tensor, cam: torch.Tensor,
                  rig: RigTensors, out: Projected, clamp: bool, check: ViewRule | None,
                  scratch: Scratch | None) -> torch.Tensor | None:
    """``project`` of one chunk of rows (the roots done)."""
    _, n, size = world.shape
    _turn(world, A, b, out.cam)
    xy = buffer(scratch, "xy", (2, n, size), world)
    torch.div(out.cam[:2], out.cam[2:3], out=xy)
    if clamp:
        xy.clamp_(-1.0, 1.0)
    r2 = buffer(scratch, "r2", (n, size), world)
    torch.mul(xy[0], xy[0], out=r2).addcmul_(xy[1], xy[1])
    work = buffer(scratch, "work", (n, size), world)
    _distort(xy, r2, work, cam, rig, out.lens)
    if check is None:
        return None
    return _fits(out, xy, r2, work, cam, rig, check)


def _distort(xy: torch.Tensor, r2: torch.Tensor, work: torch.Tensor, cam: torch.Tensor,
             rig: RigTensors, out: torch.Tensor) -> None:
    """``lens.distort`` of pinhole coordinates xy (2, n, K) (r2 = x^2 + y^2, (n, K)) by
    the lenses of cameras ``cam`` (n,) into out (2, n, K) (Horner's rule, in place;
    `work` is overwritten)."""
    k = rig.k[cam].T[..., None]                                         # (3, n, 1)
    p = rig.p[cam].T[..., None]                                         # (2, n, 1)
    x, y = xy[0], xy[1]
    radial = work   # 1 + k1 r2 + k2 r2^2 + k3 r2^3
    torch.mul(r2, k[2], out=radial).add_(k[1]).mul_(r2).add_(k[0]).mul_(r2).add_(1.0)
    opencv = rig.opencv[cam]
    if bool(opencv.any()):
        if not bool(opencv.all()):  # a rig mixing lens models: the formula of each camera
            _distort_mixed(x, y, r2, radial, p[0], p[1], opencv, out)
            return
        # opencv (Brown-Conrady): x radial + 2 p1 x y + p2 (r2 + 2 x^2), y alike
        torch.mul(xy, radial, out=out)
        twice_xy = 2 * x * y
        out[0].addcmul_(twice_xy, p[0]).addcmul_(r2, p[1]).addcmul_(x * x, 2 * p[1])
        out[1].addcmul_(twice_xy, p[1]).addcmul_(r2, p[0]).addcmul_(y * y, 2 * p[0])
        return
    # h36m: x (radial + p1 x + p2 y) + p1 r2, y alike
    radial.addcmul_(x, p[0]).addcmul_(y, p[1])
    torch.mul(xy, radial, out=out).addcmul_(r2, p)


def _distort_mixed(x, y, r2, radial, p1, p2, opencv, out: torch.Tensor) -> None:
    """Both lens formulas, each row taking its camera's (rigs mixing lens models)."""
    tan = x * p1 + y * p2
    x_h, y_h = x * (radial + tan) + p1 * r2, y * (radial + tan) + p2 * r2
    x_cv = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    y_cv = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    mask = opencv[:, None]
    out[0].copy_(torch.where(mask, x_cv, x_h))
    out[1].copy_(torch.where(mask, y_cv, y_h))


def _fits(out: Projected, xy: torch.Tensor, r2: torch.Tensor, work: torch.Tensor,
          cam: torch.Tensor, rig: RigTensors, rule: ViewRule) -> torch.Tensor:
    """(n,) bool: ``Camera.visible``'s tests for every joint (depth beyond the near plane;
    pinhole xy and distorted coordinates (2, n, K) inside the bounds; the lens
    monotonic) and every frame's root depth in the range. `work` is overwritten."""
    bounds = rig.bounds[cam].T                                          # (4, n)
    lo, hi = bounds[0::2], bounds[1::2]                                 # (2, n): x, y
    depth = out.root[2]
    depth_lo, depth_hi = rule.root_depth_m
    ok = (out.cam[2].amin(1) > rule.near_m) & (depth.amin(1) >= depth_lo) \
        & (depth.amax(1) <= depth_hi)
    for planes in (xy, out.lens):
        ok &= ((planes.amin(2) >= lo) & (planes.amax(2) <= hi)).all(0)
    test = rig.lens_test[cam]
    if LENS_FOLD in rig.lens_tests:
        ok &= (test != LENS_FOLD) | (r2.amax(1) < rig.r2_fold_max[cam])
    if LENS_POLY in rig.lens_tests:  # d(r radial(r)) / dr = 1 + 3 k1 r2 + 5 k2 r2^2 + ...
        k = rig.k[cam].T[..., None]
        slope = torch.mul(r2, 7 * k[2], out=work).add_(5 * k[1]).mul_(r2).add_(3 * k[0])
        ok &= (test != LENS_POLY) | (slope.mul_(r2).add_(1.0).amin(1) > 0)
    return ok
