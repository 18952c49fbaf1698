"""The view rules of ``view_rules`` for a whole batch of windows at once, in torch, on the
device the windows are on (CPU or CUDA), in float32 or float64.

Same draws, same decisions: the in_view search takes, per window, the first candidate in
(attempt, floor point) order whose placement keeps every joint visible, else the one with
the largest worst slack, exactly as ``view_rules.in_view_window``; only how it gets there
differs:

- Screening. For one camera and yaw the camera-frame joints of a candidate are
  ``Q + d``: ``Q = R Rz(yaw) (X - pivot)`` does not depend on the floor point, ``d = R
  (target, 0) + t`` does not depend on the joint. Each image bound is linear in the
  point (``X - x_lo Z >= 0``, ...), so a bound holds for every point exactly when the
  least of ``Q``'s values holds with ``d``'s added: 5 minima per (window, attempt) over
  the coarse frames' joints, 2 over every frame's root depth, and every floor point is
  then 7 sums and comparisons. Passing is necessary for fitting (the coarse frames are
  some of the frames, the pinhole bounds part of ``Camera.visible``) and the worst of
  the 7 sums is ``view_rules.worst_slack``.
- The full check runs on the first screened candidate of each window only, as the
  projection the window needs anyway (all frames, with the lens): ``Camera.visible``'s
  tests as minima and maxima per window, the lens's monotonic range as ``r^2`` below the
  first positive root of ``d(r radial(r)) / dr`` (``RigTensors.r2_fold_max``). A window
  that fails it goes on to its next screened candidate. While every window is unplaced,
  all of them are projected at once (those without a candidate for nothing).
- Attempts go in blocks (``BLOCK_ENDS``: the first attempt for every window, the next
  three for the windows still unplaced, then the rest).

Memory traffic, not arithmetic, is what costs on a CPU: windows are planes (B, 3, M * J)
(window-major, x y z), one batched 3 x 3 product turns them into the camera frame, and
the lens runs as in-place steps on ``CHUNK_ROWS`` windows at a time in reused work
buffers (``Scratch``), which stay in the cache. Results are a pure function of each
window's joints and draws: a batch equals its windows one by one on the same device and
dtype (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..cameras import Rig
from .view_rules import ViewRule, spread
from .windows import sample_words, uniform

#: first random stream of the view draws (streams 1-3 are stride, phase and flip)
FIRST_STREAM = 16
#: where blocks of attempts end: every window makes the first block's, the windows
#: still unplaced the next block's, ... (on the bench corpus 87 % of windows are placed
#: by their first attempt, 96 % by their third)
BLOCK_ENDS = (1, 4)
#: windows projected at a time (their work buffers stay in the CPU's cache)
CHUNK_ROWS = 128


class Draws:
    """The uniform draws of windows ``index`` (B,) in pass ``epoch``: a pure function of
    (seed, epoch, window index, stream) (``windows.sample_words``), so a window draws the
    same values in any batch. Stream ``FIRST_STREAM + s`` is draw s of the rule
    (authors: the camera; in_view attempt a: ``a * streams_per_attempt`` + camera, yaw,
    floor points)."""

    def __init__(self, seed: int, epoch: int, index: np.ndarray) -> None:
        self.seed, self.epoch = seed, epoch
        self.index = np.asarray(index, dtype=np.int64).reshape(-1)

    def uniform(self, rows: np.ndarray, first: int, count: int) -> np.ndarray:
        """(len(rows), count) float64 in [0, 1): draws first .. first + count - 1 of the
        windows at positions ``rows`` of ``index``."""
        streams = FIRST_STREAM + np.arange(first, first + count)
        return uniform(sample_words(self.seed, self.epoch, self.index[rows], streams))


@dataclass
class RigTensors:
    """A rig's cameras (C of them) as tensors on one device (float64; ``cast``).

    R (C, 3, 3), t (C, 3) m: world to camera. f_norm, c_norm (C, 2): focal lengths and
    principal point in normalised 2D (``2 f / w``, ``2 c / w - [1, h / w]``). k (C, 3),
    p (C, 2): the lens. opencv (C,) bool. bounds (C, 4): x_lo, x_hi, y_lo, y_hi, the
    image with the margin in pinhole coordinates (``x = X / Z``). r2_fold_max (C,): the
    lens is monotonic for ``r^2`` below it (inf: everywhere). centre_xy (C, 2) m, heading
    (C,) rad, half_fov (C,) rad: the floor position, viewing direction and horizontal
    half field of view. region_lo, region_hi (2,) m: the floor region.
    """

    R: torch.Tensor
    t: torch.Tensor
    f_norm: torch.Tensor
    c_norm: torch.Tensor
    k: torch.Tensor
    p: torch.Tensor
    opencv: torch.Tensor
    bounds: torch.Tensor
    r2_fold_max: torch.Tensor
    centre_xy: torch.Tensor
    heading: torch.Tensor
    half_fov: torch.Tensor
    region_lo: torch.Tensor
    region_hi: torch.Tensor

    @classmethod
    def of(cls, rig: Rig, margin_px: float, device: torch.device | str) -> RigTensors:
        """The rig's cameras; margin_px (px) sets ``bounds``."""
        cams = rig.cameras
        size = np.array([[c.width, c.height] for c in cams], np.float64)
        f = np.array([[c.fx, c.fy] for c in cams])
        c = np.array([[c.cx, c.cy] for c in cams])
        m = margin_px
        bounds = np.stack([(m - c[:, 0]) / f[:, 0], (size[:, 0] - m - c[:, 0]) / f[:, 0],
                           (m - c[:, 1]) / f[:, 1], (size[:, 1] - m - c[:, 1]) / f[:, 1]], 1)
        axis = np.array([cam.axis_world[:2] for cam in cams])
        values = {
            "R": np.stack([cam.R for cam in cams]), "t": np.stack([cam.t for cam in cams]),
            "f_norm": 2 * f / size[:, :1],
            "c_norm": 2 * c / size[:, :1] - np.stack([np.ones(len(cams)),
                                                      size[:, 1] / size[:, 0]], 1),
            "k": np.stack([cam.k for cam in cams]), "p": np.stack([cam.p for cam in cams]),
            "opencv": np.array([cam.opencv_model for cam in cams]), "bounds": bounds,
            "r2_fold_max": np.array([_fold(cam.k) for cam in cams]),
            "centre_xy": np.array([cam.centre_m[:2] for cam in cams]),
            "heading": np.arctan2(axis[:, 1], axis[:, 0]),
            "half_fov": np.arctan2(size[:, 0] / 2, f[:, 0]),
            "region_lo": rig.region.lo_m, "region_hi": rig.region.hi_m,
        }
        return cls(**{k: torch.as_tensor(v, device=device) for k, v in values.items()})

    @property
    def count(self) -> int:
        return len(self.R)

    def cast(self, dtype: torch.dtype) -> RigTensors:
        """The same cameras with every float tensor in `dtype`."""
        return RigTensors(**{k: v.to(dtype) if v.is_floating_point() else v
                             for k, v in vars(self).items()})


def _fold(k: np.ndarray) -> float:
    """The least r^2 > 0 where ``1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6`` (the derivative of
    ``r radial(r)``) reaches 0, or inf: below it the lens is monotonic
    (``Camera.lens_monotonic``)."""
    roots = np.roots([7 * k[2], 5 * k[1], 3 * k[0], 1.0])
    real = roots[(abs(roots.imag) < 1e-12) & (roots.real > 0)].real
    return float(real.min()) if len(real) else math.inf


@dataclass
class BatchViews:
    """Views of B windows of M frames and J joints (tensors on the windows' device).

    camera: (B,) int64 rig camera. yaw_rad (B,), offset_m (B, 3): float64, the placement
    (0 for the authors rule). placed: (B,) bool, False where the in_view rule fell back.
    cam: (B, 3, M, J) camera-frame x, y, z (m); uv: (B, 2, M, J) normalised 2D; in the
    dtype the views were computed in (work buffers of ``Scratch`` when one was given:
    valid until its next use).
    """

    camera: torch.Tensor
    yaw_rad: torch.Tensor
    offset_m: torch.Tensor
    placed: torch.Tensor
    cam: torch.Tensor
    uv: torch.Tensor

    def joints_3d_camera(self) -> torch.Tensor:
        """(B, M, J, 3) m, a new tensor."""
        return self.cam.permute(0, 2, 3, 1).contiguous()

    def pose_2d(self) -> torch.Tensor:
        """(B, M, J, 2) normalised 2D, a new tensor."""
        return self.uv.permute(0, 2, 3, 1).contiguous()


class Scratch:
    """Work buffers kept from one batch to the next (a new tensor of a few MB per step
    costs more than the arithmetic done on it: fresh pages from the kernel each time)."""

    def __init__(self) -> None:
        self._buffers: dict[str, torch.Tensor] = {}

    def get(self, name: str, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
        """An uninitialised tensor of `shape` with `like`'s dtype and device: the start
        of buffer `name` (grown when too small)."""
        size = math.prod(shape)
        t = self._buffers.get(name)
        if t is None or t.numel() < size or t.dtype != like.dtype or t.device != like.device:
            t = self._buffers[name] = torch.empty(size, dtype=like.dtype, device=like.device)
        return t[:size].view(shape)


def _buffer(scratch: Scratch | None, name: str, shape: tuple[int, ...],
            like: torch.Tensor) -> torch.Tensor:
    if scratch is None:
        return torch.empty(shape, dtype=like.dtype, device=like.device)
    return scratch.get(name, shape, like)


# ------------------------------------------------------------------ projection


@dataclass
class _Projected:
    """What ``_project`` gives: cam (n, 3, K) camera-frame m, uv (n, 2, K) normalised 2D,
    fits (n,) bool (only when checked)."""

    cam: torch.Tensor
    uv: torch.Tensor
    fits: torch.Tensor | None = None


def _col(value: torch.Tensor) -> torch.Tensor:
    """(n,) -> (n, 1), to broadcast over (n, K)."""
    return value[:, None]


def _project(planes: torch.Tensor, A: torch.Tensor, b: torch.Tensor, cam: torch.Tensor,
             rig: RigTensors, *, clamp: bool = False, check: ViewRule | None = None,
             root: int = 0, joints: int = 1, out: _Projected | None = None,
             scratch: Scratch | None = None) -> _Projected:
    """World planes (n, 3, K) m (x, y, z; K = M * J) through ``A X + b`` (A (n, 3, 3),
    b (n, 3)) into the camera frame, projected with the lens of cameras ``cam`` (n,) to
    normalised 2D (``clamp``: x/z, y/z clamped to [-1, 1] before the lens, the authors'
    way); with ``check`` the in_view test of every joint and of every frame's root depth
    (``root`` of ``joints`` per frame). Results go to ``out``'s tensors when given."""
    n, _, size = planes.shape
    if out is None:
        out = _Projected(planes.new_empty(n, 3, size), planes.new_empty(n, 2, size))
    if check is not None:
        out.fits = torch.empty(n, dtype=torch.bool, device=planes.device)
    for lo in range(0, n, CHUNK_ROWS):
        rows = slice(lo, min(n, lo + CHUNK_ROWS))
        part = _Projected(out.cam[rows], out.uv[rows],
                          None if out.fits is None else out.fits[rows])
        _project_rows(planes[rows], A[rows], b[rows], cam[rows], rig, part, clamp, check,
                      root, joints, scratch)
    return out


def _project_rows(planes: torch.Tensor, A: torch.Tensor, b: torch.Tensor, cam: torch.Tensor,
                  rig: RigTensors, out: _Projected, clamp: bool, check: ViewRule | None,
                  root: int, joints: int, scratch: Scratch | None) -> None:
    """``_project`` of one chunk of rows, every step in place."""
    n, _, size = planes.shape
    like = planes
    torch.baddbmm(b[:, :, None], A, planes, out=out.cam)
    xy = _buffer(scratch, "xy", (n, 2, size), like)
    r2, work = (_buffer(scratch, name, (n, size), like) for name in ("r2", "work"))
    torch.reciprocal(out.cam[:, 2], out=work)
    torch.mul(out.cam[:, :2], work[:, None], out=xy)
    if clamp:
        xy.clamp_(-1.0, 1.0)
    x, y = xy[:, 0], xy[:, 1]
    torch.mul(x, x, out=r2).addcmul_(y, y)
    _distort(x, y, r2, work, cam, rig, out.uv)
    if check is not None:
        out.fits.copy_(_fits(out, xy, r2, cam, rig, check, root, joints))
    out.uv.mul_(rig.f_norm[cam][:, :, None]).add_(rig.c_norm[cam][:, :, None])


def _within(a: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """(n,) bool: every value of rows a (n, C, K) in [lo, hi] (n, C) of its coordinate
    (two reductions, no boolean tensor as large as a)."""
    return ((a.amin(2) >= lo) & (a.amax(2) <= hi)).all(1)


def _distort(x: torch.Tensor, y: torch.Tensor, r2: torch.Tensor, work: torch.Tensor,
             cam: torch.Tensor, rig: RigTensors, uv: torch.Tensor) -> None:
    """``lens.distort`` of pinhole coordinates x, y (n, K) (r2 = x^2 + y^2) by the lenses
    of cameras ``cam`` (n,) into uv (n, 2, K) (Horner's rule, in place; `work` is
    overwritten)."""
    k, p = rig.k[cam], rig.p[cam]
    k1, k2, k3 = (_col(k[:, i]) for i in range(3))
    p1, p2 = _col(p[:, 0]), _col(p[:, 1])
    u, v = uv[:, 0], uv[:, 1]
    radial = u   # 1 + k1 r2 + k2 r2^2 + k3 r2^3, then the distorted x in its place
    torch.mul(r2, k3, out=radial).add_(k2).mul_(r2).add_(k1).mul_(r2).add_(1.0)
    opencv = rig.opencv[cam]
    if bool(opencv.any()):
        if not bool(opencv.all()):  # a rig mixing lens models: the formula of each camera
            _distort_mixed(x, y, r2, radial, p1, p2, opencv, uv)
            return
        # opencv (Brown-Conrady): x radial + 2 p1 x y + p2 (r2 + 2 x^2), y alike
        torch.mul(x, y, out=work).mul_(2.0)                              # 2 x y
        torch.mul(y, radial, out=v).addcmul_(work, p2).addcmul_(r2, p1)
        v.addcmul_(y * y, 2 * p1)
        u.mul_(x).addcmul_(work, p1).addcmul_(r2, p2).addcmul_(x * x, 2 * p2)
        return
    # h36m: x (radial + p1 x + p2 y) + p1 r2, y alike
    torch.mul(x, p1, out=work).addcmul_(y, p2).add_(radial)
    torch.mul(y, work, out=v).addcmul_(r2, p2)
    torch.mul(x, work, out=u).addcmul_(r2, p1)


def _distort_mixed(x, y, r2, radial, p1, p2, opencv, uv: torch.Tensor) -> None:
    """Both lens formulas, each row taking its camera's (rigs mixing lens models)."""
    tan = x * p1 + y * p2
    x_h, y_h = x * (radial + tan) + p1 * r2, y * (radial + tan) + p2 * r2
    x_cv = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    y_cv = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    mask = opencv[:, None]
    uv[:, 0].copy_(torch.where(mask, x_cv, x_h))
    uv[:, 1].copy_(torch.where(mask, y_cv, y_h))


def _fits(out: _Projected, xy: torch.Tensor, r2: torch.Tensor, cam: torch.Tensor,
          rig: RigTensors, rule: ViewRule, root: int, joints: int) -> torch.Tensor:
    """(n,) bool: ``Camera.visible``'s tests for every joint (in front of near_m; pinhole
    coordinates xy (n, 2, K) and distorted ones, in ``out.uv`` before they are
    normalised, inside the bounds; the lens monotonic) and every frame's root depth in
    the range."""
    n = len(cam)
    bounds = rig.bounds[cam]
    lo_xy, hi_xy = bounds[:, 0::2], bounds[:, 1::2]                    # (n, 2)
    z = out.cam[:, 2]
    depth = z.reshape(n, -1, joints)[:, :, root]
    lo, hi = rule.root_depth_m
    return ((z.amin(1) > rule.near_m) & _within(xy, lo_xy, hi_xy)
            & _within(out.uv, lo_xy, hi_xy) & (r2.amax(1) < rig.r2_fold_max[cam])
            & (depth.amin(1) >= lo) & (depth.amax(1) <= hi))


def _rotation_z(R: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """R @ Rz(yaw) for rotations R (..., 3, 3) and yaws given by cos, sin (...,)."""
    c, s = cos[..., None], sin[..., None]
    return torch.stack([R[..., 0] * c + R[..., 1] * s, R[..., 1] * c - R[..., 0] * s,
                        R[..., 2]], -1)


# ------------------------------------------------------------------ the rules


def authors_batch(planes: torch.Tensor, rig: RigTensors, draws: Draws,
                  mirrored: torch.Tensor | None = None, scratch: Scratch | None = None
                  ) -> BatchViews:
    """``view_rules.authors_window`` of every window.

    Parameters
    ----------
    planes : tensor (B, 3, M, J), m, world x, y, z of the windows (float32 or float64, the
        compute dtype); the joints of ``mirrored`` windows already swapped left / right
    rig : RigTensors on their device, in their dtype; draws : Draws of the B windows
    mirrored : (B,) bool tensor or None: windows mirrored in the world (x negated here)
    scratch : Scratch or None, work buffers to reuse
    """
    b, _, m, j = planes.shape
    dev = planes.device
    u = torch.as_tensor(draws.uniform(np.arange(b), 0, 1)[:, 0], device=dev)
    cam = (u * rig.count).long().clamp_(max=rig.count - 1)
    A = rig.R[cam]
    if mirrored is not None:  # the world's x negated: the first column of R
        A = A.clone()
        A[:, :, 0] *= 1.0 - 2.0 * mirrored[:, None].to(A.dtype)
    out = _project(planes.reshape(b, 3, m * j), A, rig.t[cam], cam, rig, clamp=True,
                   out=_outputs(scratch, b, m * j, planes), scratch=scratch)
    zeros = torch.zeros(b, dtype=torch.float64, device=dev)
    return BatchViews(cam, zeros, torch.zeros(b, 3, dtype=torch.float64, device=dev),
                      torch.ones(b, dtype=torch.bool, device=dev),
                      out.cam.view(b, 3, m, j), out.uv.view(b, 2, m, j))


def _outputs(scratch: Scratch | None, n: int, size: int, like: torch.Tensor,
             prefix: str = "out") -> _Projected:
    """Output tensors cam (n, 3, size), uv (n, 2, size) (work buffers ``prefix`` of
    `scratch`)."""
    return _Projected(_buffer(scratch, prefix + "cam", (n, 3, size), like),
                      _buffer(scratch, prefix + "uv", (n, 2, size), like))


@dataclass
class _Candidates:
    """The candidates of n windows in a attempts, K floor points each: cam (n, a) int64,
    yaw (n, a) rad float64, target (n, a, K, 2) m, screened (n, a * K) bool (in (attempt,
    point) order), worst (n, a * K) worst slack m."""

    cam: torch.Tensor
    yaw: torch.Tensor
    target: torch.Tensor
    screened: torch.Tensor
    worst: torch.Tensor

    def at(self, local: torch.Tensor, flat: torch.Tensor
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(camera, yaw, floor point) of candidate ``flat`` of rows ``local``."""
        k = self.target.shape[2]
        attempt, point = flat // k, flat % k
        return (self.cam[local, attempt], self.yaw[local, attempt],
                self.target[local, attempt, point])

    def take(self, rows: torch.Tensor) -> _Candidates:
        """The candidates of rows ``rows`` only."""
        return _Candidates(*(t[rows] for t in (self.cam, self.yaw, self.target,
                                               self.screened, self.worst)))

    @staticmethod
    def join(a: _Candidates, b: _Candidates) -> _Candidates:
        """a's attempts, then b's, of the same windows."""
        return _Candidates(*(torch.cat([x, y], 1) for x, y in zip(
            (a.cam, a.yaw, a.target, a.screened, a.worst),
            (b.cam, b.yaw, b.target, b.screened, b.worst), strict=True)))


def _least(weights: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(n, F): the least of ``w . p`` over the points p of each window, for weights
    (n, F, 3) and points (n, 3, P) (written out: faster than a (3 x P) matmul)."""
    values = weights[..., 0:1] * points[:, None, 0]
    values.addcmul_(weights[..., 1:2], points[:, None, 1])
    return values.addcmul_(weights[..., 2:3], points[:, None, 2]).amin(-1)


def _candidates(u: torch.Tensor, points: torch.Tensor, roots: torch.Tensor,
                rig: RigTensors, rule: ViewRule) -> _Candidates:
    """Candidates from draws u (n, a, 2 + 2K) float64, screened on the coarse joints
    ``points`` (n, 3, P) and every frame's root ``roots`` (n, 3, M), both relative to the
    pivot, in the rig tensors' dtype (the compute dtype)."""
    n, a, _ = u.shape
    cam = (u[..., 0] * rig.count).long().clamp_(max=rig.count - 1)
    yaw = -math.pi + 2 * math.pi * u[..., 1]                            # float64
    R = rig.R[cam]                                                      # (n, a, 3, 3)
    cos, sin = torch.cos(yaw).to(R.dtype), torch.sin(yaw).to(R.dtype)
    A = _rotation_z(R, cos, sin)
    x_lo, x_hi, y_lo, y_hi = (v[..., None] for v in rig.bounds[cam].unbind(-1))
    # image-bound functionals of the camera-frame point A p: Z, X - x_lo Z, x_hi Z - X, ...
    a0, a1, a2 = A[..., 0, :], A[..., 1, :], A[..., 2, :]
    weights = torch.stack([a2, a0 - x_lo * a2, x_hi * a2 - a0, a1 - y_lo * a2,
                           y_hi * a2 - a1], -2)                          # (n, a, 5, 3)
    least = _least(weights.reshape(n, a * 5, 3), points).reshape(n, a, 5)
    # over every frame's root: depth (A p)_z and, turned by the yaw, x and y (both signs)
    zero = torch.zeros_like(cos)
    turn_x, turn_y = torch.stack([cos, -sin, zero], -1), torch.stack([sin, cos, zero], -1)
    root_w = torch.stack([a2, -a2, turn_x, -turn_x, turn_y, -turn_y], -2)  # (n, a, 6, 3)
    root_least = _least(root_w.reshape(n, a * 6, 3), roots).reshape(n, a, 6)
    draws = u[..., 2:].reshape(n, a, rule.candidates, 2).to(R.dtype)
    if rule.floor == "region":
        turned_lo = root_least[..., [2, 4]]                              # (n, a, 2)
        turned_hi = -root_least[..., [3, 5]]
        slack = rule.root_slack_m
        lo = torch.maximum(rig.region_lo, rig.region_lo - slack - turned_lo)
        hi = torch.minimum(rig.region_hi, rig.region_hi + slack - turned_hi)
        target = lo[..., None, :] + draws * (hi - lo)[..., None, :]
        feasible = (lo <= hi).all(-1)
    else:
        near, far = rule.root_depth_m
        distance = near + (far - near) * draws[..., 0]
        angle = rig.heading[cam][..., None] + rig.half_fov[cam][..., None] * (
            2 * draws[..., 1] - 1)
        target = rig.centre_xy[cam][..., None, :] + distance[..., None] * torch.stack(
            [torch.cos(angle), torch.sin(angle)], -1)
        feasible = torch.ones(n, a, dtype=torch.bool, device=u.device)
    # camera-frame translation of each floor point: R (tx, ty, 0) + t   (n, a, K, 3)
    d = (R[..., None, :, 0] * target[..., 0:1] + R[..., None, :, 1] * target[..., 1:2]
         + rig.t[cam][..., None, :])
    dx, dy, dz = d.unbind(-1)
    lo_m, hi_m = rule.root_depth_m
    slacks = torch.stack([
        least[..., 0:1] + dz - rule.near_m,
        least[..., 1:2] + dx - x_lo * dz, least[..., 2:3] + x_hi * dz - dx,
        least[..., 3:4] + dy - y_lo * dz, least[..., 4:5] + y_hi * dz - dy,
        root_least[..., 0:1] + dz - lo_m, hi_m + root_least[..., 1:2] - dz], -1)
    screened = (slacks[..., 0] > 0) & (slacks[..., 1:] >= 0).all(-1) & feasible[..., None]
    return _Candidates(cam, yaw, target, screened.reshape(n, -1),
                       slacks.amin(-1).reshape(n, -1))


class _Search:
    """The in_view search state of B windows: what each has found or fallen back to."""

    def __init__(self, planes: torch.Tensor, rule: ViewRule, root: int,
                 scratch: Scratch | None, rig: RigTensors) -> None:
        b, _, m, j = planes.shape
        self.rig = rig
        dev, dtype = planes.device, planes.dtype
        self.planes = planes.reshape(b, 3, m * j)
        self.rule, self.root, self.m, self.j, self.scratch = rule, root, m, j, scratch
        roots = planes[:, :, :, root]                                   # (B, 3, M)
        self.pivot = (roots[:, :2].amin(2) + roots[:, :2].amax(2)) / 2   # (B, 2)
        pivot3 = torch.nn.functional.pad(self.pivot, (0, 1))[:, :, None]  # (B, 3, 1)
        coarse = torch.as_tensor(spread(m, rule.coarse_frames), device=dev)
        self.points = (planes.index_select(2, coarse).reshape(b, 3, -1)
                       - pivot3)                                        # (B, 3, P)
        self.roots = roots - pivot3                                     # (B, 3, M)
        self.placed = torch.zeros(b, dtype=torch.bool, device=dev)
        self.cam = torch.zeros(b, dtype=torch.int64, device=dev)
        self.yaw = torch.zeros(b, dtype=torch.float64, device=dev)
        self.target = torch.zeros(b, 2, dtype=dtype, device=dev)
        self.best = torch.full((b,), -math.inf, dtype=dtype, device=dev)
        self.out = _outputs(scratch, b, m * j, planes)

    def affine(self, rows: torch.Tensor, cam: torch.Tensor, yaw: torch.Tensor,
               target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(A (n, 3, 3), b (n, 3)) in the compute dtype: camera-frame joints ``A X + b`` of
        windows ``rows`` placed with yaws ``yaw`` (n,) rad (float64) and pivot floor points
        ``target`` (n, 2) m."""
        R = self.rig.R[cam]
        A = _rotation_z(R, torch.cos(yaw).to(R.dtype), torch.sin(yaw).to(R.dtype))
        offset = self.offset(rows, yaw, target)
        return A, torch.einsum("nij,nj->ni", R, offset) + self.rig.t[cam]

    def offset(self, rows: torch.Tensor, yaw: torch.Tensor, target: torch.Tensor
               ) -> torch.Tensor:
        """(n, 3) m: the floor translation after the turn, ``target - Rz pivot`` (z = 0)."""
        c, s = torch.cos(yaw).to(target.dtype), torch.sin(yaw).to(target.dtype)
        px, py = self.pivot[rows, 0], self.pivot[rows, 1]
        return torch.stack([target[:, 0] - (c * px - s * py), target[:, 1] - (s * px + c * py),
                            torch.zeros_like(px)], -1)

    def project(self, rows: torch.Tensor, cam: torch.Tensor, yaw: torch.Tensor,
                target: torch.Tensor, check: bool) -> _Projected:
        """The projection of windows ``rows`` (ascending) so placed; all B windows at once
        are computed straight into the output tensors, fewer into work buffers."""
        A, b = self.affine(rows, cam, yaw, target)
        whole = len(rows) == len(self.planes)
        out = self.out if whole else _outputs(self.scratch, len(rows), self.planes.shape[2],
                                              self.planes, "part")
        return _project(self.planes if whole else self.planes[rows], A, b, cam, self.rig,
                        check=self.rule if check else None, root=self.root, joints=self.j,
                        out=out, scratch=self.scratch)

    def remember(self, rows: torch.Tensor, cand: _Candidates, local: torch.Tensor,
                 flat: torch.Tensor) -> None:
        """Windows ``rows`` take candidate ``flat`` of rows ``local`` of ``cand``."""
        self.cam[rows], self.yaw[rows], self.target[rows] = cand.at(local, flat)

    def keep(self, rows: torch.Tensor, out: _Projected, which: torch.Tensor | None) -> None:
        """Store rows ``which`` of `out` (None: all) as the views of windows ``rows``."""
        if out.cam is self.out.cam:
            return
        self.out.cam[rows] = out.cam if which is None else out.cam[which]
        self.out.uv[rows] = out.uv if which is None else out.uv[which]


def in_view_batch(planes: torch.Tensor, rig: RigTensors, draws: Draws, rule: ViewRule,
                  root: int, scratch: Scratch | None = None) -> BatchViews:
    """``view_rules.in_view_window`` of every window.

    Parameters
    ----------
    planes : tensor (B, 3, M, J), m, world x, y, z of the windows (float32 or float64, the
        compute dtype)
    rig : RigTensors on their device, in their dtype (bounds made with ``rule.margin_px``)
    draws : Draws of the B windows; rule : ViewRule; root : int, the root joint
    scratch : Scratch or None, work buffers to reuse
    """
    search = _Search(planes, rule, root, scratch, rig)
    b, dev = len(search.planes), planes.device
    every = torch.arange(b, device=dev)
    cand, screened, pending = None, None, every
    for first, stop in _blocks(rule.attempts):
        rows = torch.nonzero(~search.placed).flatten()
        if not len(rows):
            break
        more = _block(search, rows, first, stop, draws)
        if cand is None:
            cand, screened = more, more.screened
        else:  # what is left of the earlier blocks' candidates comes first
            keep = torch.searchsorted(pending, rows)
            cand = _Candidates.join(cand.take(keep), more)
            screened = torch.cat([screened[keep], more.screened], 1)
        pending = rows
        # one round per block (all windows at once in the first), what is left joins the
        # next block's candidates; the last block's rounds go on until none is left
        screened = _place_round(search, rows, cand, screened, whole=len(rows) == b)
        if stop == rule.attempts:
            while bool(screened.any()):
                screened = _place_round(search, rows, cand, screened)
    rest = torch.nonzero(~search.placed).flatten()
    if len(rest):  # the fallback: the candidate with the largest worst slack
        out = search.project(rest, search.cam[rest], search.yaw[rest], search.target[rest],
                             check=False)
        search.keep(rest, out, None)
    m, j = search.m, search.j
    offset = search.offset(every, search.yaw, search.target)
    return BatchViews(search.cam, search.yaw, offset.to(torch.float64), search.placed,
                      search.out.cam.view(b, 3, m, j), search.out.uv.view(b, 2, m, j))


def _blocks(attempts: int) -> list[tuple[int, int]]:
    """[first, stop) attempt ranges of the blocks, up to ``attempts``."""
    ends = [e for e in BLOCK_ENDS if e < attempts] + [attempts]
    return list(zip([0, *ends[:-1]], ends, strict=True))


def _block(search: _Search, rows: torch.Tensor, first: int, stop: int,
           draws: Draws) -> _Candidates:
    """The candidates of attempts [first, stop) of windows ``rows``; each window's
    fallback updated with them."""
    rule = search.rule
    u = draws.uniform(rows.cpu().numpy(), first * rule.streams_per_attempt,
                      (stop - first) * rule.streams_per_attempt)
    u = torch.as_tensor(u, device=rows.device).reshape(len(rows), stop - first, -1)
    cand = _candidates(u, search.points[rows], search.roots[rows], search.rig, rule)
    worst, where = cand.worst.max(1)
    better = torch.nonzero(worst > search.best[rows]).flatten()
    search.remember(rows[better], cand, better, where[better])
    search.best[rows[better]] = worst[better]
    return cand


def _place_round(search: _Search, rows: torch.Tensor, cand: _Candidates,
                 screened: torch.Tensor, whole: bool = False) -> torch.Tensor:
    """One round of full checks: each window of ``rows`` that has a screened candidate
    left (``screened`` (n, C) bool, in candidate order) tries the first; those it fits
    are placed. Returns ``screened`` without the candidates tried and without any of the
    placed windows'. ``whole``: ``rows`` are all B windows, every one unplaced, and all
    are projected (those without a candidate for nothing): no row copies."""
    has = screened.any(1)
    local = torch.arange(len(rows), device=rows.device) if whole else \
        torch.nonzero(has).flatten()
    flat = screened[local].to(torch.uint8).argmax(1)                  # the first one
    r = rows[local]
    out = search.project(r, *cand.at(local, flat), check=True)
    ok = out.fits & has[local]
    if bool(ok.any()):
        done = r[ok]
        search.remember(done, cand, local[ok], flat[ok])
        search.placed[done] = True
        search.keep(done, out, ok)
    screened = screened.clone()
    screened[local, flat] = False
    screened[local[ok]] = False
    return screened


def views_batch(planes: torch.Tensor, rig: RigTensors, draws: Draws, rule: ViewRule,
                root: int, mirrored: torch.Tensor | None = None,
                scratch: Scratch | None = None) -> BatchViews:
    """The views of ``rule.rule`` (``authors_batch`` or ``in_view_batch``) of world planes
    (B, 3, M, J); ``mirrored``: authors rule only (see there)."""
    if rule.rule == "authors":
        return authors_batch(planes, rig, draws, mirrored, scratch)
    return in_view_batch(planes, rig, draws, rule, root, scratch)


__all__: list[Any] = ["BatchViews", "Draws", "RigTensors", "Scratch", "authors_batch",
                      "in_view_batch", "views_batch"]
