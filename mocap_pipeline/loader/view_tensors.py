"""The tensors the batched view rules (``view_batch``) work with: a rig's cameras on a
device, the windows' draws, the views of a batch, and work buffers kept between batches.

Windows are coordinate-major planes ``(3, B, M, J)`` (x, y, z; every coordinate one
contiguous ``(B, M * J)`` block): the loader gathers each coordinate straight into its
plane, every step of the projection is then one pass over whole planes, and the model's
interleaved tensors are written once at the end (``views.window_tensors``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..cameras import Rig
from .windows import sample_words, uniform

#: first random stream of the view draws (streams 1-3 are stride, phase and flip)
FIRST_STREAM = 16
#: lens tests of ``RigTensors.lens_test``: none needed (implied by the pinhole bounds),
#: ``r^2`` below ``r2_fold_max``, the polynomial itself at every point
LENS_IMPLIED, LENS_FOLD, LENS_POLY = 0, 1, 2
#: a lens root counts as beyond the image when it is this much past the corner's r^2
#: (float rounding of a point's r^2 inside the image stays far below it)
CORNER_SLACK = 1.001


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
    image with the margin in pinhole coordinates (``x = X / Z``). lens_test (C,) int64:
    which test keeps ``Camera.lens_monotonic`` (``lens_rule``), r2_fold_max (C,) the
    ``r^2`` of the ``LENS_FOLD`` test, lens_tests the tests some camera needs (a Python
    set: no device sync per batch). screen_w (C, 8, 3), screen_d (C, 3, 7): the in_view
    screening's functionals (``screening_tables``). centre_xy (C, 2) m, heading (C,) rad,
    half_fov (C,) rad: the floor position, viewing direction and horizontal half field of
    view. region_lo, region_hi (2,) m: the floor region.
    """

    R: torch.Tensor
    t: torch.Tensor
    f_norm: torch.Tensor
    c_norm: torch.Tensor
    k: torch.Tensor
    p: torch.Tensor
    opencv: torch.Tensor
    bounds: torch.Tensor
    lens_test: torch.Tensor
    r2_fold_max: torch.Tensor
    screen_w: torch.Tensor
    screen_d: torch.Tensor
    centre_xy: torch.Tensor
    heading: torch.Tensor
    half_fov: torch.Tensor
    region_lo: torch.Tensor
    region_hi: torch.Tensor
    lens_tests: frozenset[int]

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
        R, t = np.stack([cam.R for cam in cams]), np.stack([cam.t for cam in cams])
        screen_w, screen_d = screening_tables(bounds, R, t)
        lens = [lens_rule(cam.k, b) for cam, b in zip(cams, bounds, strict=True)]
        values = {
            "R": R, "t": t, "f_norm": 2 * f / size[:, :1],
            "c_norm": 2 * c / size[:, :1] - np.stack([np.ones(len(cams)),
                                                      size[:, 1] / size[:, 0]], 1),
            "k": np.stack([cam.k for cam in cams]), "p": np.stack([cam.p for cam in cams]),
            "opencv": np.array([cam.opencv_model for cam in cams]), "bounds": bounds,
            "lens_test": np.array([test for test, _ in lens], np.int64),
            "r2_fold_max": np.array([fold for _, fold in lens]),
            "screen_w": screen_w, "screen_d": screen_d,
            "centre_xy": np.array([cam.centre_m[:2] for cam in cams]),
            "heading": np.arctan2(axis[:, 1], axis[:, 0]),
            "half_fov": np.arctan2(size[:, 0] / 2, f[:, 0]),
            "region_lo": rig.region.lo_m, "region_hi": rig.region.hi_m,
        }
        return cls(**{k: torch.as_tensor(v, device=device) for k, v in values.items()},
                   lens_tests=frozenset(test for test, _ in lens))

    @property
    def count(self) -> int:
        return len(self.R)

    def cast(self, dtype: torch.dtype) -> RigTensors:
        """The same cameras with every float tensor in `dtype`."""
        return RigTensors(**{k: v.to(dtype) if isinstance(v, torch.Tensor)
                             and v.is_floating_point() else v for k, v in vars(self).items()})


def screening_tables(bounds: np.ndarray, R: np.ndarray, t: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Per camera (bounds (C, 4), R (C, 3, 3), t (C, 3) m) the tables of the in_view
    screening (``view_search``).

    The image functionals g of a camera-frame point (X, Y, Z): Z, X - x_lo Z, x_hi Z - X,
    Y - y_lo Z, y_hi Z - Y (all >= 0 with Z > 0: inside the pinhole image). Of the
    camera-frame point ``R q + t`` of a world point q they are ``(g R) . q + g . t``.
    screen_w (C, 8, 3): the 5 rows ``g R``, then the depth's again (over the roots) and
    the world's x and y axes (the turned root path of the region rule). screen_d (C, 3,
    7): the 7 slacks of a floor point (tx, ty): the 5 functionals, the least and (negated)
    the largest root depth, as ``x tx + y ty + c`` with rows x, y, c."""
    x_lo, x_hi, y_lo, y_hi = bounds.T
    one, zero = np.ones(len(bounds)), np.zeros(len(bounds))
    rows = [(zero, zero, one), (one, zero, -x_lo), (-one, zero, x_hi), (zero, one, -y_lo),
            (zero, -one, y_hi)]
    g = np.stack([np.stack(row, -1) for row in rows], 1)               # (C, 5, 3)
    gR, gt = g @ R, np.einsum("cfi,ci->cf", g, t)                     # (C, 5, 3), (C, 5)
    axes = np.broadcast_to(np.eye(3)[:2], (len(bounds), 2, 3))
    screen_w = np.concatenate([gR, gR[:, :1], axes], 1)
    seven = np.stack([np.concatenate([v, v[:, :1], -v[:, :1]], 1)
                      for v in (gR[..., 0], gR[..., 1], gt)], 1)       # (C, 3, 7)
    return screen_w, seven


def lens_rule(k: np.ndarray, bounds: np.ndarray) -> tuple[int, float]:
    """(test, r2_fold) for a lens k (3,) and image bounds (4,) (pinhole, with the margin).

    ``Camera.lens_monotonic`` holds where ``P(r^2) = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6``
    (the derivative of ``r radial(r)``) is > 0. A point that passes the pinhole bounds has
    ``r^2`` at most the image corner's, so: no root of P up to the corner (times
    ``CORNER_SLACK``): the test is implied (``LENS_IMPLIED``); one root there, the next
    beyond it: ``r^2 < r2_fold`` (``LENS_FOLD``); more: P at every point (``LENS_POLY``)."""
    x_lo, x_hi, y_lo, y_hi = bounds
    corner = (max(x_lo**2, x_hi**2) + max(y_lo**2, y_hi**2)) * CORNER_SLACK
    coeffs = np.trim_zeros(np.array([7 * k[2], 5 * k[1], 3 * k[0], 1.0]), "f")
    roots = np.roots(coeffs)
    # near-real roots count as real (a double root shows as a pair with small imaginary
    # parts): at worst the exact polynomial test is chosen
    real = np.sort(roots[(abs(roots.imag) <= 1e-6 * np.maximum(1.0, abs(roots))) &
                         (roots.real > 0)].real)
    inside = real[real <= corner]
    if not len(inside):
        return LENS_IMPLIED, math.inf
    if len(inside) == 1:
        return LENS_FOLD, float(inside[0])
    return LENS_POLY, float(inside[0])


@dataclass
class BatchViews:
    """Views of B windows of M frames and J joints (tensors on the windows' device).

    camera: (B,) int64 rig camera. yaw_rad (B,), offset_m (B, 3): float64, the placement
    (0 for the authors rule). placed: (B,) bool, False where the in_view rule fell back.
    cam: (3, B, M, J) camera-frame x, y, z planes (m); lens: (2, B, M, J) the distorted
    pinhole coordinates (``lens.distort`` of ``X / Z``, ``Y / Z``), in normalised 2D
    ``f_norm * lens + c_norm`` (f_norm, c_norm (B, 2), the drawn cameras'); root: (3, B,
    M) m, every frame's root in the camera frame (the bits of its joint in cam); in the dtype
    the views were computed in (work buffers of ``Scratch`` when one was given: valid
    until its next use).
    """

    camera: torch.Tensor
    yaw_rad: torch.Tensor
    offset_m: torch.Tensor
    placed: torch.Tensor
    cam: torch.Tensor
    lens: torch.Tensor
    root: torch.Tensor
    f_norm: torch.Tensor
    c_norm: torch.Tensor

    def joints_3d_camera(self) -> torch.Tensor:
        """(B, M, J, 3) m, a new tensor."""
        return self.cam.permute(1, 2, 3, 0).contiguous()

    def pose_2d(self) -> torch.Tensor:
        """(B, M, J, 2) normalised 2D, a new tensor."""
        uv = self.lens * self.f_norm.T[:, :, None, None] + self.c_norm.T[:, :, None, None]
        return uv.permute(1, 2, 3, 0).contiguous()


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


def buffer(scratch: Scratch | None, name: str, shape: tuple[int, ...],
           like: torch.Tensor) -> torch.Tensor:
    """Buffer `name` of `scratch`, or a new tensor without one."""
    if scratch is None:
        return torch.empty(shape, dtype=like.dtype, device=like.device)
    return scratch.get(name, shape, like)


__all__: list[Any] = ["BatchViews", "Draws", "RigTensors", "Scratch", "buffer", "lens_rule",
                       "screening_tables"]
