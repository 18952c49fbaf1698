"""One calibrated camera: frames, projection with lens distortion, visibility, 2D normalisation.

Frames and units:
- World: z-up, metres, floor near z = 0.
- Camera frame: x right, y down, z forward (the optical axis), metres.
  ``X_cam = R @ X_world + t``; the camera centre is ``C = -R.T @ t``.
- Pixels: u right, v down, as in the dataset's images.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .image import denormalize_pixels, normalize_pixels
from .lens import DISTORTION_MODELS, distort, pixels

if TYPE_CHECKING:
    import torch

_CAMERA_FIELDS = ("name", "width", "height", "fx", "fy", "cx", "cy", "k", "p", "R", "t",
                  "distortion_model")


@dataclass
class Camera:
    """A calibrated camera.

    name: e.g. ``S1/54138969``. width, height: image size, pixels.
    fx, fy: focal lengths, pixels; cx, cy: principal point, pixels.
    k: (3,) radial k1, k2, k3; p: (2,) tangential p1, p2 (see ``distortion_model``).
    R: (3, 3) world-to-camera rotation; t: (3,) metres; ``X_cam = R @ X_world + t``.
    distortion_model: ``"h36m"`` (the Human3.6M release's model) or ``"opencv"``.
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k: np.ndarray
    p: np.ndarray
    R: np.ndarray
    t: np.ndarray
    distortion_model: str = "h36m"

    def __post_init__(self) -> None:
        self.name = str(self.name)
        self.width, self.height = int(self.width), int(self.height)
        self.fx, self.fy, self.cx, self.cy = map(float, (self.fx, self.fy, self.cx, self.cy))
        self.k = _vector(self.k, 3, "k", self.name)
        self.p = _vector(self.p, 2, "p", self.name)
        self.R = np.array(self.R, dtype=np.float64).reshape(3, 3)
        self.t = _vector(self.t, 3, "t", self.name)
        self._validate()

    def _validate(self) -> None:
        where = f"camera {self.name!r}"
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"{where}: image size must be positive, "
                             f"got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.cx + self.cy)):
            raise ValueError(f"{where}: focal lengths must be positive and finite")
        error = np.abs(self.R @ self.R.T - np.eye(3)).max()
        if not (error < 1e-5 and np.linalg.det(self.R) > 0):
            raise ValueError(f"{where}: R is not a rotation (|R R^T - I| = {error:.2g}, "
                             f"det = {np.linalg.det(self.R):.3f})")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"{where}: distortion_model {self.distortion_model!r} is not one "
                             f"of {', '.join(DISTORTION_MODELS)}")

    # ----- frames

    @property
    def centre_m(self) -> np.ndarray:
        """Camera centre (3,) in world metres: ``C = -R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def axis_world(self) -> np.ndarray:
        """Unit optical axis (3,) in world coordinates (the camera's +z)."""
        return self.R[2].copy()

    def world_to_camera(self, points_world_m: np.ndarray) -> np.ndarray:
        """World points (..., 3), metres -> camera frame (..., 3): x right, y down, z forward."""
        return np.asarray(points_world_m, dtype=np.float64) @ self.R.T + self.t

    def camera_to_world(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> world (..., 3), metres (inverse of world_to_camera)."""
        return (np.asarray(points_camera_m, dtype=np.float64) - self.t) @ self.R

    # ----- projection

    @property
    def opencv_model(self) -> bool:
        return self.distortion_model == "opencv"

    def project(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3), metres -> pixels (..., 2) with lens distortion.

        Meaningless for points at or behind z = 0 and far outside the image (the lens
        polynomial folds back there): use ``visible`` to decide what counts.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        return pixels(points, self._f, self._c, self.k, self.p, self.opencv_model, True)

    def project_linear(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixels (..., 2), pinhole only (no distortion)."""
        points = np.asarray(points_camera_m, dtype=np.float64)
        return pixels(points, self._f, self._c, self.k, self.p, False, False)

    def project_world(self, points_world_m: np.ndarray) -> np.ndarray:
        """World points (..., 3), metres -> pixels (..., 2) with distortion."""
        return self.project(self.world_to_camera(points_world_m))

    def project_torch(self, points_camera_m: torch.Tensor) -> torch.Tensor:
        """Torch version of ``project``: points (..., 3) of any float dtype and device ->
        pixels (..., 2) in the points' dtype and device; differentiable."""
        import torch

        like = {"dtype": points_camera_m.dtype, "device": points_camera_m.device}
        f, c, k, p = (torch.as_tensor(v, **like) for v in (self._f, self._c, self.k, self.p))
        return pixels(points_camera_m, f, c, k, p, self.opencv_model, True)

    @property
    def _f(self) -> np.ndarray:
        return np.array([self.fx, self.fy])

    @property
    def _c(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    def lens_monotonic(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Bool (...,): the radial polynomial still grows with radius at these points.

        Past its turning point r * radial(r) folds back and far-away points land inside the
        image; such points must never count as visible.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = (points[..., 0] ** 2 + points[..., 1] ** 2) / points[..., 2] ** 2
        k1, k2, k3 = self.k
        # d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)]
        return 1 + 3 * k1 * r2 + 5 * k2 * r2**2 + 7 * k3 * r2**3 > 0

    def pinhole_visible(self, points_camera_m: np.ndarray, margin_px: float = 0.0,
                        near_m: float = 1e-3) -> np.ndarray:
        """Bool (...,): the pinhole half of ``visible`` (in front of the near plane, the
        linear projection inside the image with the margin), as ``visible`` computes
        it: where this is False, so is ``visible``.

        Parameters
        ----------
        points_camera_m : (..., 3) float, camera frame, metres
        margin_px : float, pixels kept from the image border
        near_m : float, least depth (m)
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        front = points[..., 2] > near_m
        safe = points if front.all() else np.where(front[..., None], points,
                                                   np.array([0.0, 0.0, 1.0]))
        z = safe[..., 2]
        x, y = safe[..., 0] / z, safe[..., 1] / z
        return front & self._inside_uv(self.fx * x + self.cx, self.fy * y + self.cy,
                                       margin_px)

    def monotonic_in_image(self, margin_px: float) -> bool:
        """True when ``lens_monotonic`` holds, with room to spare, at every point whose
        pinhole projection is inside the image with margin_px (then ``visible``'s
        monotonic test cannot change its answer and ``visible_pixels`` skips it).

        The radial derivative 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 (s = r^2) is bounded
        below on [0, s_max], s_max the largest r^2 of the pinhole image rectangle (a
        hair more, for rounding), by its values at the ends and where it turns."""
        key = (margin_px, self.width, self.height, self.fx, self.fy, self.cx, self.cy,
               *self.k.tolist())
        if key not in _MONOTONIC:
            _MONOTONIC[key] = _monotonic_to(self._r2_max(margin_px), *self.k.tolist())
        return _MONOTONIC[key]

    def _r2_max(self, margin_px: float) -> float:
        """Largest x^2 + y^2 (x = X/Z, y = Y/Z) of a pinhole pixel inside the image."""
        low = min(margin_px, 0.0)  # a negative margin widens the image
        xs = ((low - self.cx) / self.fx, (self.width - low - self.cx) / self.fx)
        ys = ((low - self.cy) / self.fy, (self.height - low - self.cy) / self.fy)
        return max(x * x for x in xs) + max(y * y for y in ys)

    def visible(self, points_camera_m: np.ndarray, margin_px: float = 0.0,
                near_m: float = 1e-3) -> np.ndarray:
        """Bool (...,): in front of the near plane and inside the image with the margin.

        Both the linear and the distorted projection must be inside, and the lens must be in
        its monotonic range: the distortion polynomial is only trustworthy in the image.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        front = points[..., 2] > near_m
        safe = np.where(front[..., None], points, np.array([0.0, 0.0, 1.0]))
        ok = front & self._inside(self.project_linear(safe), margin_px)
        ok &= self.lens_monotonic(safe)
        return ok & self._inside(self.project(safe), margin_px)

    def _inside(self, pixels: np.ndarray, margin_px: float) -> np.ndarray:
        return self._inside_uv(pixels[..., 0], pixels[..., 1], margin_px)

    def _inside_uv(self, u: np.ndarray, v: np.ndarray, margin_px: float) -> np.ndarray:
        return ((u >= margin_px) & (u <= self.width - margin_px)
                & (v >= margin_px) & (v <= self.height - margin_px))

    def visible_pixels(self, points_camera_m: np.ndarray, margin_px: float = 0.0,
                       near_m: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
        """``visible`` and ``project`` in one pass, each bit for bit what they give.

        Parameters
        ----------
        points_camera_m : (..., 3) float, camera frame, metres
        margin_px : float, pixels kept from the image border
        near_m : float, least depth (m)

        Returns ok, bool (...,) as ``visible``, and pixels (..., 2) with distortion: of
        the points where every point is in front of the near plane (then equal to
        ``project``), else of the optical axis where a point is not.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        front = points[..., 2] > near_m
        safe = points if front.all() else np.where(front[..., None], points,
                                                   np.array([0.0, 0.0, 1.0]))
        z = safe[..., 2]
        x, y = safe[..., 0] / z, safe[..., 1] / z        # as ``lens.pixels`` divides
        ok = front & self._inside_uv(self.fx * x + self.cx, self.fy * y + self.cy, margin_px)
        if not self.monotonic_in_image(margin_px):
            ok &= self.lens_monotonic(safe)
        xd, yd = distort(x, y, self.k, self.p, self.opencv_model)
        u, v = self.fx * xd + self.cx, self.fy * yd + self.cy
        return ok & self._inside_uv(u, v, margin_px), np.stack([u, v], axis=-1)

    # ----- 2D normalisation

    def normalize(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> ``X / w * 2 - [1, h / w]`` float64 (x in [-1, 1], aspect ratio
        kept): ``image.normalize_pixels`` with this camera's image size."""
        return normalize_pixels(np.asarray(pixels, dtype=np.float64), self.width, self.height)

    def denormalize(self, normalized: np.ndarray) -> np.ndarray:
        """Inverse of ``normalize``: ``(X_n + [1, h / w]) * w / 2`` -> pixels (..., 2)."""
        return denormalize_pixels(np.asarray(normalized, dtype=np.float64), self.width,
                                  self.height)

    # ----- plain data

    def to_dict(self) -> dict[str, Any]:
        """JSON/YAML-friendly dict of plain Python numbers and lists."""
        return {"name": self.name, "width": self.width, "height": self.height,
                "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "k": self.k.tolist(), "p": self.p.tolist(), "R": self.R.tolist(),
                "t": self.t.tolist(), "distortion_model": self.distortion_model}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Camera:
        """Inverse of ``to_dict``. Unknown keys are errors; k, p, distortion_model optional."""
        unknown = sorted(set(data) - set(_CAMERA_FIELDS))
        if unknown:
            raise ValueError(f"camera {data.get('name')!r}: unknown key(s) {unknown}; "
                             f"allowed: {', '.join(_CAMERA_FIELDS)}")
        values = {"k": np.zeros(3), "p": np.zeros(2), **data}
        return cls(**values)


#: ``Camera.monotonic_in_image`` answers, by lens, image and margin
_MONOTONIC: dict[tuple, bool] = {}


def _monotonic_to(r2_max: float, k1: float, k2: float, k3: float) -> bool:
    """Whether 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 > 1e-6 (far above its rounding) for every
    s in [0, r2_max (1 + 1e-9) + 1e-12]."""
    top = r2_max * (1.0 + 1e-9) + 1e-12
    turns = np.roots([21.0 * k3, 10.0 * k2, 3.0 * k1]) if (k2 or k3) else np.zeros(0)
    turns = [float(t.real) for t in np.atleast_1d(turns)
             if abs(t.imag) < 1e-12 and 0.0 < t.real < top]
    values = [1 + 3 * k1 * s + 5 * k2 * s**2 + 7 * k3 * s**3 for s in (0.0, top, *turns)]
    scale = 1 + 3 * abs(k1) * top + 5 * abs(k2) * top**2 + 7 * abs(k3) * top**3
    return min(values) > 1e-6 + 1e-12 * scale


def _vector(value: Any, n: int, field: str, name: str) -> np.ndarray:
    array = np.array(value, dtype=np.float64).reshape(-1)
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        raise ValueError(f"camera {name!r}: {field} must hold {n} finite numbers, got {value!r}")
    return array
